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
//! The work runs on a pool thread while the calling thread waits without the GIL, checking
//! Python's signals every 100 ms ([`run_interruptible`]): only the main thread can run
//! Python's Ctrl-C handler.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::collections::HashMap;
use std::ffi::{c_char, c_int};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex, OnceLock};
use std::time::Duration;

/// The process's thread limit; 0 until first read.
static LIMIT: AtomicUsize = AtomicUsize::new(0);

/// The pools built so far, by size (a pool is kept for the life of the process, so that
/// repeated calls do not start threads again).
static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();

/// How often the waiting thread runs Python's signal handlers.
const SIGNAL_CHECK: Duration = Duration::from_millis(100);

/// The first of `RAYON_NUM_THREADS`, `OMP_NUM_THREADS` that holds a count ≥ 1, else every
/// core.
fn limit_from_environment() -> usize {
    ["RAYON_NUM_THREADS", "OMP_NUM_THREADS"]
        .iter()
        .filter_map(|var| std::env::var(var).ok())
        .filter_map(|v| v.trim().parse::<usize>().ok())
        .find(|&n| n >= 1)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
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
    let limited = ["RAYON_NUM_THREADS", "OMP_NUM_THREADS"]
        .iter()
        .any(|v| std::env::var_os(v).is_some());
    if limited && std::env::var_os("MATMUL_NUM_THREADS").is_none() {
        std::env::set_var("MATMUL_NUM_THREADS", limit_from_environment().to_string());
    }
}

/// The thread count of a call: `n_threads`, or the process's limit.
pub(crate) fn resolve(n_threads: Option<usize>) -> PyResult<usize> {
    match n_threads {
        None => Ok(limit()),
        Some(0) => Err(PyValueError::new_err(
            "invalid parameter: n_threads must be at least 1 (or None: every core)",
        )),
        Some(n) => Ok(n),
    }
}

/// The pool of `threads` threads, built on first use.
fn pool(threads: usize) -> PyResult<Arc<rayon::ThreadPool>> {
    let pools = POOLS.get_or_init(|| Mutex::new(HashMap::new()));
    let mut pools = pools.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = pools.get(&threads) {
        return Ok(p.clone());
    }
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("bidirnet-{i}"))
        .build()
        .map_err(|e| PyValueError::new_err(format!("cannot start {threads} threads: {e}")))?;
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
    let pool = pool(resolve(n_threads)?)?;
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
    let pool = pool(resolve(n_threads)?)?;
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

/// threadpoolctl's `set_num_threads`: sets the process's thread limit (at least 1).
#[no_mangle]
pub extern "C" fn bidirnet_set_num_threads(n: c_int) {
    let n = usize::try_from(n).unwrap_or(1).max(1);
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

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(thread_limit, m)?)?;
    Ok(())
}
