//! The `confluent` Python package's native module: SPV forces of a configuration,
//! simulations stepped from Python, and whole runs, each through the library calls
//! the command line makes (`confluent::forces`, `Simulation`, `confluent::run`), so
//! that the numbers are the CLI's to the last bit.

use anyhow::Context;
use confluent::config::Scene;
use confluent::run::{Outcome, RunOptions};
use numpy::ndarray::ArrayView1;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{
    PyKeyboardInterrupt, PyRuntimeError, PyTypeError, PyUserWarning, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyString};
use std::ffi::CString;
use std::path::PathBuf;
use std::time::Instant;

/// The whole chain of an error (`outer: inner: ...`), as the CLI prints it.
fn chain(e: &anyhow::Error) -> String {
    format!("{e:#}")
}

fn value_error(e: anyhow::Error) -> PyErr {
    PyValueError::new_err(chain(&e))
}

fn runtime_error(e: anyhow::Error) -> PyErr {
    PyRuntimeError::new_err(chain(&e))
}

/// A 1-D float64 column from any array-like (a scalar is broadcast to `len` when
/// `len` is given), copied: the simulator keeps its own buffers.
fn column(obj: &Bound<'_, PyAny>, name: &str, len: Option<usize>) -> PyResult<Vec<f64>> {
    let py = obj.py();
    if let Some(n) = len
        && (obj.is_instance_of::<PyFloat>() || obj.extract::<i64>().is_ok())
        && !obj.is_instance_of::<PyBool>()
    {
        return Ok(vec![obj.extract::<f64>()?; n]);
    }
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, np.getattr("float64")?))
        .map_err(|e| PyValueError::new_err(format!("{name}: not an array of numbers ({e})")))?;
    let arr = arr.cast::<numpy::PyArrayDyn<f64>>()?;
    if arr.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "{name} must be one-dimensional, got shape {:?}",
            arr.shape()
        )));
    }
    Ok(arr.readonly().as_slice()?.to_vec())
}

/// An override's value as `--set` text (`true`, `256`, `0.01`, `cell`), which the
/// scene parser reads by the key's type.
fn override_text(key: &str, v: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(b) = v.cast::<PyBool>() {
        return Ok(b.is_true().to_string());
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(s.to_str()?.to_string());
    }
    if let Ok(f) = v.cast::<PyFloat>() {
        // Shortest round trip: the parser reads back the same f64.
        return Ok(format!("{:?}", f.value()));
    }
    if let Ok(i) = v.extract::<i64>() {
        return Ok(i.to_string());
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(format!("{f:?}"));
    }
    Err(PyTypeError::new_err(format!(
        "`{key}`: expected a number, a string or a bool, got {}",
        v.get_type().name()?
    )))
}

/// `KEY=VALUE` texts of a dict of dotted keys, leaving out `skip`'s keys.
fn override_list(d: &Bound<'_, PyDict>, skip: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<String>> {
    let mut out = Vec::new();
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| {
            PyTypeError::new_err("scene keys must be strings such as \"tissue.cells\"")
        })?;
        if let Some(s) = skip
            && s.contains(&key)?
        {
            continue;
        }
        out.push(format!("{key}={}", override_text(&key, &v)?));
    }
    Ok(out)
}

/// The scene of a `scene` argument (None: the defaults; a path; TOML text; a dict
/// of dotted keys) with `overrides` applied, validated, errors naming where each
/// value came from.
fn scene_of(
    scene: Option<&Bound<'_, PyAny>>,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<Scene> {
    let mut text = String::new();
    let mut from_dict = Vec::new();
    let mut what = "in the scene".to_string();
    if let Some(s) = scene.filter(|s| !s.is_none()) {
        let path = if let Ok(d) = s.cast::<PyDict>() {
            from_dict = override_list(d, overrides)?;
            None
        } else if let Ok(t) = s.cast::<PyString>() {
            let t = t.to_str()?;
            // TOML text has a table header or a key = value; a path has neither.
            if t.is_empty() || t.contains(['\n', '=', '[']) {
                text = t.to_string();
                None
            } else {
                Some(PathBuf::from(t))
            }
        } else if s.hasattr("__fspath__")? {
            Some(s.extract::<PathBuf>()?)
        } else {
            return Err(PyTypeError::new_err(format!(
                "scene: expected None, a path, TOML text or a dict of dotted keys, got {}",
                s.get_type().name()?
            )));
        };
        if let Some(p) = path {
            text = std::fs::read_to_string(&p)
                .with_context(|| format!("reading the scene file {}", p.display()))
                .map_err(value_error)?;
            what = format!("in {}", p.display());
        }
    }
    let kwargs = match overrides {
        Some(o) => override_list(o, None)?,
        None => Vec::new(),
    };
    Scene::with_overrides_from(
        &text,
        &[("the scene dict", &from_dict), ("overrides", &kwargs)],
    )
    .context(what)
    .map_err(value_error)
}

/// Issues each line as a Python `UserWarning`.
fn warn_all(py: Python<'_>, lines: &[String]) -> PyResult<()> {
    let category = py.get_type::<PyUserWarning>();
    for w in lines {
        let msg = CString::new(w.replace('\0', " ")).expect("NUL bytes replaced");
        PyErr::warn(py, &category, &msg, 2)?;
    }
    Ok(())
}

/// A JSON text as Python objects (dicts, lists, floats; null as None).
fn from_json<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// Voronoi areas, perimeters and SPV forces of cells in a periodic box.
///
/// The computation of `confluent forces`, to the last bit: cells at (x, y)
/// (wrapped into the box [0, lx) x [0, ly); ly defaults to lx) with shape indices
/// p0 (an array, or one number for every cell; the preferred perimeter is
/// p0 sqrt(a0)), energy E = sum K_A (A_i - a0)^2 + K_P (P_i - P0_i)^2.
///
/// Returns a dict: numpy arrays "area", "perimeter", "fx", "fy" (F = -dE/dr) and
/// the float "energy". Raises ValueError naming the problem (cells by index) for
/// arrays of different lengths or not 1-D, non-finite values, a bad box or
/// modulus, coincident cells, too few cells, cells leaving a gap of half the box,
/// or results that overflow. Runs without the GIL.
#[pyfunction]
#[pyo3(signature = (x, y, p0, lx, ly=None, *, ka=1.0, kp=1.0, a0=1.0))]
#[allow(clippy::too_many_arguments)]
fn forces<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
    p0: &Bound<'py, PyAny>,
    lx: f64,
    ly: Option<f64>,
    ka: f64,
    kp: f64,
    a0: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let x = column(x, "x", None)?;
    let y = column(y, "y", None)?;
    let p0 = column(p0, "p0", Some(x.len()))?;
    let f = py
        .detach(|| confluent::forces::compute_arrays(&x, &y, &p0, lx, ly, ka, kp, a0))
        .map_err(value_error)?;
    let d = PyDict::new(py);
    d.set_item("area", PyArray1::from_vec(py, f.area))?;
    d.set_item("perimeter", PyArray1::from_vec(py, f.perimeter))?;
    d.set_item("fx", PyArray1::from_vec(py, f.fx))?;
    d.set_item("fy", PyArray1::from_vec(py, f.fy))?;
    d.set_item("energy", f.energy)?;
    Ok(d)
}

/// A running simulation of a scene, stepped from Python.
///
/// Simulation(scene=None, **overrides): scene is None (the built-in defaults), a
/// path to a scene TOML file (str or os.PathLike), TOML text, or a dict of dotted
/// keys ({"tissue.cells": 256}); overrides take the dotted names of
/// `confluent run --set`, as **{"run.steps": 1000}, and win over the dict's. (A
/// str holding a newline, "=" or "[" is TOML text; pass a pathlib.Path for a file
/// name with those.)
/// Raises ValueError naming the key, its value and where it came from.
///
/// Stepped to its end (in any chunks), a Simulation holds exactly the bits that
/// `confluent run` writes for the same scene. p0, area, perimeter and theta are
/// read-only numpy views of the simulation's own buffers (no copy: they change as
/// it steps, so copy one to keep it; do not read them from another thread while
/// step() runs); in a scene that renumbers its cells (run.resort_every) they are
/// read-only copies in the scene's numbering, taken when read. positions is an
/// (N, 2) copy, since x and y are stored apart.
/// area and perimeter are those measured in the last step, before its move (at
/// the end of the run: of the final positions).
#[pyclass(module = "confluent")]
struct Simulation {
    sim: confluent::simulation::Simulation,
    /// Host forces for the next step, summed over `add_force` calls.
    pending: Option<(Vec<f64>, Vec<f64>)>,
    /// Seconds spent stepping, over every process that worked on the run.
    wall: f64,
}

/// A per-cell column of `owner`'s in the scene's numbering: a read-only numpy view
/// of it ([`view`]) while the cells keep their numbers; a copy in a scene that
/// renumbers them (`run.resort_every`), where a view would be reordered under its
/// reader.
fn column_of<'py>(owner: &Bound<'py, Simulation>, data: &[f64]) -> Bound<'py, PyArray1<f64>> {
    let s = owner.borrow();
    if s.sim.scene.run.resort_every == 0 {
        view(owner, data)
    } else {
        let arr = PyArray1::from_vec(owner.py(), s.sim.in_scene_order(data).into_owned());
        // Read-only like a view: writing to it would change nothing.
        let _ = arr.readwrite().make_nonwriteable();
        arr
    }
}

/// A read-only numpy view of `data`, a buffer of `owner`'s that is never
/// reallocated; the view keeps `owner` alive.
fn view<'py>(owner: &Bound<'py, Simulation>, data: &[f64]) -> Bound<'py, PyArray1<f64>> {
    // SAFETY: `data` is a column of the simulation's tissue or motion, allocated
    // once for the cell count and only ever written in place (steps, set_p0), never
    // reallocated or freed while `owner` lives; the array holds a reference to
    // `owner`.
    let arr =
        unsafe { PyArray1::borrow_from_array(&ArrayView1::from(data), owner.clone().into_any()) };
    let _ = arr.readwrite().make_nonwriteable();
    arr
}

#[pymethods]
impl Simulation {
    #[new]
    #[pyo3(signature = (scene=None, **overrides))]
    fn new(
        py: Python<'_>,
        scene: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let scene = scene_of(scene, overrides)?;
        // A simulation writes no checkpoints of its own: their cost is not its.
        let warnings: Vec<String> = scene
            .warnings()
            .into_iter()
            .filter(|w| !w.starts_with("run.checkpoint_every"))
            .collect();
        warn_all(py, &warnings)?;
        let sim = py
            .detach(|| confluent::simulation::Simulation::new(scene))
            .map_err(value_error)?;
        Ok(Self {
            sim,
            pending: None,
            wall: 0.0,
        })
    }

    /// Takes n steps (relaxation first, then production) without the GIL, stopping
    /// at the end of the run; the step that reaches it also takes the final
    /// measurement, as `confluent run` does. A force from add_force applies to the
    /// first of them. Raises RuntimeError if a step fails (the error names the
    /// step, the cell and the likely cause) or the run is finished.
    #[pyo3(signature = (n=1))]
    fn step(&mut self, py: Python<'_>, n: u64) -> PyResult<()> {
        let force = self.pending.take();
        let before = self.sim.step;
        let sim = &mut self.sim;
        let start = Instant::now();
        let result = py.detach(|| sim.step_by(n, force.as_ref().map(|(x, y)| (&x[..], &y[..]))));
        self.wall += start.elapsed().as_secs_f64();
        match result {
            // Stopped at a step boundary: the steps taken are kept, and a host
            // force no step used waits for the next.
            Err(e) if confluent::interrupt::of(&e).is_some() => {
                if self.sim.step == before {
                    self.pending = force;
                }
                let at = self.sim.step;
                Err(interrupted(format!(
                    "Simulation.step stopped after step {at}; the state is whole"
                )))
            }
            other => other.map_err(runtime_error),
        }
    }

    /// Adds the host force (fx, fy: arrays of one value per cell, or numbers for
    /// every cell) to the computed forces of the next step only; forces added
    /// before one step sum. Raises ValueError for a wrong length or non-finite
    /// values.
    fn add_force(&mut self, fx: &Bound<'_, PyAny>, fy: &Bound<'_, PyAny>) -> PyResult<()> {
        let n = self.sim.scene.tissue.cells;
        let fx = column(fx, "fx", Some(n))?;
        let fy = column(fy, "fy", Some(n))?;
        self.sim.check_column("fx", &fx).map_err(value_error)?;
        self.sim.check_column("fy", &fy).map_err(value_error)?;
        match &mut self.pending {
            Some((px, py)) => {
                px.iter_mut().zip(&fx).for_each(|(p, f)| *p += f);
                py.iter_mut().zip(&fy).for_each(|(p, f)| *p += f);
            }
            None => self.pending = Some((fx, fy)),
        }
        Ok(())
    }

    /// Sets every cell's shape index p0 (an array or one number), kept until set
    /// again. Raises ValueError in substrate scenes (each step reads p0 from the
    /// substrate), for a wrong length, non-finite or negative values.
    fn set_p0(&mut self, p0: &Bound<'_, PyAny>) -> PyResult<()> {
        let p0 = column(p0, "p0", Some(self.sim.scene.tissue.cells))?;
        self.sim.set_p0(&p0).map_err(value_error)
    }

    /// Positions in the box, an (N, 2) float64 array (a copy).
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = &self.sim.tissue.cells;
        let (x, y) = (self.sim.in_scene_order(&c.x), self.sim.in_scene_order(&c.y));
        let xy: Vec<f64> = x.iter().zip(y.iter()).flat_map(|(&x, &y)| [x, y]).collect();
        PyArray1::from_vec(py, xy).reshape([c.x.len(), 2])
    }

    /// Shape indices p0_i, a read-only view (N,) (a copy with run.resort_every).
    #[getter]
    fn p0<'py>(slf: &Bound<'py, Self>) -> Bound<'py, PyArray1<f64>> {
        column_of(slf, &slf.borrow().sim.tissue.cells.p0)
    }

    /// Voronoi areas, a read-only view (N,) (a copy with run.resort_every); None without mechanics (K_A = K_P = 0).
    #[getter]
    fn area<'py>(slf: &Bound<'py, Self>) -> Option<Bound<'py, PyArray1<f64>>> {
        let s = slf.borrow();
        s.sim
            .scene
            .has_mechanics()
            .then(|| column_of(slf, &s.sim.tissue.cells.area))
    }

    /// Voronoi perimeters, a read-only view (N,) (a copy with run.resort_every); None without mechanics.
    #[getter]
    fn perimeter<'py>(slf: &Bound<'py, Self>) -> Option<Bound<'py, PyArray1<f64>>> {
        let s = slf.borrow();
        s.sim
            .scene
            .has_mechanics()
            .then(|| column_of(slf, &s.sim.tissue.cells.perimeter))
    }

    /// Polarity angles theta_i, a read-only view (N,) (a copy with run.resort_every).
    #[getter]
    fn theta<'py>(slf: &Bound<'py, Self>) -> Bound<'py, PyArray1<f64>> {
        column_of(slf, &slf.borrow().sim.motion.theta)
    }

    /// Time since the start of production (negative during relaxation).
    #[getter]
    fn t(&self) -> f64 {
        self.sim.time()
    }

    /// Steps taken, relaxation included.
    #[getter]
    fn steps(&self) -> u64 {
        self.sim.step.min(self.sim.total_steps())
    }

    /// Steps of the whole run.
    #[getter]
    fn total_steps(&self) -> u64 {
        self.sim.total_steps()
    }

    /// Whether the run has taken all its steps.
    #[getter]
    fn done(&self) -> bool {
        self.sim.is_done()
    }

    /// Number of cells.
    #[getter]
    fn cells(&self) -> usize {
        self.sim.scene.tissue.cells
    }

    /// Side of the square periodic box.
    #[getter]
    fn box_side(&self) -> f64 {
        self.sim.tissue.bx.lx()
    }

    /// The resolved scene as TOML.
    #[getter]
    fn scene(&self) -> String {
        self.sim.scene.to_toml()
    }

    /// The rigidity observers' record so far (scenes with observe.rigidity = true;
    /// ValueError otherwise): a dict of numpy arrays, one value per observation,
    /// with the columns of observables.csv (t, f_r_pref, phi_pref, wraps_pref,
    /// f_r_shape, phi_shape, wraps_shape, tau_mean, tau_var, tau_skew, p_mean, p_sd,
    /// p0_mean, p0_sd), "tension_histogram" (a dict as in summary.json) and, once
    /// the run is finished, the final state's cluster labels "cluster_pref" and
    /// "cluster_shape" (int32: -1 not rigid, 0 the largest cluster).
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let Some(obs) = &self.sim.observers else {
            return Err(PyValueError::new_err(
                "the rigidity observers are off in this scene: pass observe.rigidity = true (e.g. **{\"observe.rigidity\": True})",
            ));
        };
        let rows = &self.sim.observed.rows;
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(&confluent::simulation::Row) -> f64| {
            PyArray1::from_vec(py, rows.iter().map(f).collect())
        };
        d.set_item("t", col(&|r| r.t))?;
        d.set_item("f_r_pref", col(&|r| r.f_r_pref))?;
        d.set_item("phi_pref", col(&|r| r.phi_pref))?;
        d.set_item("wraps_pref", col(&|r| f64::from(r.wraps_pref)))?;
        d.set_item("f_r_shape", col(&|r| r.f_r_shape))?;
        d.set_item("phi_shape", col(&|r| r.phi_shape))?;
        d.set_item("wraps_shape", col(&|r| f64::from(r.wraps_shape)))?;
        d.set_item("tau_mean", col(&|r| r.tau_mean))?;
        d.set_item("tau_var", col(&|r| r.tau_var))?;
        d.set_item("tau_skew", col(&|r| r.tau_skew))?;
        d.set_item("p_mean", col(&|r| r.p_mean))?;
        d.set_item("p_sd", col(&|r| r.p_sd))?;
        d.set_item("p0_mean", col(&|r| r.p0_mean))?;
        d.set_item("p0_sd", col(&|r| r.p0_sd))?;
        let hist = serde_json::to_string(&self.sim.observed.tension)
            .map_err(|e| runtime_error(e.into()))?;
        d.set_item("tension_histogram", from_json(py, &hist)?)?;
        if self.sim.is_done() {
            let labels = |k: usize| {
                let l = confluent::simulation::scene_labels(&self.sim.ids, &obs.labels[k]);
                PyArray1::from_vec(py, l)
            };
            d.set_item("cluster_pref", labels(0))?;
            d.set_item("cluster_shape", labels(1))?;
        }
        Ok(d)
    }

    /// The full state as the text of a checkpoint.json (the format `confluent run`
    /// writes and --resume reads), also written to path if given.
    #[pyo3(signature = (path=None))]
    fn checkpoint(&self, path: Option<PathBuf>) -> PyResult<String> {
        let text = confluent::run::checkpoint_json(&self.sim, self.wall).map_err(runtime_error)?;
        if let Some(p) = path {
            confluent::output::write_atomic(&p, text.as_bytes())
                .with_context(|| format!("writing {}", p.display()))
                .map_err(runtime_error)?;
        }
        Ok(text)
    }

    /// A simulation from a checkpoint: its text (from checkpoint()), the path of a
    /// checkpoint.json, or a run folder of `confluent run`. It continues exactly as
    /// the checkpointed one would. Raises ValueError for an unreadable checkpoint.
    #[staticmethod]
    fn restore(py: Python<'_>, checkpoint: &Bound<'_, PyAny>) -> PyResult<Self> {
        let text = match checkpoint.cast::<PyString>() {
            Ok(s) if s.to_str()?.trim_start().starts_with('{') => s.to_str()?.to_string(),
            _ => {
                let mut p: PathBuf = checkpoint.extract().map_err(|_| {
                    PyTypeError::new_err(
                        "restore: expected checkpoint text, a checkpoint.json path or a run folder",
                    )
                })?;
                if p.is_dir() {
                    p = p.join("checkpoint.json");
                }
                std::fs::read_to_string(&p)
                    .with_context(|| format!("reading {}", p.display()))
                    .map_err(value_error)?
            }
        };
        let (state, wall) = confluent::run::parse_checkpoint(&text)
            .context("reading the checkpoint")
            .map_err(value_error)?;
        let sim = py
            .detach(|| confluent::simulation::Simulation::from_state(state))
            .map_err(value_error)?;
        Ok(Self {
            sim,
            pending: None,
            wall,
        })
    }

    /// The summary as a dict: what summary.json holds at the end of a run (D and
    /// its error fitted to the samples so far, q_mean, energy_per_cell, mesh
    /// counters, the scene, ...); wall_seconds counts the time spent in step().
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = confluent::run::summarize(&self.sim, self.wall);
        let text = serde_json::to_string(&s).map_err(|e| runtime_error(e.into()))?;
        from_json(py, &text)
    }

    fn __repr__(&self) -> String {
        format!(
            "Simulation(cells={}, steps={}/{}, t={})",
            self.sim.scene.tissue.cells,
            self.steps(),
            self.sim.total_steps(),
            self.sim.time()
        )
    }
}

/// Does what `confluent run` does: runs the scene (as for Simulation) and writes
/// its outputs to out; returns the summary dict (summary.json).
///
/// out must be new or empty, or hold a run of ours: resume=True continues a killed
/// run from its checkpoint (give no scene then), force=True replaces a failed or
/// unfinished one, a finished run is never overwritten. progress=True prints
/// progress to stderr. Runs without the GIL. Raises ValueError for a bad scene,
/// RuntimeError when the run cannot start or fails (failed.json records why),
/// KeyboardInterrupt on Ctrl-C once a checkpoint of the step it stopped at is
/// written (resume=True continues it).
#[pyfunction]
#[pyo3(signature = (scene=None, out="confluent-run".into(), *, resume=false, force=false, progress=false, **overrides))]
fn run<'py>(
    py: Python<'py>,
    scene: Option<&Bound<'py, PyAny>>,
    out: PathBuf,
    resume: bool,
    force: bool,
    progress: bool,
    overrides: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let given = scene.is_some_and(|s| !s.is_none()) || overrides.is_some_and(|o| !o.is_empty());
    if resume && given {
        return Err(PyValueError::new_err(
            "resume=True continues the scene stored in the checkpoint: give no scene and no overrides (to change the scene, start a new run in another out)",
        ));
    }
    if resume && force {
        return Err(PyValueError::new_err("resume and force exclude each other"));
    }
    let scene = if resume {
        Scene::default()
    } else {
        let s = scene_of(scene, overrides)?;
        warn_all(py, &s.warnings())?;
        s
    };
    let opts = RunOptions {
        out,
        resume,
        force,
        progress,
        threads: None,
    };
    let outcome = py
        .detach(|| confluent::run::run(scene, &opts))
        .map_err(runtime_error)?;
    let text = match outcome {
        Outcome::Ran(s) => {
            warn_all(py, &s.warnings)?;
            serde_json::to_string(&*s)
        }
        Outcome::AlreadyFinished(v) => serde_json::to_string(&v),
        Outcome::Interrupted { at, .. } => {
            return Err(interrupted(format!(
                "the run in {} stopped at step {at}, its checkpoint written: run(out=..., resume=True) continues it",
                opts.out.display()
            )));
        }
    }
    .map_err(|e| runtime_error(e.into()))?;
    from_json(py, &text)
}

thread_local! {
    /// What Python's signal handler raised during a run (its KeyboardInterrupt).
    static RAISED: std::cell::RefCell<Option<PyErr>> = const { std::cell::RefCell::new(None) };
}

/// Python's Ctrl-C, asked by a running step loop (`confluent::interrupt`): runs
/// Python's signal handlers, and keeps what they raise for [`interrupted`].
fn python_interrupted() -> bool {
    match Python::attach(|py| py.check_signals()) {
        Ok(()) => false,
        Err(e) => {
            RAISED.with(|r| *r.borrow_mut() = Some(e));
            true
        }
    }
}

/// The error for a run stopped by Ctrl-C: a KeyboardInterrupt saying what was
/// kept (or what else Python's handler raised); the request is cleared, so the
/// next run goes on.
fn interrupted(what: String) -> PyErr {
    confluent::interrupt::clear();
    match RAISED.with(|r| r.borrow_mut().take()) {
        Some(e) if !Python::attach(|py| e.is_instance_of::<PyKeyboardInterrupt>(py)) => e,
        _ => PyKeyboardInterrupt::new_err(what),
    }
}

#[pymodule]
fn _confluent(m: &Bound<'_, PyModule>) -> PyResult<()> {
    confluent::interrupt::set_poll(python_interrupted);
    m.add_function(wrap_pyfunction!(forces, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_class::<Simulation>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
