//! `bgn_ensemble._bgn_ensemble`: the compiled half of the Python package `bgn_ensemble`
//! (python/bgn_ensemble/ holds the other half: docstrings' home, NumPy glue, the stub).
//!
//! Everything here goes through the main crate's public API (`Batch`, `Ensemble`,
//! `CurveParams`, `Solver`): a batch is checked by `Batch::push`, whose error names the
//! curve, and runs with the default status limits, as `bgn run` does.
//!
//! The solver runs with the GIL released. It is interrupted as the CLI is, between slices
//! of about 0.1 s (`Solver::set_interrupt`), but the question "stop?" is put to Python:
//! `python_asks_to_stop` runs Python's signal handlers, so Ctrl-C raises
//! `KeyboardInterrupt` (and any other handler's exception) within about 0.1 s.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use bgn_ensemble::backend::default_backend;
use bgn_ensemble::backend::solver::Flow;
use bgn_ensemble::model::record::Limits;
use bgn_ensemble::model::state::{CurveState, MAX_STEPS};
use bgn_ensemble::run::columns::{Columns, FINAL_POLYGONS, SNAPSHOTS, Schema, TIMESERIES, Values};
use bgn_ensemble::run::ensemble::{ChunkSize, Plan, Shard};
use bgn_ensemble::run::limits::{self, Budget, DEFAULT_MAX_NODE_STEPS};
use bgn_ensemble::run::outdir::OutDir;
use bgn_ensemble::run::output::{self, RunInfo};
use bgn_ensemble::run::sweep::{Format, Sweep};
use bgn_ensemble::run::tables::{TableReader, file_name};
use bgn_ensemble::{Backend, Batch, CurveParams, Ensemble, Precision, RunConfig, Solver, Status};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

thread_local! {
    /// The exception a signal handler raised while the solver ran on this thread.
    static PENDING: RefCell<Option<PyErr>> = const { RefCell::new(None) };
}

/// Asked by the solver between slices of steps, with the GIL released: takes the GIL and
/// runs Python's pending signal handlers. An exception from them (KeyboardInterrupt on
/// Ctrl-C) stops the run and is kept to be raised when the run returns.
fn python_asks_to_stop() -> bool {
    Python::attach(|py| match py.check_signals() {
        Ok(()) => false,
        Err(e) => {
            PENDING.with(|p| *p.borrow_mut() = Some(e));
            true
        }
    })
}

/// `&mut` access to the solver and ensemble, and the job to do with them, for the run
/// with the GIL released.
///
/// `Python::detach` asks for `Send` because the closure could in principle run elsewhere;
/// it runs on this thread, synchronously, and touches no Python object (the only Python
/// access, [`python_asks_to_stop`], takes the GIL itself). The engines are not declared
/// `Send` (a `Box<dyn Engine>`), which is all that stops the compiler from seeing this.
struct OnThisThread<'a, F>(&'a mut Solver, &'a mut Ensemble, F);
// SAFETY: see the type's comment: the value never leaves the calling thread.
unsafe impl<F> Send for OnThisThread<'_, F> {}

/// Runs `job` (returning whether it was stopped) with the GIL released; a signal
/// handler's exception stops it (curves keep their state) and is raised.
fn detached<F>(py: Python<'_>, solver: &mut Solver, ens: &mut Ensemble, job: F) -> PyResult<()>
where
    F: FnOnce(&mut Solver, &mut Ensemble) -> bgn_ensemble::model::error::Result<bool>,
{
    solver.set_interrupt(python_asks_to_stop);
    PENDING.with(|p| p.borrow_mut().take());
    let all = OnThisThread(solver, ens, job);
    let stopped = py.detach(move || {
        let all = all;
        (all.2)(all.0, all.1)
    });
    let stopped = stopped.map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    if let Some(e) = PENDING.with(|p| p.borrow_mut().take()) {
        return Err(e);
    }
    if stopped {
        return Err(PyKeyboardInterrupt::new_err("the run was interrupted"));
    }
    Ok(())
}

/// Runs every curve of `ens` to its `params.steps` with the GIL released (see [`detached`]).
fn run(py: Python<'_>, solver: &mut Solver, ens: &mut Ensemble) -> PyResult<()> {
    detached(py, solver, ens, |solver, ens| {
        solver.run(ens, &RunConfig::default()).map(|r| r.stopped)
    })
}

/// The backend named (`None`: a hardware GPU if there is one, else `cpu`, as `bgn run`).
fn backend(name: Option<&str>) -> PyResult<Backend> {
    match name {
        None => Ok(default_backend().0),
        Some(s) => s
            .parse()
            .map_err(|e: String| PyValueError::new_err(format!("backend: {e}"))),
    }
}

/// The precision named (`None`: f32 on the GPU, f64 on the CPU, as `bgn run`).
fn precision(name: Option<&str>, backend: Backend) -> PyResult<Precision> {
    match name {
        None if backend == Backend::Gpu => Ok(Precision::F32),
        None => Ok(Precision::F64),
        Some(s) => s
            .parse()
            .map_err(|e: String| PyValueError::new_err(format!("precision: {e}"))),
    }
}

/// `repr(x.dtype)` and `x.shape` for a message about an argument that is not what it should be.
fn describe(x: &Bound<'_, PyAny>) -> String {
    let dtype = x
        .getattr("dtype")
        .and_then(|d| d.str().map(|s| s.to_string()))
        .unwrap_or_else(|_| "no dtype".into());
    let shape = x
        .getattr("shape")
        .and_then(|s| s.str().map(|s| s.to_string()))
        .unwrap_or_else(|_| "no shape".into());
    let ty = x
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_default();
    format!("a {ty} of dtype {dtype} and shape {shape}")
}

/// The batch of curves `xy[offsets[i]..offsets[i + 1]]`, each checked by `Batch::push`.
fn batch(xy: &Bound<'_, PyAny>, offsets: &Bound<'_, PyAny>) -> PyResult<Batch<f64>> {
    let xy: PyReadonlyArray2<f64> = xy.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "xy must be a float64 NumPy array of shape (N, 2), got {}",
            describe(xy)
        ))
    })?;
    let offsets: PyReadonlyArray1<i64> = offsets.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "offsets must be a 1-D int64 NumPy array of the B + 1 starts of the curves, got {}",
            describe(offsets)
        ))
    })?;
    let xy = xy.as_array();
    let offsets = offsets.as_array().to_vec();
    let n = xy.nrows();
    if xy.ncols() != 2 {
        return Err(PyValueError::new_err(format!(
            "xy must have shape (N, 2), got ({n}, {})",
            xy.ncols()
        )));
    }
    if offsets.len() < 2 {
        return Err(PyValueError::new_err(format!(
            "offsets must hold B + 1 >= 2 entries (the start of every curve and the end), got {}",
            offsets.len()
        )));
    }
    if offsets[0] != 0 || offsets[offsets.len() - 1] != n as i64 {
        return Err(PyValueError::new_err(format!(
            "offsets must start at 0 and end at N = {n} (the number of rows of xy), got {} .. {}",
            offsets[0],
            offsets[offsets.len() - 1]
        )));
    }
    // Every offset is checked before any curve, so that a wrong offset is named as such.
    for (curve, w) in offsets.windows(2).enumerate() {
        if w[1] < w[0] {
            return Err(PyValueError::new_err(format!(
                "curve {curve}: offsets must not decrease, got offsets[{curve}] = {} > \
                 offsets[{}] = {}",
                w[0],
                curve + 1,
                w[1]
            )));
        }
    }
    let mut batch = Batch::new();
    let mut polygon = Vec::new();
    for w in offsets.windows(2) {
        let (a, b) = (w[0], w[1]);
        polygon.clear();
        polygon.extend((a as usize..b as usize).map(|r| [xy[[r, 0]], xy[[r, 1]]]));
        batch
            .push(&polygon)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
    }
    Ok(batch)
}

/// The time step of each of `curves` curves: a number or a 1-D float64 array of them.
fn taus(tau: &Bound<'_, PyAny>, curves: usize) -> PyResult<Vec<f64>> {
    if let Ok(t) = tau.extract::<f64>() {
        return Ok(vec![t; curves]);
    }
    let t: PyReadonlyArray1<f64> = tau.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "tau must be a number or a float64 array of shape (B,) = ({curves},), got {}",
            describe(tau)
        ))
    })?;
    let t = t.as_array();
    if t.len() != curves {
        return Err(PyValueError::new_err(format!(
            "tau must be a number or have shape (B,) = ({curves},), got ({},)",
            t.len()
        )));
    }
    Ok(t.to_vec())
}

/// An ensemble of the curves with their time steps, each to take `steps` steps.
fn ensemble(
    xy: &Bound<'_, PyAny>,
    offsets: &Bound<'_, PyAny>,
    tau: &Bound<'_, PyAny>,
    steps: u64,
) -> PyResult<Ensemble> {
    let batch = batch(xy, offsets)?;
    let taus = taus(tau, batch.len())?;
    let params = taus
        .iter()
        .enumerate()
        .map(|(curve, &tau)| {
            // One step to check tau; the count is set below.
            CurveParams::new(tau, tau)
                .map(|p| CurveParams { steps, ..p })
                .map_err(|e| PyValueError::new_err(format!("curve {curve}: {e}")))
        })
        .collect::<PyResult<Vec<_>>>()?;
    Ensemble::new(batch, params).map_err(|e| PyValueError::new_err(e.to_string()))
}

fn check_steps(steps: u64) -> PyResult<()> {
    if steps > MAX_STEPS {
        return Err(PyValueError::new_err(format!(
            "steps = {steps} is over the limit of {MAX_STEPS} steps per curve"
        )));
    }
    Ok(())
}

/// The polygons of `batch` as a new (N, 2) float64 array.
fn positions<'py>(py: Python<'py>, batch: &Batch<f64>) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = batch.points().iter().flatten().copied().collect();
    Array2::from_shape_vec((batch.total_nodes(), 2), flat)
        .expect("N x 2 values")
        .into_pyarray(py)
}

/// Per-curve state, column by column: `status` (a list of labels, made an object array by
/// the Python side), `step`, `status_step` and the diagnostics.
fn states<'py>(py: Python<'py>, s: &[CurveState]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let labels: Vec<&str> = s.iter().map(|s| s.status.label()).collect();
    d.set_item("status", PyList::new(py, labels)?)?;
    let u = |f: fn(&CurveState) -> u64| PyArray1::from_vec(py, s.iter().map(f).collect());
    d.set_item("step", u(|s| s.step))?;
    d.set_item("status_step", u(|s| s.status_step))?;
    let f = |f: fn(&CurveState) -> f64| PyArray1::from_vec(py, s.iter().map(f).collect());
    d.set_item("area0", f(|s| s.area0))?;
    d.set_item("area", f(|s| s.area))?;
    d.set_item("length", f(|s| s.length))?;
    d.set_item("min_edge", f(|s| s.min_edge))?;
    d.set_item("max_edge", f(|s| s.max_edge))?;
    d.set_item("max_curvature", f(|s| s.max_curvature))?;
    d.set_item("max_mesh_ratio", f(|s| s.max_mesh_ratio))?;
    Ok(d)
}

/// A batch advanced by `steps` BGN steps: `(positions, states)`.
fn step<'py>(
    py: Python<'py>,
    xy: &Bound<'py, PyAny>,
    offsets: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    steps: u64,
    backend_name: Option<&str>,
    precision_name: Option<&str>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
    check_steps(steps)?;
    let mut ens = ensemble(xy, offsets, tau, steps)?;
    let b = backend(backend_name)?;
    let p = precision(precision_name, b)?;
    let mut solver = Solver::new(b, p).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    if steps > 0 {
        run(py, &mut solver, &mut ens)?;
    }
    Ok((positions(py, &ens.batch), states(py, &ens.states)?))
}

/// See `bgn_ensemble.step_batch` (python/bgn_ensemble/__init__.py).
#[pyfunction]
#[pyo3(signature = (xy, offsets, tau, steps, backend=None, precision=None))]
fn step_batch<'py>(
    py: Python<'py>,
    xy: &Bound<'py, PyAny>,
    offsets: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    steps: u64,
    backend: Option<&str>,
    precision: Option<&str>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Ok(step(py, xy, offsets, tau, steps, backend, precision)?.0)
}

/// See `bgn_ensemble.step_batch_full`.
#[pyfunction]
#[pyo3(signature = (xy, offsets, tau, steps, backend=None, precision=None))]
fn step_batch_full<'py>(
    py: Python<'py>,
    xy: &Bound<'py, PyAny>,
    offsets: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    steps: u64,
    backend: Option<&str>,
    precision: Option<&str>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
    step(py, xy, offsets, tau, steps, backend, precision)
}

/// See `bgn_ensemble.Solver`. `unsendable`: a solver (a GPU device, CPU workers) stays on
/// the thread that made it.
///
/// The batch is loaded into the engine once (on the GPU: uploaded) and stays there: every
/// `advance` steps it where it is, and `positions()` reads it back only when asked. The
/// engine knows each curve's end as `params.steps`, which is set to [`MAX_STEPS`] so that no
/// curve is ever finished by the engine; `asked` (the steps asked for so far) is the end the
/// user means, and a running curve that reached it is shown as `done`, as a run to that end
/// would show it.
#[pyclass(unsendable, name = "Solver", module = "bgn_ensemble._bgn_ensemble")]
struct PySolver {
    solver: Solver,
    ens: Ensemble,
    /// Steps asked for so far (the sum of `advance`'s arguments).
    asked: u64,
    /// Whether `ens.batch` holds the engine's current positions.
    fetched: bool,
}

#[pymethods]
impl PySolver {
    #[new]
    #[pyo3(signature = (xy, offsets, tau, backend=None, precision=None))]
    fn new(
        xy: &Bound<'_, PyAny>,
        offsets: &Bound<'_, PyAny>,
        tau: &Bound<'_, PyAny>,
        backend: Option<&str>,
        precision: Option<&str>,
    ) -> PyResult<Self> {
        let ens = ensemble(xy, offsets, tau, MAX_STEPS)?;
        let b = self::backend(backend)?;
        let p = self::precision(precision, b)?;
        let runtime = |e: bgn_ensemble::model::error::Error| PyRuntimeError::new_err(e.to_string());
        let mut solver = Solver::new(b, p).map_err(runtime)?;
        solver.load(&ens, &Limits::default()).map_err(runtime)?;
        Ok(PySolver {
            solver,
            ens,
            asked: 0,
            fetched: true,
        })
    }

    /// Takes `steps` more steps on every curve that is still running (a curve done at
    /// the end of the last call goes on; a failed or extinct one stays frozen; one stopped
    /// by an interrupt also takes the steps it had left).
    fn advance(&mut self, py: Python<'_>, steps: u64) -> PyResult<()> {
        if steps == 0 {
            return Ok(());
        }
        let to = self.asked.saturating_add(steps);
        if to > MAX_STEPS {
            return Err(PyValueError::new_err(format!(
                "{to} steps in all is over the limit of {MAX_STEPS} steps per curve"
            )));
        }
        self.asked = to;
        self.fetched = false;
        let stop = vec![to; self.ens.len()];
        detached(py, &mut self.solver, &mut self.ens, move |solver, ens| {
            solver.advance_loaded(ens, &stop)
        })
    }

    /// The current polygons as a new (N, 2) float64 array (read back from the engine).
    fn positions<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        if !self.fetched {
            self.solver
                .fetch_positions(&mut self.ens)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            self.fetched = true;
        }
        Ok(positions(py, &self.ens.batch))
    }

    /// The per-curve state (see `bgn_ensemble.Solver.states`).
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let shown: Vec<CurveState> = self
            .ens
            .states
            .iter()
            .map(|s| {
                let mut s = *s;
                if self.asked > 0 && s.status == Status::Running && s.step == self.asked {
                    s.status = Status::Done;
                    s.status_step = s.step;
                }
                s
            })
            .collect();
        states(py, &shown)
    }

    #[getter]
    fn backend(&self) -> &'static str {
        self.solver.backend().name()
    }

    #[getter]
    fn precision(&self) -> &'static str {
        self.solver.precision().name()
    }

    #[getter]
    fn device(&self) -> String {
        self.solver.device()
    }

    #[getter]
    fn curves(&self) -> usize {
        self.ens.len()
    }
}

#[pymodule]
fn _bgn_ensemble(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(step_batch, m)?)?;
    m.add_function(wrap_pyfunction!(step_batch_full, m)?)?;
    m.add_class::<PySolver>()?;
    m.add_function(wrap_pyfunction!(run_sweep, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

/// A table read back from a run's output directory: column name → NumPy array (or, for
/// text columns and for boolean columns with empty cells, a list the Python side makes an
/// object array; empty numeric cells are NaN, as pandas reads the CSV).
fn table<'py>(py: Python<'py>, block: &Columns) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (c, data) in block.schema.columns.iter().zip(&block.columns) {
        let valid = |r: usize| data.is_valid(r);
        let has_null = data.valid.as_ref().is_some_and(|v| v.contains(&false));
        match &data.values {
            Values::U64(v) if has_null => {
                let v: Vec<f64> = (0..v.len())
                    .map(|r| if valid(r) { v[r] as f64 } else { f64::NAN })
                    .collect();
                d.set_item(c.name, PyArray1::from_vec(py, v))?
            }
            Values::U64(v) => d.set_item(c.name, PyArray1::from_slice(py, v))?,
            Values::F64(v) => d.set_item(c.name, PyArray1::from_slice(py, v))?,
            Values::Bool(v) if has_null => {
                let v: Vec<Option<bool>> = (0..v.len()).map(|r| valid(r).then_some(v[r])).collect();
                d.set_item(c.name, PyList::new(py, v)?)?
            }
            Values::Bool(v) => d.set_item(c.name, PyArray1::from_slice(py, v))?,
            Values::Text(v) => {
                let v: Vec<Option<&str>> = (0..v.len())
                    .map(|r| valid(r).then_some(v[r].as_str()))
                    .collect();
                d.set_item(c.name, PyList::new(py, v)?)?
            }
        }
    }
    Ok(d)
}

/// Every row of the table file `path`, read by the crate's own reader (the one
/// `--resume` and `bgn merge` use), as one block.
fn read_table(path: &Path, schema: &'static Schema, format: Format) -> Result<Columns, String> {
    let shown = |e: &dyn std::fmt::Display| format!("reading {}: {e}", path.display());
    let mut reader = TableReader::open(path, schema, format).map_err(|e| shown(&e))?;
    let mut all = Columns::new(schema, 0);
    while let Some(block) = reader.next_block(1 << 20).map_err(|e| shown(&e))? {
        for r in 0..block.len() {
            all.push_from(&block, r);
        }
    }
    Ok(all)
}

/// Set while a sweep runs: the Python progress callback's exception, kept to be raised.
fn keep(e: PyErr) -> bool {
    PENDING.with(|p| *p.borrow_mut() = Some(e));
    true
}

/// `bgn run` from Python: the sweep `text` (read from `path` when given, else TOML text;
/// file curves are relative to `base_dir`), run into the directory `out`, whose tables
/// are read back. Returns `(tables, manifest_json)`; `tables` maps table names to column
/// dicts. See `bgn_ensemble.run`.
#[pyfunction]
#[pyo3(signature = (text, path, base_dir, out, backend=None, precision=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn run_sweep<'py>(
    py: Python<'py>,
    text: Option<String>,
    path: Option<PathBuf>,
    base_dir: PathBuf,
    out: PathBuf,
    backend: Option<&str>,
    precision: Option<&str>,
    progress: Option<Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyDict>, String)> {
    use bgn_ensemble::model::input_file::{SWEEP_FILE, read_text};
    let value = |e: &dyn std::fmt::Display| PyValueError::new_err(e.to_string());
    let (text, sweep_file, base) = match (text, &path) {
        (_, Some(p)) => {
            let text = read_text(p, SWEEP_FILE).map_err(|e| value(&e))?;
            let dir = match p.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => PathBuf::from("."),
            };
            let base = dir
                .canonicalize()
                .map_err(|e| value(&format!("the directory of {}: {e}", p.display())))?;
            (text, p.display().to_string(), base)
        }
        (Some(t), None) => (t, "<sweep>".to_string(), base_dir),
        (None, None) => return Err(PyValueError::new_err("no sweep given")),
    };
    let sweep = Sweep::parse(&text).map_err(|e| value(&format!("{sweep_file}: {e}")))?;

    // Backend and precision: the arguments, then the sweep file, then the defaults (as
    // `bgn run`'s flags).
    let s = &sweep.settings;
    let b = match backend {
        Some(_) => self::backend(backend)?,
        None => match s.backend {
            Some(b) => b,
            None => default_backend().0,
        },
    };
    let p = match (precision, s.precision) {
        (Some(_), _) | (None, None) => self::precision(precision, b)?,
        (None, Some(p)) => p,
    };
    let mut solver = match s.positions {
        Some(x) => Solver::with_positions(b, p, x),
        None => Solver::new(b, p),
    }
    .map_err(|e| PyRuntimeError::new_err(format!("starting the {b} backend in {p}: {e}")))?;
    let format = s.format.unwrap_or_default();
    let outputs = s.outputs;
    let chunk = ChunkSize::from_env().map_err(PyValueError::new_err)?;

    let plan = Plan::new(sweep, &base);
    let ids = plan.shard_ids(Shard::WHOLE);
    let budget = Budget {
        max_node_steps: DEFAULT_MAX_NODE_STEPS,
    };
    limits::check(&plan, &ids, budget).map_err(|e| value(&format!("{sweep_file}: {e}")))?;
    let mut dir = OutDir::lock(&out, "bgn_ensemble.run (Python)").map_err(|e| value(&e))?;
    let info = RunInfo {
        backend: solver.backend(),
        adapter: solver.device(),
        precision: solver.precision(),
        positions: solver.positions(),
        sweep_file,
        format,
        outputs,
        chunk,
    };
    solver.set_interrupt(python_asks_to_stop);
    PENDING.with(|p| p.borrow_mut().take());
    let progress = progress.map(|p| p.unbind());
    let started = std::time::Instant::now();
    let job = OnThisThreadRun(&mut solver, &plan, &mut dir);
    let finished = py.detach(move || {
        let job = job;
        output::run(
            job.2,
            job.0,
            job.1,
            Shard::WHOLE,
            None,
            &info,
            started,
            &mut |pr| {
                // At every output time: Python's signal handlers, then the callback.
                let stop = Python::attach(|py| {
                    if let Err(e) = py.check_signals() {
                        return keep(e);
                    }
                    let Some(cb) = &progress else { return false };
                    let args = (pr.finished, pr.curves, pr.work_done, pr.work_total, pr.t);
                    cb.call1(py, args).err().is_some_and(keep)
                });
                if stop { Flow::Stop } else { Flow::Continue }
            },
        )
    });
    let finished = finished.map_err(|e| {
        PyRuntimeError::new_err(format!("running the sweep into {}: {e}", out.display()))
    })?;
    if let Some(e) = PENDING.with(|p| p.borrow_mut().take()) {
        return Err(e);
    }
    if let Some(t) = finished.outcome.interrupted_at {
        return Err(PyKeyboardInterrupt::new_err(format!(
            "interrupted after t = {t}: outputs in {} (continue with `bgn run --resume`)",
            out.display()
        )));
    }
    drop(dir);
    let tables = PyDict::new(py);
    for schema in [plan.summary, &TIMESERIES, &FINAL_POLYGONS, &SNAPSHOTS] {
        let file = out.join(file_name(schema, format));
        if file.is_file() {
            let block = read_table(&file, schema, format).map_err(PyRuntimeError::new_err)?;
            tables.set_item(schema.name, table(py, &block)?)?;
        }
    }
    let manifest = serde_json::to_string(&finished.manifest)
        .map_err(|e| PyRuntimeError::new_err(format!("the manifest: {e}")))?;
    Ok((tables, manifest))
}

/// The solver, plan and output directory for the sweep run with the GIL released (see
/// [`OnThisThread`]: the closure runs on this thread; Python is touched only with the GIL
/// taken again).
struct OnThisThreadRun<'a>(&'a mut Solver, &'a Plan, &'a mut OutDir);
// SAFETY: as for OnThisThread.
unsafe impl Send for OnThisThreadRun<'_> {}
