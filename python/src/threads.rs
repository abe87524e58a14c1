//! The library's threads from Python: every entry point runs its work on a rayon pool of
//! `n_threads` threads (the CLI's `--threads`; results do not depend on it, the library's
//! reductions and GEMM split the work the same way for any count), or, with `n_threads=None`,
//! of the process's limit.
//!
//! The limit starts at `RAYON_NUM_THREADS`, else `OMP_NUM_THREADS` (what joblib's loky
//! workers, Dask's nanny and Ray set in the processes they start, to size OpenMP and BLAS),
//! else every core; threadpoolctl reads and changes it through the two C functions below
//! (`bidirnet/_threads.py` registers the controller), so `threadpool_limits(1)` limits the
//! library as it limits BLAS.
//!
//! Every count passes the library's one cap ([`bidirnet::threads`]): an `n_threads` above it
//! is a `ValueError`; the environment's count, or threadpoolctl's, is lowered to it, and the
//! next call says so once in a `RuntimeWarning`.
//!
//! The work runs on a pool thread while the calling thread waits without the GIL, checking
//! Python's signals every 100 ms ([`run_interruptible`]): only the main thread can run
//! Python's Ctrl-C handler.

use pyo3::exceptions::{PyRuntimeWarning, PyValueError};
use pyo3::prelude::*;
use std::collections::HashMap;
use std::ffi::{c_char, c_int};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex, OnceLock};
use std::time::Duration;

/// The process's thread limit; 0 until first read.
static LIMIT: AtomicUsize = AtomicUsize::new(0);

/// The warning of a count lowered to the cap, for the next call to give Python.
static LOWERED: Mutex<Option<String>> = Mutex::new(None);

/// The environment variables of the limit, in their order.
const VARS: [&str; 2] = ["RAYON_NUM_THREADS", "OMP_NUM_THREADS"];

/// Keeps `warning` (a count lowered to the cap) for the next call to give Python.
fn lowered(warning: Option<String>) {
    if let Some(w) = warning {
        *LOWERED.lock().unwrap_or_else(|e| e.into_inner()) = Some(w);
    }
}

/// The pools built so far, by size (a pool is kept for the life of the process, so that
/// repeated calls do not start threads again).
static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();

/// How often the waiting thread runs Python's signal handlers.
const SIGNAL_CHECK: Duration = Duration::from_millis(100);

/// The first of `RAYON_NUM_THREADS`, `OMP_NUM_THREADS` that holds a count ≥ 1 (lowered to
/// the cap, its warning kept), else every core.
fn limit_from_environment() -> usize {
    match bidirnet::threads::environment_limit(&VARS) {
        Some((n, warning)) => {
            lowered(warning);
            n
        }
        None => bidirnet::threads::cores(),
    }
}

/// The process's thread limit (what `n_threads=None` gets).
pub(crate) fn limit() -> usize {
    match LIMIT.load(Ordering::Relaxed) {
        0 => {
            let n = limit_from_environment();
            // A concurrent first read may have stored it already (the same value, or one
            // set through threadpoolctl meanwhile, which wins).
            match LIMIT.compare_exchange(0, n, Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => n,
                Err(set) => set,
            }
        }
        n => n,
    }
}

/// Sizes the matrixmultiply pool of the f64 products (the conv front end's whitening) from
/// the environment's limit, as the CLI does from `--threads`: it reads `MATMUL_NUM_THREADS`
/// once, and would otherwise take every physical core (at most 4) in a loky or Dask worker.
/// Nothing is set in a process that the environment does not limit.
pub(crate) fn size_matmul_pool() {
    let limited = VARS.iter().any(|v| std::env::var_os(v).is_some());
    if limited && std::env::var_os("MATMUL_NUM_THREADS").is_none() {
        std::env::set_var("MATMUL_NUM_THREADS", limit_from_environment().to_string());
    }
}

/// The thread count of a call: `n_threads` (refused above the cap), or the process's limit
/// (a count lowered to the cap says so once, in a `RuntimeWarning`).
pub(crate) fn resolve(py: Python<'_>, n_threads: Option<usize>) -> PyResult<usize> {
    match n_threads {
        None => {
            let n = limit();
            let warning = LOWERED.lock().unwrap_or_else(|e| e.into_inner()).take();
            if let Some(w) = warning {
                let w = w.strip_prefix("warning: ").unwrap_or(&w);
                PyErr::warn(
                    py,
                    &py.get_type::<PyRuntimeWarning>(),
                    &std::ffi::CString::new(w)?,
                    1,
                )?;
            }
            Ok(n)
        }
        Some(0) => Err(PyValueError::new_err(
            "invalid parameter: n_threads must be at least 1 (or None: every core)",
        )),
        Some(n) => {
            bidirnet::threads::check_count(&format!("n_threads={n}"), n)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            Ok(n)
        }
    }
}

/// The pool of `threads` threads, built on first use.
fn pool(threads: usize) -> PyResult<Arc<rayon::ThreadPool>> {
    let pools = POOLS.get_or_init(|| Mutex::new(HashMap::new()));
    let mut pools = pools.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = pools.get(&threads) {
        return Ok(p.clone());
    }
    let p = bidirnet::threads::pool(threads).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let p = Arc::new(p);
    pools.insert(threads, p.clone());
    Ok(p)
}

/// `work` on the pool of `n_threads` (see [`resolve`]), the GIL released; with the number
/// of threads it saw (`rayon::current_num_threads` inside the pool).
pub(crate) fn run<T: Send>(
    py: Python<'_>,
    n_threads: Option<usize>,
    work: impl FnOnce() -> T + Send,
) -> PyResult<(T, usize)> {
    let pool = pool(resolve(py, n_threads)?)?;
    Ok(py.detach(|| pool.install(|| (work(), rayon::current_num_threads()))))
}

/// As [`run`], for work that may take long: meanwhile the calling thread runs Python's
/// signal handlers every 100 ms, and when one raises (Ctrl-C: `KeyboardInterrupt`) sets
/// `stop`, which the work's observer polls. Returns the work's result, the threads it saw,
/// and the exception raised, if any.
pub(crate) fn run_interruptible<T: Send>(
    py: Python<'_>,
    n_threads: Option<usize>,
    stop: &AtomicBool,
    work: impl FnOnce() -> T + Send,
) -> PyResult<(T, usize, Option<PyErr>)> {
    let pool = pool(resolve(py, n_threads)?)?;
    let (out, raised) = py.detach(|| {
        let (done_tx, done_rx) = mpsc::channel::<()>();
        std::thread::scope(|s| {
            let worker = s.spawn(move || {
                let out = pool.install(|| (work(), rayon::current_num_threads()));
                // The receiver waits until this send (or until the sender is dropped by a
                // panic, which join below re-raises).
                let _ = done_tx.send(());
                out
            });
            let mut raised = None;
            while let Err(mpsc::RecvTimeoutError::Timeout) = done_rx.recv_timeout(SIGNAL_CHECK) {
                if raised.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        stop.store(true, Ordering::Relaxed);
                        raised = Some(e);
                    }
                }
            }
            match worker.join() {
                Ok(out) => (out, raised),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        })
    });
    Ok((out.0, out.1, raised))
}

/// threadpoolctl's `get_num_threads`: the process's thread limit.
#[no_mangle]
pub extern "C" fn bidirnet_get_num_threads() -> c_int {
    c_int::try_from(limit()).unwrap_or(c_int::MAX)
}

/// threadpoolctl's `set_num_threads`: sets the process's thread limit (at least 1, at most
/// the cap: a count above it is lowered, and the next call warns).
#[no_mangle]
pub extern "C" fn bidirnet_set_num_threads(n: c_int) {
    let n = usize::try_from(n).unwrap_or(1).max(1);
    let (n, warning) = bidirnet::threads::capped(&format!("threadpool_limits({n})"), n);
    lowered(warning);
    LIMIT.store(n, Ordering::Relaxed);
}

/// threadpoolctl's `get_version`: the package's version, NUL-terminated.
#[no_mangle]
pub extern "C" fn bidirnet_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The process's thread limit (`n_threads=None`), as threadpoolctl sees it.
#[pyfunction]
fn thread_limit() -> usize {
    limit()
}

/// The most threads a call may take (4 × the cores, at least 1024): a larger `n_threads` is
/// refused, a larger limit from the environment or threadpoolctl lowered to it.
#[pyfunction]
fn max_threads() -> usize {
    bidirnet::threads::max_threads()
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(thread_limit, m)?)?;
    m.add_function(wrap_pyfunction!(max_threads, m)?)?;
    Ok(())
}
