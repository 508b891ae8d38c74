//! The threads a run splits its step over ([`confluent_core::parallel`]).
//!
//! A step calls its split kernels a handful of times, a few hundred microseconds
//! each at N = 65536, with serial work between them. A pool whose workers sleep
//! between calls pays a wake-up per call, and on this project's virtual machine
//! that cost more than the second core gave back (rayon's pool made `--threads 2`
//! slower than one thread: docs/benchmarks.md, "One run on every core"). So the
//! calling thread takes part in every call, claiming jobs like the workers do,
//! and the workers spin for a while between calls before they sleep: a call never
//! waits for a worker to wake (the caller runs what no worker claimed), and a
//! worker that is awake takes its share at once.

use confluent_core::parallel::Parallel;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// At and above this many cells `--threads` defaults to every core: below it the
/// per-call overhead costs more than the second core gives back
/// (docs/benchmarks.md, "One run on every core").
pub const AUTO_THREADS_FROM: usize = 16384;

/// How long an idle worker spins on the next call before it sleeps: longer than
/// the serial stretches inside a step, shorter than a run's pauses to write.
const SPIN: Duration = Duration::from_millis(2);

/// The threads a run of `cells` cells uses when `--threads` is not given, on a
/// machine with `cores` cores.
pub fn auto_threads(cells: usize, cores: usize) -> usize {
    if cells >= AUTO_THREADS_FROM {
        cores.clamp(1, confluent_core::parallel::MAX_PARTS)
    } else {
        1
    }
}

/// One call's jobs, type-erased: `run(ctx, i)` runs job `i`.
#[derive(Clone, Copy)]
struct Task {
    run: unsafe fn(*const (), usize),
    ctx: *const (),
    count: usize,
}

struct State {
    /// Bumped for every call; a worker runs jobs of the call it claimed them in.
    call: u64,
    task: Option<Task>,
    next: usize,
    done: usize,
    panic: Option<Box<dyn std::any::Any + Send>>,
    stop: bool,
}

// SAFETY: `Task::ctx` points into the caller's stack frame; `Pool::each` keeps that
// frame alive until every claimed job is done (see there), and jobs are claimed
// under the mutex, so the pointer is only used while it is valid.
unsafe impl Send for State {}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    finished: Condvar,
    /// `State::call`, readable without the lock, for the spinning workers.
    call: AtomicU64,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A job's panic is caught before the lock is taken again: never poisoned
        // by a job; a poisoned lock still holds consistent counters.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Claims and runs jobs of call `call` until none is left; counts them done.
    fn work(&self, call: u64) {
        loop {
            let (task, i) = {
                let mut s = self.lock();
                let Some(task) = s.task else { return };
                if s.call != call || s.next >= task.count {
                    return;
                }
                s.next += 1;
                (task, s.next - 1)
            };
            // SAFETY: job `i` of this call was claimed once, under the lock, while
            // the call was current: its caller is waiting for it (`Pool::each`).
            let result = catch_unwind(AssertUnwindSafe(|| unsafe { (task.run)(task.ctx, i) }));
            let mut s = self.lock();
            if let Err(p) = result {
                if s.panic.is_none() {
                    s.panic = Some(p);
                } else {
                    // Not dropped here: a payload whose drop panicked would unwind
                    // past the count below, and the caller would wait forever.
                    std::mem::forget(p);
                }
            }
            s.done += 1;
            if s.done == task.count {
                self.finished.notify_all();
            }
        }
    }
}

struct Workers {
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
}

impl Drop for Workers {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.call.fetch_add(1, Ordering::SeqCst);
        self.shared.wake.notify_all();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

fn worker(shared: Arc<Shared>) {
    let mut seen = 0;
    loop {
        // Spin on the call counter, then sleep until a call or the stop.
        let start = Instant::now();
        while shared.call.load(Ordering::Acquire) == seen && start.elapsed() < SPIN {
            std::hint::spin_loop();
        }
        let call = {
            let mut s = shared.lock();
            while s.call == seen && !s.stop {
                s = shared.wake.wait(s).unwrap_or_else(|e| e.into_inner());
            }
            if s.stop {
                return;
            }
            s.call
        };
        seen = call;
        shared.work(call);
    }
}

/// `threads` threads: the caller and `threads - 1` workers. Each split kernel
/// runs one part per thread.
#[derive(Clone)]
pub struct Pool {
    workers: Arc<Workers>,
    threads: usize,
}

impl Pool {
    /// A pool of `threads` (at least 2) threads, the caller's included.
    pub fn new(threads: usize) -> anyhow::Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                call: 0,
                task: None,
                next: 0,
                done: 0,
                panic: None,
                stop: false,
            }),
            wake: Condvar::new(),
            finished: Condvar::new(),
            call: AtomicU64::new(0),
        });
        // Built first, so that the workers started before a failed spawn are
        // stopped by its drop.
        let mut workers = Workers {
            shared,
            handles: Vec::new(),
        };
        for i in 1..threads.max(2) {
            let s = Arc::clone(&workers.shared);
            let h = std::thread::Builder::new()
                .name(format!("confluent-step-{i}"))
                .spawn(move || worker(s))?;
            workers.handles.push(h);
        }
        Ok(Self {
            workers: Arc::new(workers),
            threads: threads.max(2),
        })
    }

    /// Threads in the pool, the caller's included.
    pub fn threads(&self) -> usize {
        self.threads
    }
}

/// Runs job `i` of `ctx`, a `(&mut [J], &F)`.
///
/// # Safety
/// `ctx` points to a live `Ctx<J, F>` whose job `i` no other call touches.
unsafe fn run_job<J, F: Fn(&mut J)>(ctx: *const (), i: usize) {
    // SAFETY: the caller's contract.
    unsafe {
        let ctx = &*(ctx as *const Ctx<J, F>);
        (ctx.f)(&mut *ctx.jobs.add(i));
    }
}

/// [`run_job`] for `ctx`'s types (named through the argument: `each`'s closure
/// type has no name).
fn runner<J, F: Fn(&mut J)>(_: &Ctx<J, F>) -> unsafe fn(*const (), usize) {
    run_job::<J, F>
}

struct Ctx<J, F> {
    jobs: *mut J,
    f: F,
}

impl Parallel for Pool {
    fn parts(&self) -> usize {
        self.threads
    }

    fn each<J: Send>(&self, jobs: &mut [J], f: impl Fn(&mut J) + Sync) {
        if jobs.len() <= 1 {
            jobs.iter_mut().for_each(f);
            return;
        }
        let shared = &self.workers.shared;
        // Read before the jobs are lent: the wait below must not touch the slice
        // while workers hold its elements.
        let count = jobs.len();
        let ctx = Ctx {
            jobs: jobs.as_mut_ptr(),
            f,
        };
        let call = {
            let mut s = shared.lock();
            // A job that called the pool again would overwrite its own call.
            assert!(s.task.is_none(), "Pool::each is not re-entrant");
            s.call += 1;
            s.task = Some(Task {
                run: runner(&ctx),
                ctx: &ctx as *const Ctx<J, _> as *const (),
                count,
            });
            s.next = 0;
            s.done = 0;
            shared.call.store(s.call, Ordering::Release);
            s.call
        };
        shared.wake.notify_all();
        // The caller works too: whatever no worker has claimed when it gets there.
        shared.work(call);
        // Every job is claimed; wait for the workers' to finish, then retire the
        // call, so that no worker can claim from `ctx` after this frame is gone.
        let panic = {
            let mut s = shared.lock();
            while s.done < count {
                s = shared.finished.wait(s).unwrap_or_else(|e| e.into_inner());
            }
            s.task = None;
            s.panic.take()
        };
        if let Some(p) = panic {
            resume_unwind(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_runs_once_and_panics_reach_the_caller() {
        let pool = Pool::new(3).unwrap();
        for round in 0..2000usize {
            let mut jobs: Vec<(usize, u32)> = (0..1 + round % 5).map(|i| (i, 0)).collect();
            pool.each(&mut jobs, |j| j.1 += 1 + j.0 as u32);
            assert!(jobs.iter().all(|j| j.1 == 1 + j.0 as u32), "round {round}");
        }
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.each(&mut [1, 2, 3], |j| assert!(*j != 2, "job two"));
        }));
        assert!(r.is_err());
        // And the pool still works.
        let mut jobs = [0u8; 4];
        pool.each(&mut jobs, |j| *j = 7);
        assert_eq!(jobs, [7; 4]);
    }
}
