//! The C ABI of confluent, for C and C++ hosts (`include/confluent.h`, generated
//! from this file by cbindgen).
//!
//! A simulation is an opaque handle made from scene TOML text; the host steps it,
//! copies positions and shape indices out, and puts shape indices and a force for
//! the next step in. A stateless call computes the SPV forces of caller arrays.
//! Every fallible call returns a status and writes a message to a caller buffer;
//! no panic crosses the boundary (each call runs under `catch_unwind`; a handle
//! whose call panicked refuses every later call but `confluent_sim_free`).

#![allow(clippy::missing_safety_doc)] // Each function's doc states its contract.

use confluent::config::Scene;
use confluent::simulation::Simulation;
use std::ffi::{CStr, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// What a call returns.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfluentStatus {
    /// Success (the error buffer holds an empty string).
    Ok = 0,
    /// A NULL pointer, an array of the wrong length, or text that is not UTF-8.
    InvalidArgument = 1,
    /// The scene TOML is malformed or a key is out of range.
    Scene = 2,
    /// A step failed (the tissue blew up, or the run is finished), or a value set
    /// between steps was refused.
    Step = 3,
    /// The stateless forces call refused its input.
    Forces = 4,
    /// A bug in confluent: a panic, caught. The handle refuses further calls.
    Panic = 5,
}

/// A running simulation (opaque to C).
pub struct ConfluentSim {
    sim: Simulation,
    /// Host forces for the next step, summed over `confluent_sim_add_force` calls.
    pending: Option<(Vec<f64>, Vec<f64>)>,
    /// Set when a call panicked: the state may be half-updated.
    poisoned: bool,
}

type Failure = (ConfluentStatus, String);

/// Writes `msg` into the caller's buffer, NUL-terminated, cut at a UTF-8 character
/// boundary to fit (nothing when `err` is NULL or `len` is 0).
unsafe fn write_message(err: *mut c_char, len: usize, msg: &str) {
    if err.is_null() || len == 0 {
        return;
    }
    let mut n = msg.len().min(len - 1);
    while !msg.is_char_boundary(n) {
        n -= 1;
    }
    // SAFETY: the caller lends `len` writable bytes at `err`; `n < len`.
    unsafe {
        std::ptr::copy_nonoverlapping(msg.as_ptr(), err.cast::<u8>(), n);
        *err.add(n) = 0;
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    format!("internal error in confluent (a bug; please report it): {what}")
}

/// Runs `f`, catching panics, and reports its outcome through the status and the
/// caller's buffer. `poison` is set when `f` panicked.
unsafe fn guard(
    err: *mut c_char,
    err_len: usize,
    poison: Option<&mut bool>,
    f: impl FnOnce() -> Result<(), Failure>,
) -> ConfluentStatus {
    let (status, msg) = match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => (ConfluentStatus::Ok, String::new()),
        Ok(Err(failure)) => failure,
        Err(payload) => {
            if let Some(p) = poison {
                *p = true;
            }
            (ConfluentStatus::Panic, panic_message(&*payload))
        }
    };
    // SAFETY: the caller's contract for `err`.
    unsafe { write_message(err, err_len, &msg) };
    status
}

fn invalid(msg: impl Into<String>) -> Failure {
    (ConfluentStatus::InvalidArgument, msg.into())
}

/// `n` values at `ptr` (NULL allowed when `n` is 0).
unsafe fn slice<'a>(ptr: *const f64, n: usize, name: &str) -> Result<&'a [f64], Failure> {
    if n == 0 {
        return Ok(&[]);
    }
    if ptr.is_null() {
        return Err(invalid(format!("{name} is NULL")));
    }
    // SAFETY: the caller lends `n` readable values at `ptr`.
    Ok(unsafe { std::slice::from_raw_parts(ptr, n) })
}

/// `n` writable values at `ptr` (NULL allowed when `n` is 0).
unsafe fn slice_mut<'a>(ptr: *mut f64, n: usize, name: &str) -> Result<&'a mut [f64], Failure> {
    if n == 0 {
        return Ok(&mut []);
    }
    if ptr.is_null() {
        return Err(invalid(format!("{name} is NULL")));
    }
    // SAFETY: the caller lends `n` writable values at `ptr`.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, n) })
}

/// Runs `f` on a live handle: refuses NULL and a handle poisoned by a panic.
unsafe fn with_sim(
    sim: *mut ConfluentSim,
    err: *mut c_char,
    err_len: usize,
    f: impl FnOnce(&mut ConfluentSim) -> Result<(), Failure>,
) -> ConfluentStatus {
    // SAFETY: `sim` is NULL or a handle from `confluent_sim_new` not yet freed.
    let Some(s) = (unsafe { sim.as_mut() }) else {
        // SAFETY: the caller's contract for `err`.
        unsafe { write_message(err, err_len, "sim is NULL") };
        return ConfluentStatus::InvalidArgument;
    };
    if s.poisoned {
        let msg = "this simulation is unusable: an earlier call on it panicked (free it)";
        // SAFETY: as above.
        unsafe { write_message(err, err_len, msg) };
        return ConfluentStatus::Panic;
    }
    let mut poisoned = false;
    // SAFETY: as above.
    let status = unsafe { guard(err, err_len, Some(&mut poisoned), || f(&mut *s)) };
    if poisoned {
        s.poisoned = true;
    }
    status
}

/// Checks that a host array has one value per cell.
fn cells_len(s: &ConfluentSim, n: usize, name: &str) -> Result<(), Failure> {
    let cells = s.sim.scene.tissue.cells;
    if n == cells {
        Ok(())
    } else {
        Err(invalid(format!("{name}: {n} values for {cells} cells")))
    }
}

fn chain(e: &anyhow::Error) -> String {
    format!("{e:#}")
}

/// Makes a simulation of a scene given as TOML text (NULL or "" for the built-in
/// defaults; keys and their meaning as in `confluent run`'s scene files) and stores
/// its handle in `*out` (left NULL on failure). Free it with `confluent_sim_free`.
///
/// `err` (may be NULL) receives a NUL-terminated message of at most `err_len`
/// bytes, empty on success; likewise for every call below.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_new(
    scene_toml: *const c_char,
    out: *mut *mut ConfluentSim,
    err: *mut c_char,
    err_len: usize,
) -> ConfluentStatus {
    // SAFETY: the caller's contract: `scene_toml` NULL or a NUL-terminated string,
    // `out` NULL or writable.
    unsafe {
        guard(err, err_len, None, || {
            if out.is_null() {
                return Err(invalid("out is NULL"));
            }
            *out = std::ptr::null_mut();
            let text = if scene_toml.is_null() {
                ""
            } else {
                CStr::from_ptr(scene_toml)
                    .to_str()
                    .map_err(|e| invalid(format!("scene_toml is not UTF-8: {e}")))?
            };
            let scene = Scene::from_toml(text).map_err(|e| {
                (
                    ConfluentStatus::Scene,
                    format!("in the scene: {}", chain(&e)),
                )
            })?;
            let sim = Simulation::new(scene).map_err(|e| (ConfluentStatus::Scene, chain(&e)))?;
            *out = Box::into_raw(Box::new(ConfluentSim {
                sim,
                pending: None,
                poisoned: false,
            }));
            Ok(())
        })
    }
}

/// Frees a simulation (NULL: nothing).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_free(sim: *mut ConfluentSim) {
    if !sim.is_null() {
        // A panic in a destructor must not unwind into C either.
        // SAFETY: `sim` came from `confluent_sim_new` and is freed once.
        let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(sim) })));
    }
}

/// Number of cells (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_cells(sim: *const ConfluentSim) -> usize {
    // SAFETY: `sim` is NULL or a live handle.
    unsafe { sim.as_ref() }.map_or(0, |s| s.sim.scene.tissue.cells)
}

/// Steps taken, relaxation included (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_steps_done(sim: *const ConfluentSim) -> u64 {
    // SAFETY: `sim` is NULL or a live handle.
    unsafe { sim.as_ref() }.map_or(0, |s| s.sim.step.min(s.sim.total_steps()))
}

/// Steps of the whole run: `run.relax_steps + run.steps` (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_total_steps(sim: *const ConfluentSim) -> u64 {
    // SAFETY: `sim` is NULL or a live handle.
    unsafe { sim.as_ref() }.map_or(0, |s| s.sim.total_steps())
}

/// Time since the start of production, negative during relaxation (NaN for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_time(sim: *const ConfluentSim) -> f64 {
    // SAFETY: `sim` is NULL or a live handle.
    unsafe { sim.as_ref() }.map_or(f64::NAN, |s| s.sim.time())
}

/// Takes `n` steps, stopping at the end of the run (whose final measurement the
/// last step takes, as `confluent run` does). A force added since the last step
/// applies to the first of them. A finished run refuses to step
/// (`CONFLUENT_STATUS_STEP`).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_step(
    sim: *mut ConfluentSim,
    n: u64,
    err: *mut c_char,
    err_len: usize,
) -> ConfluentStatus {
    // SAFETY: the caller's contract for `sim` and `err`.
    unsafe {
        with_sim(sim, err, err_len, |s| {
            let force = s.pending.take();
            s.sim
                .step_by(n, force.as_ref().map(|(x, y)| (&x[..], &y[..])))
                .map_err(|e| (ConfluentStatus::Step, chain(&e)))
        })
    }
}

/// Copies the positions into `x` and `y`, `n` values each (`n` must be the cell
/// count).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_positions(
    sim: *mut ConfluentSim,
    x: *mut f64,
    y: *mut f64,
    n: usize,
    err: *mut c_char,
    err_len: usize,
) -> ConfluentStatus {
    // SAFETY: the caller's contract: `x` and `y` lend `n` writable values each.
    unsafe {
        with_sim(sim, err, err_len, |s| {
            cells_len(s, n, "positions")?;
            let (sim, c) = (&s.sim, &s.sim.tissue.cells);
            slice_mut(x, n, "x")?.copy_from_slice(&sim.in_scene_order(&c.x));
            slice_mut(y, n, "y")?.copy_from_slice(&sim.in_scene_order(&c.y));
            Ok(())
        })
    }
}

/// Copies the shape indices into `p0` (`n` = the cell count).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_p0(
    sim: *mut ConfluentSim,
    p0: *mut f64,
    n: usize,
    err: *mut c_char,
    err_len: usize,
) -> ConfluentStatus {
    // SAFETY: the caller's contract: `p0` lends `n` writable values.
    unsafe {
        with_sim(sim, err, err_len, |s| {
            cells_len(s, n, "p0")?;
            let p0s = s.sim.in_scene_order(&s.sim.tissue.cells.p0);
            slice_mut(p0, n, "p0")?.copy_from_slice(&p0s);
            Ok(())
        })
    }
}

/// Sets every cell's shape index from `p0` (`n` = the cell count; finite and
/// non-negative). Refused in substrate scenes, whose steps set p0 from the
/// substrate (`CONFLUENT_STATUS_STEP`).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_set_p0(
    sim: *mut ConfluentSim,
    p0: *const f64,
    n: usize,
    err: *mut c_char,
    err_len: usize,
) -> ConfluentStatus {
    // SAFETY: the caller's contract: `p0` lends `n` readable values.
    unsafe {
        with_sim(sim, err, err_len, |s| {
            cells_len(s, n, "p0")?;
            let p0 = slice(p0, n, "p0")?;
            s.sim
                .set_p0(p0)
                .map_err(|e| (ConfluentStatus::Step, chain(&e)))
        })
    }
}

/// Adds the force (`fx`, `fy`, `n` = the cell count, finite) to the computed
/// forces of the next step only; forces added before one step sum.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_sim_add_force(
    sim: *mut ConfluentSim,
    fx: *const f64,
    fy: *const f64,
    n: usize,
    err: *mut c_char,
    err_len: usize,
) -> ConfluentStatus {
    // SAFETY: the caller's contract: `fx` and `fy` lend `n` readable values each.
    unsafe {
        with_sim(sim, err, err_len, |s| {
            cells_len(s, n, "force")?;
            let (fx, fy) = (slice(fx, n, "fx")?, slice(fy, n, "fy")?);
            for (name, v) in [("fx", fx), ("fy", fy)] {
                s.sim
                    .check_column(name, v)
                    .map_err(|e| invalid(chain(&e)))?;
            }
            match &mut s.pending {
                Some((px, py)) => {
                    px.iter_mut().zip(fx).for_each(|(p, f)| *p += f);
                    py.iter_mut().zip(fy).for_each(|(p, f)| *p += f);
                }
                None => s.pending = Some((fx.to_vec(), fy.to_vec())),
            }
            Ok(())
        })
    }
}

/// Voronoi areas, perimeters and SPV forces of `n` cells at (`x`, `y`) with shape
/// indices `p0` in the periodic box `lx` by `ly`, moduli `ka`, `kp`, `a0`: the
/// computation of `confluent forces`, to the last bit. Writes `n` values to each
/// of `area`, `perimeter`, `fx`, `fy` and the total energy to `*energy`; on
/// failure (`CONFLUENT_STATUS_FORCES`: coincident cells, a gap of half the box,
/// overflow, a bad box or modulus) writes none of them.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn confluent_forces(
    x: *const f64,
    y: *const f64,
    p0: *const f64,
    n: usize,
    lx: f64,
    ly: f64,
    ka: f64,
    kp: f64,
    a0: f64,
    area: *mut f64,
    perimeter: *mut f64,
    fx: *mut f64,
    fy: *mut f64,
    energy: *mut f64,
    err: *mut c_char,
    err_len: usize,
) -> ConfluentStatus {
    // SAFETY: the caller's contract: the inputs lend `n` readable values each, the
    // outputs `n` writable values each, `energy` one.
    unsafe {
        guard(err, err_len, None, || {
            let (x, y, p0) = (slice(x, n, "x")?, slice(y, n, "y")?, slice(p0, n, "p0")?);
            let outs = [
                slice_mut(area, n, "area")?,
                slice_mut(perimeter, n, "perimeter")?,
                slice_mut(fx, n, "fx")?,
                slice_mut(fy, n, "fy")?,
            ];
            if energy.is_null() {
                return Err(invalid("energy is NULL"));
            }
            let f = confluent::forces::compute_arrays(x, y, p0, lx, Some(ly), ka, kp, a0)
                .map_err(|e| (ConfluentStatus::Forces, chain(&e)))?;
            let [a, p, gx, gy] = outs;
            a.copy_from_slice(&f.area);
            p.copy_from_slice(&f.perimeter);
            gx.copy_from_slice(&f.fx);
            gy.copy_from_slice(&f.fy);
            *energy = f.energy;
            Ok(())
        })
    }
}
