//! Stopping a run at a step boundary on SIGINT, SIGTERM or SIGHUP, so that a
//! run killed by Ctrl-C or by a SLURM time limit keeps every step it took.
//!
//! The commands that write checkpoints (`run`, `sweep`, `reproduce`) call
//! [`install`]; from then on the first of these signals only sets a flag, and
//! [`crate::simulation::Simulation::run_until`] returns [`Interrupted`] before
//! its next step. A run then writes a checkpoint of that step and stops (no
//! `failed.json`: nothing went wrong); a sweep lets its other runs do the same and
//! starts no more. A second signal exits at once, with the status the signal's
//! default action would have given a shell (`128 + signal`); every file is
//! written atomically, so that loses at most the checkpoint being written.
//! Without [`install`] (a library user) nothing changes. A host with signal
//! handling of its own (the Python module, whose Ctrl-C only sets Python's
//! flag while a run holds no GIL) gives [`set_poll`] its check instead, and
//! [`clear`]s the request once it has reported it.

use std::cell::Cell;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The first signal received, or 0.
static SIGNAL: AtomicUsize = AtomicUsize::new(0);
/// Set by the first signal: a second one exits.
static ARMED: AtomicBool = AtomicBool::new(false);

const SIGNALS: [i32; 3] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
];

/// What a second signal prints before it exits: from the handler, so one
/// `write(2)` of a fixed text.
const SECOND: &[u8] =
    b"\nconfluent: a second signal stopped it at once, without a checkpoint of this step: \
--resume continues from the last checkpoint written, if there is one\n";

/// Routes SIGINT, SIGTERM and SIGHUP to the flag (see the module notes).
pub fn install() -> anyhow::Result<()> {
    for sig in SIGNALS {
        let status = 128 + sig;
        // The exit is registered first, so that it sees the flag as the earlier
        // signal left it.
        // SAFETY: the action only loads an atomic, writes with `write(2)` and
        // leaves with `_exit(2)`: all async-signal-safe.
        unsafe {
            signal_hook::low_level::register(sig, move || {
                if ARMED.load(Ordering::SeqCst) {
                    #[cfg(unix)]
                    libc::write(2, SECOND.as_ptr().cast(), SECOND.len());
                    signal_hook::low_level::exit(status);
                }
            })?;
        }
        signal_hook::flag::register(sig, &ARMED)?;
        signal_hook::flag::register_usize(sig, &SIGNAL, sig as usize)?;
    }
    Ok(())
}

/// A host's check for a request to stop (see the module notes).
static POLL: OnceLock<fn() -> bool> = OnceLock::new();

/// How often a step loop asks [`POLL`]: a host's check may take the GIL.
const POLL_EVERY: Duration = Duration::from_millis(50);

thread_local! {
    static POLLED: Cell<Option<Instant>> = const { Cell::new(None) };
}

/// Has [`requested`] ask `poll` too, at most every 50 ms per thread; `true`
/// from it stops the runs as SIGINT would. The first poll set stays.
pub fn set_poll(poll: fn() -> bool) {
    let _ = POLL.set(poll);
}

/// Forgets a request to stop, once a host has reported it: the next run goes on.
pub fn clear() {
    SIGNAL.store(0, Ordering::Relaxed);
}

/// The signal that asked the process to stop, if one has: [`requested`]
/// without the host's check, for work on threads of a pool, where a host's
/// check (one taking Python's GIL) could wait on the thread that waits for them.
pub fn signalled() -> Option<Interrupted> {
    match SIGNAL.load(Ordering::Relaxed) {
        0 => None,
        s => Some(Interrupted { signal: s as i32 }),
    }
}

/// The signal that asked the process to stop, if one has.
pub fn requested() -> Option<Interrupted> {
    if let Some(i) = signalled() {
        return Some(i);
    }
    let poll = POLL.get()?;
    let due = POLLED.with(|last| {
        let now = Instant::now();
        let due = last.get().is_none_or(|t| now - t >= POLL_EVERY);
        if due {
            last.set(Some(now));
        }
        due
    });
    if due && poll() {
        SIGNAL.store(signal_hook::consts::SIGINT as usize, Ordering::Relaxed);
    }
    signalled()
}

/// A run stopped by a signal, at a step boundary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Interrupted {
    /// The signal's number.
    pub signal: i32,
}

impl Interrupted {
    /// The signal's name: `SIGTERM`.
    pub fn name(&self) -> String {
        match signal_hook::low_level::signal_name(self.signal) {
            Some(n) => n.to_string(),
            None => format!("signal {}", self.signal),
        }
    }

    /// The exit status a shell gives a process this signal killed.
    pub fn exit_code(&self) -> u8 {
        u8::try_from(128 + self.signal).unwrap_or(u8::MAX)
    }
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by {}", self.name())
    }
}

impl std::error::Error for Interrupted {}

/// The interruption `e` is, or has as its cause.
pub fn of(e: &anyhow::Error) -> Option<Interrupted> {
    e.chain()
        .find_map(|c| c.downcast_ref::<Interrupted>().copied())
}
