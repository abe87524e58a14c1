//! The one thread cap of every front end: the CLI's `--threads`, the environment variables
//! (`RAYON_NUM_THREADS`, and in Python `OMP_NUM_THREADS`), and Python's `n_threads` and
//! threadpoolctl's `threadpool_limits`.
//!
//! A pool larger than the machine's cores only waits on itself, and starting 100 000 threads
//! takes minutes before it fails (rayon then panics). A count asked for by name
//! (`--threads`, `n_threads`) above [`max_threads`] is refused ([`check_count`]); one that
//! comes from the environment or from threadpoolctl, which a launcher may set for many
//! libraries at once, is lowered to the cap with one warning line ([`capped`]). Pools are
//! built with rayon's `ThreadPoolBuilder`, whose failure is an error, never a panic.

use crate::error::{Error, Result};

/// The fewest threads the cap allows, on any machine.
pub const MIN_CAP: usize = 1024;

/// The stack each worker thread reserves (Rust's default for spawned threads, which rayon
/// keeps), counted against the memory limit: `ulimit -v` counts it too.
pub const THREAD_STACK_BYTES: u64 = 2 << 20;

/// The variables rayon reads for the size of its global pool, in its order.
pub const RAYON_VARS: [&str; 2] = ["RAYON_NUM_THREADS", "RAYON_RS_NUM_CPUS"];

/// The machine's logical cores (1 where it cannot be read).
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The most threads any pool gets: 4 × the cores, and at least [`MIN_CAP`].
pub fn max_threads() -> usize {
    cores().saturating_mul(4).max(MIN_CAP)
}

/// Refuses a thread count asked for by name (`what`: `--threads 100000`, `n_threads=...`):
/// 0, above [`max_threads`], or with stacks above the memory limit.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `what` and the cap.
pub fn check_count(what: &str, n: usize) -> Result<()> {
    if n == 0 {
        return Err(Error::InvalidParameter(format!(
            "{what}: at least 1 thread"
        )));
    }
    let cap = max_threads();
    if n > cap {
        return Err(Error::InvalidParameter(format!(
            "{what}: at most {cap} threads (this machine has {} cores)",
            cores()
        )));
    }
    let stacks = (n as u64).saturating_mul(THREAD_STACK_BYTES);
    crate::io::check_memory(&format!("{what} (the threads' stacks)"), stacks)
}

/// A thread count that came from `source` (an environment variable, threadpoolctl), lowered
/// to [`max_threads`] (and raised to 1); with the warning line to print when it was lowered.
pub fn capped(source: &str, n: usize) -> (usize, Option<String>) {
    let cap = max_threads();
    match n {
        0 => (1, None),
        n if n > cap => (
            cap,
            Some(format!(
                "warning: {source}: {n} threads is more than the cap of {cap} (4 × the {} \
                 cores, at least {MIN_CAP}); using {cap}",
                cores()
            )),
        ),
        n => (n, None),
    }
}

/// The first of `vars` that holds a count ≥ 1 (as rayon reads them: a value that is not a
/// number is passed over), with the variable's name; `None` when none does.
pub fn from_environment(vars: &[&str]) -> Option<(String, usize)> {
    vars.iter().find_map(|var| {
        let n = std::env::var(var).ok()?.trim().parse::<usize>().ok()?;
        (n >= 1).then(|| (var.to_string(), n))
    })
}

/// The count of the environment's `vars` ([`from_environment`]) lowered to the cap
/// ([`capped`]), with the warning line; `None` when no variable holds a count.
pub fn environment_limit(vars: &[&str]) -> Option<(usize, Option<String>)> {
    let (var, n) = from_environment(vars)?;
    Some(capped(&format!("{var}={n}"), n))
}

/// A rayon pool of `n` threads named `bidirnet-<i>`; a count that cannot start is an error.
///
/// # Errors
/// [`Error::InvalidParameter`] when the system refuses the threads.
pub fn pool(n: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(|i| format!("bidirnet-{i}"))
        .build()
        .map_err(|e| Error::InvalidParameter(format!("cannot start {n} threads: {e}")))
}

/// Sizes rayon's global pool to `n` threads before anything uses it (a later call, once the
/// pool is built, is an error).
///
/// # Errors
/// [`Error::InvalidParameter`] when the system refuses the threads or the pool exists.
pub fn build_global(n: usize) -> Result<()> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .map_err(|e| Error::InvalidParameter(format!("cannot start {n} threads: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_is_at_least_min_cap_and_four_per_core() {
        assert!(max_threads() >= MIN_CAP);
        assert!(max_threads() >= 4 * cores());
    }

    #[test]
    fn a_count_from_the_environment_is_lowered_to_the_cap_with_one_line() {
        let cap = max_threads();
        assert_eq!(capped("RAYON_NUM_THREADS=4", 4), (4, None));
        assert_eq!(capped("x", 0), (1, None));
        let (n, warning) = capped("RAYON_NUM_THREADS=1000000000", 1_000_000_000);
        assert_eq!(n, cap);
        let warning = warning.expect("a warning");
        assert!(
            warning.starts_with("warning: RAYON_NUM_THREADS=1000000000"),
            "{warning}"
        );
        assert_eq!(warning.lines().count(), 1);
    }

    #[test]
    fn a_count_asked_for_by_name_above_the_cap_is_refused() {
        let e = check_count("--threads 100000000", 100_000_000).unwrap_err();
        assert!(e.to_string().contains("at most"), "{e}");
        assert!(check_count("--threads 0", 0).is_err());
        check_count("--threads 2", 2).unwrap();
    }
}
