//! Python bindings of gene's online generator: gene-host's [`Gene`] loop (the one the C ABI's
//! `gene_generator` wraps) as the class `gene.Generator`, its counters and refit reports as
//! plain frozen objects, and gene's errors as a `gene.GeneError` hierarchy (`ValueError` for
//! bad arguments). The Python package `gene` (python/gene) re-exports all of it and adds the
//! Gymnasium wrapper.
//!
//! Every call into gene-host runs inside `catch_unwind`: a bug surfaces as
//! `gene.InternalError`, never as an abort of the interpreter. Refits (inside `end_episode`)
//! run with the GIL released. The generator sits behind a mutex taken with `try_lock`, so a call
//! made while another runs (from the validity callback, or from another thread during a refit)
//! raises `gene.ReentrantCallError` and changes nothing.

use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, TryLockError};

use gene_core::kde::Bandwidth;
use gene_core::{Mode, Output};
use gene_host::starts::{Gene, GeneConfig, MAX_STATE_DIM, Start, StartError, StartStrategy};
use gene_host::vae::{VaeConfig, VaeError};
use numpy::{
    AllowTypeChange, PyArray1, PyArray2, PyArrayDescrMethods, PyArrayDyn, PyArrayLikeDyn,
    PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::PyTraverseError;
use pyo3::exceptions::{PyException, PyOverflowError, PyTypeError, PyValueError};
use pyo3::gc::PyVisit;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyDict};
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

pyo3::create_exception!(
    gene,
    GeneError,
    PyException,
    "Base class of gene's errors (bad arguments raise ValueError or TypeError instead)."
);
pyo3::create_exception!(
    gene,
    TrainingFailedError,
    GeneError,
    "VAE training failed during a refit; the episode was recorded, the previous starts are kept \
     and the next period retries."
);
pyo3::create_exception!(
    gene,
    TrainingDivergedError,
    TrainingFailedError,
    "VAE training diverged during a refit (non-finite loss or weights; typically a learning \
     rate too large for the data). The episode was recorded, the previous starts are kept and \
     the next period retries."
);
pyo3::create_exception!(
    gene,
    TooManyRejectionsError,
    GeneError,
    "Rejection sampling ran out of its draw budget (period * max_tries_per_state) during a \
     refit; the episode was recorded, the previous starts are kept and the next period retries."
);
pyo3::create_exception!(
    gene,
    NoModelError,
    GeneError,
    "No model yet: no refit has completed."
);
pyo3::create_exception!(
    gene,
    ReentrantCallError,
    GeneError,
    "A call on a Generator was made while another call on it was running (from its validity \
     callback, or from another thread during a refit); nothing was done."
);
pyo3::create_exception!(
    gene,
    ValidityCallbackError,
    GeneError,
    "The validity callable raised an Exception (it is __cause__), e.g. from the truth value of \
     what it returned. The refit it was called from failed as a training failure does: the \
     episode was recorded, the previous starts are kept and the next period retries. (A \
     KeyboardInterrupt or other BaseException propagates as it is.)"
);
pyo3::create_exception!(
    gene,
    ProjectionCallbackError,
    GeneError,
    "The projection callable raised an Exception (it is __cause__), or returned something that \
     is not None nor a state of state_dim numbers. The refit it was called from failed as a \
     training failure does: the episode was recorded, the previous starts are kept and the next \
     period retries. (A KeyboardInterrupt or other BaseException propagates as it is.)"
);
pyo3::create_exception!(
    gene,
    InternalError,
    GeneError,
    "A bug in gene (a Rust panic was caught). Please report it; the Generator is unusable after."
);

/// `mode=` values of `Generator`.
const MODES: [(&str, Mode); 2] = [("gene", Mode::Gene), ("gene-e", Mode::GeneE)];
/// `output=` values of `Generator`.
const OUTPUTS: [(&str, Output); 2] = [
    ("decoded", Output::Decoded),
    ("nearest-buffered", Output::NearestBuffered),
];

/// A distinct stream for the `p` coin of `next_start` (the C ABI's), so that it does not replay
/// the loop's own draws.
const COIN_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// The payload of the unwind that aborts a refit when the validity or projection callable
/// raised; its exception waits in [`Inner::callback_error`]. `resume_unwind` skips the panic
/// hook, so nothing is printed.
struct CallbackRaised;

/// Which of the user's callables aborted a refit.
#[derive(Debug, Clone, Copy)]
enum Hook {
    Validity,
    Projection,
}

impl Hook {
    fn name(self) -> &'static str {
        match self {
            Hook::Validity => "validity",
            Hook::Projection => "projection",
        }
    }

    /// The exception `end_episode` raises for it.
    fn error(self, message: String) -> PyErr {
        match self {
            Hook::Validity => ValidityCallbackError::new_err(message),
            Hook::Projection => ProjectionCallbackError::new_err(message),
        }
    }
}

/// What a user callable's call inside a refit gave: its value, or (after storing its
/// exception in `slot`) an unwind that abandons the refit, caught in `end_episode`.
fn or_abandon<T>(hook: Hook, slot: &Mutex<Option<(Hook, PyErr)>>, r: PyResult<T>) -> T {
    match r {
        Ok(v) => v,
        Err(e) => {
            *lock(slot) = Some((hook, e));
            // Abandon the refit: the loop keeps its buffers and previous starts, as after a
            // training failure (its state is only committed once generation returns).
            resume_unwind(Box::new(CallbackRaised))
        }
    }
}

/// How often a refit that released the GIL runs Python's pending signal handlers.
const SIGNAL_CHECK_INTERVAL: std::time::Duration = std::time::Duration::from_millis(20);

/// The loop's interrupt check (`Gene::with_interrupt_check`): at most every
/// [`SIGNAL_CHECK_INTERVAL`], take the GIL and run Python's pending signal handlers; if one
/// raises (Ctrl-C's KeyboardInterrupt), store its exception in `slot` and stop the refit, which
/// `end_episode` then raises as it is. Only the main thread runs signal handlers, so while
/// `on_main_thread` is false (`end_episode` sets it before every refit) the check neither takes
/// the GIL nor stops the refit: taking it there would only make the refit wait for the
/// threads running Python, up to a switch interval each time.
fn signal_check(
    slot: Arc<Mutex<Option<PyErr>>>,
    on_main_thread: Arc<AtomicBool>,
) -> impl FnMut() -> bool + Send + 'static {
    let mut last = std::time::Instant::now();
    move || {
        if !on_main_thread.load(Ordering::Relaxed) || last.elapsed() < SIGNAL_CHECK_INTERVAL {
            return true;
        }
        last = std::time::Instant::now();
        match Python::attach(|py| py.check_signals()) {
            Ok(()) => true,
            Err(e) => {
                *lock(&slot) = Some(e);
                false
            }
        }
    }
}

/// Whether the calling thread is Python's main thread, the one that runs signal handlers.
fn on_main_thread(py: Python<'_>) -> PyResult<bool> {
    let threading = py.import("threading")?;
    let main = threading.call_method0("main_thread")?;
    let current = threading.call_method0("current_thread")?;
    Ok(main.is(&current))
}

/// The Python exception for a GENE-loop error.
fn start_error(e: &StartError) -> PyErr {
    let msg = e.to_string();
    match e {
        StartError::DimensionMismatch { .. }
        | StartError::NonFiniteState { .. }
        | StartError::InvalidConfig(_) => PyValueError::new_err(msg),
        // Weights the generator trained that decode a start to NaN / inf: training went wrong
        // (as the C ABI's GENE_RESULT_TRAINING_DIVERGED).
        StartError::Vae(VaeError::Diverged { .. })
        | StartError::Core(gene_core::Error::NonFiniteDecoding { .. }) => {
            TrainingDivergedError::new_err(msg)
        }
        StartError::Vae(VaeError::InvalidConfig(_)) => PyValueError::new_err(msg),
        StartError::Vae(_) => TrainingFailedError::new_err(msg),
        StartError::Core(gene_core::Error::TooManyRejections { .. }) => {
            TooManyRejectionsError::new_err(msg)
        }
        StartError::Core(gene_core::Error::InvalidParameter(_)) => PyValueError::new_err(msg),
        _ => GeneError::new_err(msg),
    }
}

/// The Python exception for a caught panic.
fn panic_error(payload: &(dyn std::any::Any + Send)) -> PyErr {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_default();
    InternalError::new_err(format!("internal panic (a bug in gene): {what}"))
}

/// An int setting of `Generator` as given: any int (or `__index__` object) but a bool
/// (`TypeError`, as for NumPy's bool). One beyond `i128` saturates, so that its range check
/// refuses it with a `ValueError` (not PyO3's `OverflowError`).
fn int_setting(obj: &Bound<'_, PyAny>) -> PyResult<i128> {
    if obj.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err("expected an int, got bool"));
    }
    match obj.extract::<i128>() {
        Err(e) if e.is_instance_of::<PyOverflowError>(obj.py()) => {
            Ok(if obj.lt(0)? { i128::MIN } else { i128::MAX })
        }
        r => r,
    }
}

/// Whether `obj` is a bool: Python's, or NumPy's (`numpy.bool_`, which is not a subclass of
/// `bool` but converts to a float as one).
fn is_bool(obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    if obj.is_instance_of::<PyBool>() {
        return Ok(true);
    }
    let ty = obj.get_type();
    Ok(ty.module()?.to_cow()? == "numpy" && ty.name()?.to_cow()?.starts_with("bool"))
}

/// A float setting of `Generator` as given; an int beyond `f64` saturates to ±inf, so that its
/// range check refuses it with a `ValueError` (not `OverflowError`). A bool is a `TypeError`,
/// as for the int settings (`p=True` is a mistake, not 1.0).
fn float_setting(obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    if is_bool(obj)? {
        return Err(PyTypeError::new_err("expected a float, got bool"));
    }
    match obj.extract::<f64>() {
        Err(e) if e.is_instance_of::<PyOverflowError>(obj.py()) => Ok(if obj.lt(0)? {
            f64::NEG_INFINITY
        } else {
            f64::INFINITY
        }),
        r => r,
    }
}

/// An int setting as a message shows it (`int_setting`'s saturated ends as what they stand for).
fn shown(value: i128) -> String {
    match value {
        i128::MAX => "2**127 - 1 or more".to_string(),
        i128::MIN => "-2**127 or less".to_string(),
        v => v.to_string(),
    }
}

/// `value` as a count in `lo..=hi`, else `ValueError` naming `name`.
fn count(value: i128, name: &str, lo: usize, hi: usize) -> PyResult<usize> {
    usize::try_from(value)
        .ok()
        .filter(|v| (lo..=hi).contains(v))
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "{name} must be in {lo}..={hi}, got {}",
                shown(value)
            ))
        })
}

/// `value` as a finite float in `lo..=hi` (bounds as gene-host states them, shown as such:
/// `1e-6`, not the `f64` of that `f32`), else `ValueError` naming `name`. `-0.0` reads as `0`.
fn finite(value: f64, name: &str, lo: f32, hi: f32) -> PyResult<f64> {
    if value.is_finite() && (f64::from(lo)..=f64::from(hi)).contains(&value) {
        Ok(value + 0.0)
    } else {
        // `{:?}`: the shortest form that reads back (`1e-300`, not 300 zeros).
        Err(PyValueError::new_err(format!(
            "{name} must be finite and in [{lo:?}, {hi:?}], got {value:?}"
        )))
    }
}

/// One of `table`'s names, else `ValueError` listing them.
fn choice<T: Copy>(value: &str, name: &str, table: &[(&str, T)]) -> PyResult<T> {
    table
        .iter()
        .find(|(n, _)| *n == value)
        .map(|(_, v)| *v)
        .ok_or_else(|| {
            let names: Vec<String> = table.iter().map(|(n, _)| format!("{n:?}")).collect();
            PyValueError::new_err(format!(
                "{name} must be one of {}, got {value:?}",
                names.join(", ")
            ))
        })
}

/// The name of a table entry (for `Generator.config`).
fn name_of<T: PartialEq>(value: T, table: &[(&'static str, T)]) -> &'static str {
    table
        .iter()
        .find(|(_, v)| *v == value)
        .map_or("?", |(n, _)| n)
}

/// A state argument (or what a projection returned) as a float32 array: an array whose dtype
/// is not a real number is a `TypeError` (complex: NumPy's cast would drop the imaginary part;
/// datetime, timedelta, structured); anything else is converted by NumPy (`ValueError` for
/// what it cannot read as numbers).
fn state_array<'py>(
    obj: &Bound<'py, PyAny>,
) -> PyResult<PyArrayLikeDyn<'py, f32, AllowTypeChange>> {
    if let Ok(array) = obj.cast::<PyUntypedArray>() {
        let dtype = array.dtype();
        if matches!(dtype.kind(), b'c' | b'm' | b'M' | b'V') {
            return Err(PyTypeError::new_err(format!(
                "a state must hold real numbers, got an array of dtype {dtype}"
            )));
        }
    }
    obj.extract()
}

/// A state as `f32`s: a C-contiguous, aligned float32 array is read in place (no copy), any
/// other array is copied by NumPy first. `ValueError` unless it is 1-D.
fn with_state<R>(
    state: &PyArrayLikeDyn<'_, f32, AllowTypeChange>,
    f: impl FnOnce(&[f32]) -> R,
) -> PyResult<R> {
    if state.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "state must be 1-D, got an array of shape {:?}",
            state.shape()
        )));
    }
    if let Ok(s) = state.as_slice() {
        return Ok(f(s));
    }
    // A strided or unaligned view (`a[::2]`, float32s at an odd offset or stride of a byte
    // buffer): NumPy's `copy()` makes it C-contiguous and aligned. (An ndarray view of an
    // unaligned array is undefined behaviour, and reads a stride that is not a multiple of 4
    // bytes wrong.)
    let copy = state
        .call_method0("copy")?
        .cast_into::<PyArrayDyn<f32>>()?
        .readonly();
    let s = copy
        .as_slice()
        .map_err(|e| InternalError::new_err(format!("a copied state is not contiguous: {e}")))?;
    Ok(f(s))
}

/// `config` as the dict of `Generator`'s keyword arguments.
fn config_dict<'py>(
    py: Python<'py>,
    state_dim: usize,
    c: &GeneConfig,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("state_dim", state_dim)?;
    d.set_item("period", c.period)?;
    d.set_item("p", c.p)?;
    d.set_item("latent_dim", c.vae.latent_dim)?;
    d.set_item("seed", c.seed)?;
    d.set_item("mode", name_of(c.mode, &MODES))?;
    d.set_item("output", name_of(c.output, &OUTPUTS))?;
    d.set_item("bandwidth", f64::from(c.bandwidth.get()))?;
    d.set_item("epsilon", f64::from(c.epsilon))?;
    d.set_item("candidates", c.candidates)?;
    d.set_item("buffer_capacity", c.buffer_capacity)?;
    d.set_item("max_tries_per_state", c.max_tries_per_state)?;
    d.set_item("replacement_rounds", c.replacement_rounds)?;
    d.set_item("vae_learning_rate", c.vae.learning_rate)?;
    d.set_item("vae_epochs", c.vae.epochs)?;
    d.set_item("vae_batch_size", c.vae.batch_size)?;
    d.set_item("vae_kl_weight", f64::from(c.vae.kl_weight))?;
    Ok(d)
}

/// gene-host's default settings (`GeneConfig::default()`) as `Generator`'s keyword arguments,
/// so that a test can check the Python signature's defaults against them.
#[pyfunction]
fn _host_defaults(py: Python<'_>, state_dim: usize) -> PyResult<Bound<'_, PyDict>> {
    config_dict(py, state_dim, &GeneConfig::default())
}

/// `TypeError` unless `obj` (the argument `name`) is callable.
fn require_callable(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<()> {
    if obj.is_callable() {
        return Ok(());
    }
    Err(PyTypeError::new_err(format!(
        "{name} must be callable, got {}",
        obj.get_type().name()?
    )))
}

/// A reference of its own to the callable in `held` (the lock is then not held while Python
/// runs it); `None` once the garbage collector cleared it (the generator is being destroyed).
fn held_callable(py: Python<'_>, held: &Mutex<Option<Py<PyAny>>>) -> Option<Py<PyAny>> {
    lock(held).as_ref().map(|f| f.clone_ref(py))
}

/// Lock `m`, also after a panic elsewhere poisoned it (what it guards is a plain value).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// What the mutex guards.
struct Inner {
    /// `Option` only because `Gene::with_validity` takes the loop by value.
    gene: Option<Gene>,
    /// The `p` coin of `next_start`, seeded from the seed.
    coin: Pcg64,
    /// The exception of the validity or projection callable that aborted the running refit.
    callback_error: Arc<Mutex<Option<(Hook, PyErr)>>>,
    /// The exception of a Python signal handler (Ctrl-C's KeyboardInterrupt) that stopped the
    /// running refit ([`signal_check`]).
    signal_error: Arc<Mutex<Option<PyErr>>>,
    /// Whether the running refit was started on Python's main thread ([`signal_check`]).
    on_main_thread: Arc<AtomicBool>,
    /// Set when a panic (a bug) was caught: the loop's state is then unknown.
    broken: bool,
}

impl Inner {
    fn gene(&self) -> PyResult<&Gene> {
        match (&self.gene, self.broken) {
            (Some(g), false) => Ok(g),
            _ => Err(InternalError::new_err(
                "this Generator is unusable after an internal error",
            )),
        }
    }

    fn gene_mut(&mut self) -> PyResult<&mut Gene> {
        match (&mut self.gene, self.broken) {
            (Some(g), false) => Ok(g),
            _ => Err(InternalError::new_err(
                "this Generator is unusable after an internal error",
            )),
        }
    }

    /// Replace the loop by `f(loop)` (gene-host's `with_*` builders take it by value).
    fn rebuild(&mut self, f: impl FnOnce(Gene) -> Gene) -> PyResult<()> {
        let Some(gene) = self.gene.take() else {
            return Err(InternalError::new_err(
                "this Generator is unusable after an internal error",
            ));
        };
        self.gene = Some(f(gene));
        Ok(())
    }

    /// Run `f` on the loop; a panic marks the generator broken and becomes `InternalError`.
    fn guarded<R>(&mut self, f: impl FnOnce(&mut Gene) -> PyResult<R>) -> PyResult<R> {
        let gene = self.gene_mut()?;
        match catch_unwind(AssertUnwindSafe(|| f(gene))) {
            Ok(r) => r,
            Err(payload) => {
                self.broken = true;
                Err(panic_error(&*payload))
            }
        }
    }
}

/// GENE's online start-state generator (paper Algorithm 1).
///
/// During an episode call `observe(state)` with each state; at its end
/// `end_episode(success)`. Every `period` episodes the generator trains a VAE on the states
/// seen, and generates `period` start states where failed and successful episodes' state
/// densities differ; `next_start()` gives one with probability `p`, else `None` (start from
/// the environment's initial state). Same seed and same calls give the same starts.
///
/// Not for concurrent use: a call made while another call on the same generator runs raises
/// `ReentrantCallError`.
#[pyclass(frozen, weakref, module = "gene", name = "Generator")]
struct Generator {
    state_dim: usize,
    config: GeneConfig,
    inner: Mutex<Inner>,
    /// The validity callable, read by the loop's validity closure at each call. Held here,
    /// outside the loop, so that Python's garbage collector sees it (`__traverse__`) and can
    /// break a cycle through it (`__clear__`), e.g. a callable that refers to its generator.
    validity: Arc<Mutex<Option<Py<PyAny>>>>,
    /// The projection callable, held as `validity` is.
    projection: Arc<Mutex<Option<Py<PyAny>>>>,
}

impl Generator {
    /// Exclusive access, or `ReentrantCallError` if a call is running.
    fn enter(&self) -> PyResult<std::sync::MutexGuard<'_, Inner>> {
        match self.inner.try_lock() {
            Ok(g) => Ok(g),
            // A panic is always caught inside the lock; poisoning cannot happen, but if it did
            // the state would be whatever the panic left.
            Err(TryLockError::Poisoned(p)) => {
                let mut g = p.into_inner();
                g.broken = true;
                Ok(g)
            }
            Err(TryLockError::WouldBlock) => Err(ReentrantCallError::new_err(
                "another call on this Generator is running (its validity callback called back \
                 into it, or another thread is using it); nothing was done",
            )),
        }
    }
}

#[pymethods]
impl Generator {
    /// Create a generator for states of `state_dim` components (1..=64). Defaults follow the
    /// paper (Table 3, Maze) and gene's design; every setting is range-checked (ValueError).
    #[new]
    #[pyo3(signature = (
        state_dim, period = 200, p = 0.8, latent_dim = 1, seed = 0, *,
        mode = "gene", output = "decoded", bandwidth = 0.05, epsilon = 0.1, candidates = 0,
        buffer_capacity = 20_000, max_tries_per_state = 1000, replacement_rounds = 10,
        vae_learning_rate = 1e-3, vae_epochs = 3, vae_batch_size = 16, vae_kl_weight = 1e-3,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        #[pyo3(from_py_with = int_setting)] state_dim: i128,
        #[pyo3(from_py_with = int_setting)] period: i128,
        #[pyo3(from_py_with = float_setting)] p: f64,
        #[pyo3(from_py_with = int_setting)] latent_dim: i128,
        #[pyo3(from_py_with = int_setting)] seed: i128,
        mode: &str,
        output: &str,
        #[pyo3(from_py_with = float_setting)] bandwidth: f64,
        #[pyo3(from_py_with = float_setting)] epsilon: f64,
        #[pyo3(from_py_with = int_setting)] candidates: i128,
        #[pyo3(from_py_with = int_setting)] buffer_capacity: i128,
        #[pyo3(from_py_with = int_setting)] max_tries_per_state: i128,
        #[pyo3(from_py_with = int_setting)] replacement_rounds: i128,
        #[pyo3(from_py_with = float_setting)] vae_learning_rate: f64,
        #[pyo3(from_py_with = int_setting)] vae_epochs: i128,
        #[pyo3(from_py_with = int_setting)] vae_batch_size: i128,
        #[pyo3(from_py_with = float_setting)] vae_kl_weight: f64,
    ) -> PyResult<Self> {
        use gene_host::starts::gene as g;
        use gene_host::vae as v;
        let state_dim = count(state_dim, "state_dim", 1, MAX_STATE_DIM)?;
        let seed = u64::try_from(seed).map_err(|_| {
            PyValueError::new_err(format!(
                "seed must be in 0..=2**64 - 1, got {}",
                shown(seed)
            ))
        })?;
        let bandwidth = finite(
            bandwidth,
            "bandwidth",
            *g::BANDWIDTH_RANGE.start(),
            *g::BANDWIDTH_RANGE.end(),
        )? as f32;
        let config = GeneConfig {
            period: count(period, "period", 1, g::MAX_PERIOD)?,
            p: finite(p, "p", 0.0, 1.0)?,
            mode: choice(mode, "mode", &MODES)?,
            output: choice(output, "output", &OUTPUTS)?,
            bandwidth: Bandwidth::new(bandwidth)
                .map_err(|e| PyValueError::new_err(e.to_string()))?,
            epsilon: finite(epsilon, "epsilon", 0.0, g::MAX_EPSILON)? as f32,
            candidates: count(candidates, "candidates", 0, g::MAX_CANDIDATES)?,
            buffer_capacity: count(
                buffer_capacity,
                "buffer_capacity",
                1,
                g::MAX_BUFFER_CAPACITY,
            )?,
            max_tries_per_state: count(
                max_tries_per_state,
                "max_tries_per_state",
                1,
                g::MAX_TRIES_PER_STATE,
            )?,
            replacement_rounds: count(
                replacement_rounds,
                "replacement_rounds",
                0,
                g::MAX_REPLACEMENT_ROUNDS,
            )?,
            vae: VaeConfig {
                latent_dim: count(latent_dim, "latent_dim", 1, 8)?,
                learning_rate: finite(
                    vae_learning_rate,
                    "vae_learning_rate",
                    0.0,
                    v::MAX_LEARNING_RATE as f32,
                )
                .and_then(|lr| {
                    if lr > 0.0 {
                        Ok(lr)
                    } else {
                        Err(PyValueError::new_err("vae_learning_rate must be > 0"))
                    }
                })?,
                epochs: count(vae_epochs, "vae_epochs", 1, v::MAX_EPOCHS)?,
                batch_size: count(vae_batch_size, "vae_batch_size", 1, v::MAX_BATCH_SIZE)?,
                kl_weight: finite(vae_kl_weight, "vae_kl_weight", 0.0, v::MAX_KL_WEIGHT)? as f32,
                ..VaeConfig::default()
            },
            seed,
        };
        // The loop's own checks too (the product bound `period * max_tries_per_state`, ...).
        // Only the last refit's report is read (`last_refit`): bounded memory however long
        // the generator runs.
        let signal_error = Arc::new(Mutex::new(None));
        let on_main_thread = Arc::new(AtomicBool::new(false));
        let gene = Gene::new(state_dim, config)
            .map_err(|e| start_error(&e))?
            .keep_reports(std::num::NonZeroUsize::MIN)
            .with_interrupt_check(signal_check(
                Arc::clone(&signal_error),
                Arc::clone(&on_main_thread),
            ));
        Ok(Self {
            state_dim,
            config,
            inner: Mutex::new(Inner {
                gene: Some(gene),
                coin: Pcg64::seed_from_u64(seed ^ COIN_STREAM),
                callback_error: Arc::new(Mutex::new(None)),
                signal_error,
                on_main_thread,
                broken: false,
            }),
            validity: Arc::new(Mutex::new(None)),
            projection: Arc::new(Mutex::new(None)),
        })
    }

    /// Components of a state.
    #[getter]
    fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// The settings, as a dict of the constructor's keyword arguments.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        config_dict(py, self.state_dim, &self.config)
    }

    /// Record one state of the current episode: `state_dim` finite numbers (a float32
    /// C-contiguous array is read without a copy). ValueError for another length or shape, or
    /// NaN/inf; TypeError for an array of complex numbers, datetimes or records; a refused
    /// state changes nothing.
    fn observe(&self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let state = state_array(state)?;
        let mut inner = self.enter()?;
        with_state(&state, |s| {
            inner.guarded(|gene| gene.observe(s).map_err(|e| start_error(&e)))
        })?
    }

    /// End the current episode; `success` when it reached the goal. Every `period`-th episode
    /// this refits (trains the VAE, generates `period` starts, calls the projection and
    /// validity callables on each decoded state) with the GIL released. A failed refit raises
    /// (TrainingFailedError, TrainingDivergedError, TooManyRejectionsError,
    /// ValidityCallbackError, ProjectionCallbackError) after the episode was recorded; the
    /// previous starts are kept and the next period retries. Ctrl-C during the refit (VAE
    /// training, encoding, scoring) stops it within about 20 ms and raises KeyboardInterrupt
    /// (any Python signal handler that raises stops it the same way, with its exception), with
    /// the same guarantees; only the KDE fit and rejection sampling run to their end first.
    fn end_episode(&self, py: Python<'_>, success: bool) -> PyResult<()> {
        let mut inner = self.enter()?;
        let slot = Arc::clone(&inner.callback_error);
        let signals = Arc::clone(&inner.signal_error);
        let inner = &mut *inner;
        /// How the refit call ended: with the loop's result, or abandoned by a callable.
        enum Ended {
            Done(PyResult<()>),
            Abandoned,
        }
        // Only the call that refits releases the GIL. Any other files the episode in a
        // microsecond; releasing the GIL there would hand it to any other Python thread that
        // wants it, for up to a switch interval, on every episode (and hold this generator busy
        // meanwhile).
        let refits = (inner.gene()?.episodes() + 1).is_multiple_of(self.config.period as u64);
        if refits {
            // Ctrl-C reaches only a refit on the main thread; elsewhere it runs unchecked.
            inner
                .on_main_thread
                .store(on_main_thread(py).unwrap_or(true), Ordering::Relaxed);
        }
        let mut run = || {
            let gene = inner.gene_mut()?;
            match catch_unwind(AssertUnwindSafe(|| gene.end_episode(success))) {
                Ok(r) => Ok(Ended::Done(r.map_err(|e| start_error(&e)))),
                Err(payload) if payload.is::<CallbackRaised>() => Ok(Ended::Abandoned),
                Err(payload) => {
                    inner.broken = true;
                    Err(panic_error(&*payload))
                }
            }
        };
        let ended = if refits { py.detach(run) } else { run() }?;
        // A signal handler that raised (Ctrl-C) stopped the refit: its exception, as it is.
        if let Some(e) = lock(&signals).take() {
            return Err(e);
        }
        let taken = lock(&slot).take();
        match (ended, taken) {
            (Ended::Done(r), _) => r,
            // KeyboardInterrupt, SystemExit and the like pass through as they are.
            (Ended::Abandoned, Some((_, cause))) if !cause.is_instance_of::<PyException>(py) => {
                Err(cause)
            }
            (Ended::Abandoned, Some((hook, cause))) => {
                let err = hook.error(format!(
                    "the {} callable raised {cause}; the refit was abandoned (the episode was \
                     recorded, the previous starts are kept)",
                    hook.name()
                ));
                err.set_cause(py, Some(cause));
                Err(err)
            }
            (Ended::Abandoned, None) => Err(InternalError::new_err(
                "a callable abandoned the refit but its exception was lost",
            )),
        }
    }

    /// Where the next episode starts: with probability `p` (once a refit produced starts) the
    /// next generated state, a new float32 array of `state_dim` values; else None (the
    /// environment's own initial state). The coin is seeded from `seed`.
    fn next_start<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray1<f32>>>> {
        let mut inner = self.enter()?;
        let inner = &mut *inner;
        let coin = &mut inner.coin;
        let start = match (&mut inner.gene, inner.broken) {
            (Some(gene), false) => catch_unwind(AssertUnwindSafe(|| gene.next_start(coin)))
                .map_err(|p| panic_error(&*p))?,
            _ => {
                return Err(InternalError::new_err(
                    "this Generator is unusable after an internal error",
                ));
            }
        };
        Ok(match start {
            // The Vec's buffer becomes the array's: no copy.
            Start::Generated(s) => Some(PyArray1::from_vec(py, s)),
            Start::Initial => None,
        })
    }

    /// Check every start state with `valid(state: np.ndarray) -> bool` (the environment's
    /// validity check: False inside a wall, outside the arena). Refused states are replaced;
    /// refused decoded states are counted (`stats.refusal_rate`), refused buffered ones (the
    /// nearest-buffered output and fallback: the environment's own states) are not. It runs inside `end_episode`; calls it
    /// makes on this generator raise ReentrantCallError; if it raises, `end_episode` raises
    /// ValidityCallbackError from it. Replaces any earlier callable. TypeError if not callable.
    fn set_validity(&self, valid: Bound<'_, PyAny>) -> PyResult<()> {
        require_callable(&valid, "valid")?;
        let mut inner = self.enter()?;
        let slot = Arc::clone(&inner.callback_error);
        let callable = Arc::clone(&self.validity);
        let check = move |s: &[f32]| -> bool {
            let verdict = Python::attach(|py| -> PyResult<bool> {
                match held_callable(py, &callable) {
                    Some(valid) => valid
                        .bind(py)
                        .call1((PyArray1::from_slice(py, s),))?
                        .is_truthy(),
                    // Cleared by the garbage collector (the generator is being destroyed).
                    None => Ok(true),
                }
            });
            or_abandon(Hook::Validity, &slot, verdict)
        };
        *lock(&self.validity) = Some(valid.unbind());
        inner.rebuild(|gene| gene.with_validity(check))
    }

    /// Move every decoded start state into the environment's valid set before the validity
    /// check: `project(state: np.ndarray) -> array-like | None` gets a new float32 array of
    /// `state_dim` values and returns the projected state (`state_dim` numbers; it may modify
    /// and return its argument) or None to keep it. A returned state that differs from the
    /// given one is counted (`RefitReport.projected`, `stats.projected`); one with NaN or inf
    /// is refused and replaced, never handed out. With a projection every decoded state is
    /// counted in `checked`. Nearest-buffered states are the environment's own and are not
    /// projected. It runs inside `end_episode`; calls it makes on this generator raise
    /// ReentrantCallError; if it raises or returns anything else, `end_episode` raises
    /// ProjectionCallbackError from it. Replaces any earlier callable. TypeError if not
    /// callable.
    fn set_projection(&self, project: Bound<'_, PyAny>) -> PyResult<()> {
        require_callable(&project, "project")?;
        let mut inner = self.enter()?;
        let slot = Arc::clone(&inner.callback_error);
        let callable = Arc::clone(&self.projection);
        let apply = move |s: &mut [f32]| -> bool {
            let outcome = Python::attach(|py| -> PyResult<bool> {
                // Cleared by the garbage collector: keep the state.
                let Some(project) = held_callable(py, &callable) else {
                    return Ok(false);
                };
                let out = project.bind(py).call1((PyArray1::from_slice(py, s),))?;
                if out.is_none() {
                    return Ok(false);
                }
                let state = state_array(&out)?;
                with_state(&state, |p| {
                    if p.len() != s.len() {
                        return Err(PyValueError::new_err(format!(
                            "the projection returned {} values for a state of {}",
                            p.len(),
                            s.len()
                        )));
                    }
                    let changed = p
                        .iter()
                        .zip(s.iter())
                        .any(|(a, b)| a.to_bits() != b.to_bits());
                    s.copy_from_slice(p);
                    Ok(changed)
                })?
            });
            or_abandon(Hook::Projection, &slot, outcome)
        };
        *lock(&self.projection) = Some(project.unbind());
        inner.rebuild(|gene| gene.with_projection(apply))
    }

    /// The model of the last refit (gene-core's versioned blob: normaliser, VAE, bandwidth), as
    /// bytes; gene's C sampler API loads it, on a host or a microcontroller. NoModelError before
    /// the first refit.
    fn save_model<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let inner = self.enter()?;
        match inner.gene()?.model_blob() {
            Some(blob) => Ok(PyBytes::new(py, blob)),
            None => Err(NoModelError::new_err(
                "no model yet: no refit has completed",
            )),
        }
    }

    /// The start states of the current period, a new float32 array of shape
    /// `(n, state_dim)` (`n` = 0 before the first refit).
    #[getter]
    fn starts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let inner = self.enter()?;
        let starts = inner.gene()?.starts();
        let flat: Vec<f32> = starts.iter().flatten().copied().collect();
        PyArray1::from_vec(py, flat).reshape([starts.len(), self.state_dim])
    }

    /// Counters over the generator's whole life.
    #[getter]
    fn stats(&self) -> PyResult<Stats> {
        let inner = self.enter()?;
        let s = inner.gene()?.stats();
        Ok(Stats {
            episodes: s.episodes,
            refits: s.refits,
            refused: s.refused,
            checked: s.checked,
            refusal_rate: s.refusal_rate,
            projected: s.projected,
            failed_buffered: s.failed_buffered,
            successful_buffered: s.successful_buffered,
            starts: s.starts,
        })
    }

    /// What the last refit saw and did; None before the first refit.
    #[getter]
    fn last_refit(&self) -> PyResult<Option<RefitReport>> {
        let inner = self.enter()?;
        Ok(inner.gene()?.refits().last().map(|r| RefitReport {
            refit: r.refit as u64,
            episode: r.episode,
            failed: r.failed as u64,
            successful: r.successful as u64,
            reconstruction_mse: f64::from(r.reconstruction_mse),
            spread_in_bandwidths: f64::from(r.spread_in_bandwidths),
            tries: r.tries as u64,
            refused: r.refused as u64,
            checked: r.checked as u64,
            projected: r.projected as u64,
            replaced_by_nearest: r.replaced_by_nearest as u64,
            starts: r.starts.len() as u64,
            train_seconds: r.times.train.as_secs_f64(),
            total_seconds: r.times.total().as_secs_f64(),
        }))
    }

    fn __traverse__(&self, visit: PyVisit<'_>) -> Result<(), PyTraverseError> {
        // Never blocks: a callable being replaced right now is visited next time.
        for held in [&self.validity, &self.projection] {
            if let Ok(callable) = held.try_lock() {
                visit.call(&*callable)?;
            }
        }
        Ok(())
    }

    fn __clear__(&self) {
        let callables = [&self.validity, &self.projection].map(|held| lock(held).take());
        drop(callables);
    }

    fn __repr__(&self) -> String {
        format!(
            "Generator(state_dim={}, period={}, p={}, latent_dim={}, seed={})",
            self.state_dim,
            self.config.period,
            self.config.p,
            self.config.vae.latent_dim,
            self.config.seed
        )
    }
}

/// A snapshot class: the struct (every field a read-only attribute), a constructor taking every
/// field in order (by position or keyword), `__reduce__` (so that a snapshot pickles and copies
/// as itself) and a `__repr__` that reads as that constructor's call. One field list for all four.
macro_rules! snapshot {
    ($(#[$doc:meta])* $name:ident { $($(#[$fdoc:meta])* $field:ident: $ty:ty,)* }) => {
        $(#[$doc])*
        #[pyclass(frozen, get_all, eq, module = "gene")]
        #[derive(Debug, Clone, PartialEq)]
        struct $name {
            $($(#[$fdoc])* $field: $ty,)*
        }

        #[pymethods]
        impl $name {
            #[new]
            #[pyo3(signature = ($($field),*))]
            #[allow(clippy::too_many_arguments)]
            fn new($($field: $ty),*) -> Self {
                Self { $($field),* }
            }

            fn __reduce__<'py>(
                slf: &Bound<'py, Self>,
            ) -> PyResult<(Bound<'py, pyo3::types::PyType>, Bound<'py, pyo3::types::PyTuple>)> {
                let py = slf.py();
                let s = slf.get();
                let fields: Vec<Bound<'py, PyAny>> =
                    vec![$(s.$field.into_pyobject(py)?.into_any()),*];
                Ok((slf.get_type(), pyo3::types::PyTuple::new(py, fields)?))
            }

            fn __repr__(&self) -> String {
                let fields: Vec<String> =
                    vec![$(format!(concat!(stringify!($field), "={:?}"), self.$field)),*];
                format!(concat!(stringify!($name), "({})"), fields.join(", "))
            }
        }
    };
}

snapshot! {
    /// Counters of a Generator over its whole life (a snapshot; read-only attributes).
    Stats {
        /// Episodes ended.
        episodes: u64,
        /// Refits completed.
        refits: u64,
        /// Decoded states the validity callable refused (or the projection left non-finite),
        /// over all refits.
        refused: u64,
        /// Decoded states checked by the validity or projection callable (refused included),
        /// over all refits.
        checked: u64,
        /// `refused / checked` (0 when nothing was checked).
        refusal_rate: f64,
        /// Decoded states the projection callable changed, over all refits.
        projected: u64,
        /// States in B0 (failed episodes) now.
        failed_buffered: u64,
        /// States in B1 (successful episodes) now.
        successful_buffered: u64,
        /// Start states of the current period (what `next_start` cycles through).
        starts: u64,
    }
}

snapshot! {
    /// What one refit saw and did (a snapshot; read-only attributes).
    RefitReport {
        /// 1 for the first refit.
        refit: u64,
        /// Episodes ended when it ran.
        episode: u64,
        /// |B0|, states of failed episodes trained on.
        failed: u64,
        /// |B1|, states of successful episodes trained on.
        successful: u64,
        /// VAE reconstruction error on the training states (normalised units).
        reconstruction_mse: f64,
        /// Largest per-axis extent of the encodings, in bandwidths (near 1: posterior collapse).
        spread_in_bandwidths: f64,
        /// Rejection-sampling draws.
        tries: u64,
        /// Decoded states the validity callable refused (or the projection left non-finite).
        refused: u64,
        /// Decoded states checked (refused included).
        checked: u64,
        /// Decoded states the projection callable changed.
        projected: u64,
        /// Refused decoded states finally replaced by nearest buffered states (0 with the
        /// nearest-buffered output, whose starts are all buffered states).
        replaced_by_nearest: u64,
        /// Start states generated (`period`, fewer only if even buffered states were refused).
        starts: u64,
        /// Wall time of VAE training, in seconds (measured only; never affects a result).
        train_seconds: f64,
        /// Wall time of the whole refit, in seconds (measured only).
        total_seconds: f64,
    }
}

/// The compiled part of the `gene` package.
#[pymodule]
fn _gene(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<Generator>()?;
    m.add_class::<Stats>()?;
    m.add_class::<RefitReport>()?;
    m.add_function(wrap_pyfunction!(_host_defaults, m)?)?;
    m.add("GeneError", py.get_type::<GeneError>())?;
    m.add("TrainingFailedError", py.get_type::<TrainingFailedError>())?;
    m.add(
        "TrainingDivergedError",
        py.get_type::<TrainingDivergedError>(),
    )?;
    m.add(
        "TooManyRejectionsError",
        py.get_type::<TooManyRejectionsError>(),
    )?;
    m.add("NoModelError", py.get_type::<NoModelError>())?;
    m.add("ReentrantCallError", py.get_type::<ReentrantCallError>())?;
    m.add(
        "ValidityCallbackError",
        py.get_type::<ValidityCallbackError>(),
    )?;
    m.add(
        "ProjectionCallbackError",
        py.get_type::<ProjectionCallbackError>(),
    )?;
    m.add("InternalError", py.get_type::<InternalError>())?;
    m.add("MAX_STATE_DIM", MAX_STATE_DIM)?;
    Ok(())
}
