//! Buffers backed by huge pages where the system allows it.
//!
//! The kernels gather and scatter through a dozen columns at once. Above about
//! 10^5 cells those columns span thousands of 4 KiB pages, and the step waits on
//! page walks as well as on memory. Linux can back anonymous memory by 2 MiB
//! pages; with transparent huge pages in `madvise` mode, the default of many
//! distributions, only regions that ask for them get them. A 10^6-cell step took
//! 4-9% less time with them (docs/benchmarks.md). The advice changes no value, so
//! results keep their bits; where it is refused or unsupported the buffer is
//! an ordinary one.

/// The span of a huge page: the advice covers the whole ones inside a buffer.
#[cfg(target_os = "linux")]
const HUGE_PAGE: usize = 2 << 20;

/// `n` copies of `value`, in memory advised for huge pages before it is filled
/// (a fresh mapping, for a buffer above the allocator's mmap threshold, is then
/// backed by huge pages as it is first touched; memory the allocator reuses is
/// collapsed into them later, by the kernel's `khugepaged`, if at all).
pub fn filled<T: Clone>(n: usize, value: T) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    advise(v.as_mut_ptr() as *mut u8, n * size_of::<T>());
    v.resize(n, value);
    v
}

/// A copy of `values` in memory advised for huge pages ([`filled`]).
pub fn copied<T: Clone>(values: &[T]) -> Vec<T> {
    let mut v = Vec::with_capacity(values.len());
    advise(v.as_mut_ptr() as *mut u8, std::mem::size_of_val(values));
    v.extend_from_slice(values);
    v
}

/// Asks for huge pages over the whole 2 MiB pages inside `len` bytes from `start`.
#[cfg(target_os = "linux")]
fn advise(start: *mut u8, len: usize) {
    let (from, to) = (start as usize, start as usize + len);
    let first = from.next_multiple_of(HUGE_PAGE);
    let last = to / HUGE_PAGE * HUGE_PAGE;
    if last > first {
        // SAFETY: the range lies inside an allocation of ours; MADV_HUGEPAGE
        // changes how its pages are backed, never their contents. Advice only:
        // a refusal (no THP in this kernel) leaves ordinary pages.
        unsafe {
            libc::madvise(
                start.wrapping_add(first - from).cast::<libc::c_void>(),
                last - first,
                libc::MADV_HUGEPAGE,
            );
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn advise(_: *mut u8, _: usize) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_hold_what_was_asked() {
        for n in [0, 1, 5, (3 << 20) / 8 + 7] {
            assert_eq!(filled(n, 1.5f64), vec![1.5; n]);
            let v: Vec<u32> = (0..n as u32).collect();
            assert_eq!(copied(&v), v);
        }
        assert_eq!(filled(4, [1u32, 2, 3]), vec![[1, 2, 3]; 4]);
    }
}
