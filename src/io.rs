//! Crash-safe file output: every file is written to a temporary file in the same directory and
//! renamed into place, so that a run killed at any moment leaves the old file or the new one,
//! never a torn one. A node that is not a regular file is never replaced ([`output_target`]):
//! a FIFO, a character device (`/dev/null`, a terminal) or a standard stream (`-`,
//! `/dev/stdout`) is written into, anything else refused. On the input side, [`open_regular`] refuses what is not a regular file
//! (a FIFO would block the reader forever, a directory fails obscurely), [`read_text`] is
//! the one reader of every text input (experiment files, CSV, JSON) with a size limit
//! ([`MAX_TEXT_FILE`]), and [`inside`] resolves a file name read from data inside the
//! folder it belongs to, symbolic links included ([`resolves_inside`]).

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Component, Path, PathBuf};

/// The memory limit in bytes; 0: not set yet (the default, [`default_memory_limit`]).
static MEMORY_LIMIT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The default memory limit: 3/4 of the smaller of the machine's physical memory
/// (`/proc/meminfo`'s `MemTotal`) and the process' address-space limit (`ulimit -v`);
/// 4 GiB where neither can be read.
pub fn default_memory_limit() -> u64 {
    let field = |text: &str, key: &str, unit: u64| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        let n: u64 = line[key.len()..].split_whitespace().next()?.parse().ok()?;
        Some(n.saturating_mul(unit))
    };
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| field(&t, "MemTotal:", 1024));
    // "Max address space  <soft> <hard> bytes"; "unlimited" does not parse.
    let ulimit = std::fs::read_to_string("/proc/self/limits")
        .ok()
        .and_then(|t| field(&t, "Max address space", 1));
    match (total, ulimit) {
        (None, None) => 4 << 30,
        (a, b) => a.unwrap_or(u64::MAX).min(b.unwrap_or(u64::MAX)) / 4 * 3,
    }
}

/// The memory limit every size read from input is checked against (`--max-memory`).
pub fn memory_limit() -> u64 {
    match MEMORY_LIMIT.load(std::sync::atomic::Ordering::Relaxed) {
        0 => {
            let d = default_memory_limit();
            MEMORY_LIMIT.store(d, std::sync::atomic::Ordering::Relaxed);
            d
        }
        n => n,
    }
}

/// Sets the memory limit (`--max-memory`); 0 restores the default.
pub fn set_memory_limit(bytes: u64) {
    MEMORY_LIMIT.store(bytes, std::sync::atomic::Ordering::Relaxed);
}

/// The process' peak resident memory in bytes (`VmHWM` of `/proc/self/status`), where the
/// system tells it.
pub fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses `bytes` (what `what` would need) above the [`memory_limit`], before allocating.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `what`, the need and the limit.
pub fn check_memory(what: &str, bytes: u64) -> Result<()> {
    let limit = memory_limit();
    if bytes <= limit {
        return Ok(());
    }
    Err(Error::InvalidParameter(format!(
        "{what} needs about {} MiB, more than the memory limit of {} MiB \
         (--max-memory raises it)",
        bytes.div_ceil(1 << 20),
        limit >> 20
    )))
}

/// One running account of the memory a command holds, charged by each stage before it
/// allocates, so that what several stages (five batches, the decoded objects of a pickle, the
/// rows built from them) hold together is checked against the [`memory_limit`], not each
/// alone. A stage that frees what it held gives it back ([`MemoryAccount::release`]).
#[derive(Debug)]
pub struct MemoryAccount {
    limit: u64,
    held: std::sync::atomic::AtomicU64,
}

impl Default for MemoryAccount {
    fn default() -> Self {
        Self::new()
    }
}

impl MemoryAccount {
    /// An empty account under the [`memory_limit`].
    pub fn new() -> Self {
        Self {
            limit: memory_limit(),
            held: std::sync::atomic::AtomicU64::new(0),
        }
    }

    /// An empty account under a limit of `bytes` (tests; a library caller's own budget).
    pub fn with_limit(bytes: u64) -> Self {
        Self {
            limit: bytes,
            held: std::sync::atomic::AtomicU64::new(0),
        }
    }

    /// What the stages hold now, in bytes.
    pub fn held(&self) -> u64 {
        self.held.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// What is left under the limit, in bytes.
    pub fn left(&self) -> u64 {
        self.limit.saturating_sub(self.held())
    }

    /// Charges `bytes` for `what`, or refuses them when the account would pass the limit.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `what`, its need, what is held already and the limit.
    pub fn charge(&self, what: &str, bytes: u64) -> Result<()> {
        use std::sync::atomic::Ordering::Relaxed;
        let held = self.held();
        if held.saturating_add(bytes) > self.limit {
            let already = match held {
                0 => String::new(),
                h => format!(" beside the {} MiB held already", h.div_ceil(1 << 20)),
            };
            return Err(Error::InvalidParameter(format!(
                "{what} needs about {} MiB{already}, more than the memory limit of {} MiB \
                 (--max-memory raises it)",
                bytes.div_ceil(1 << 20),
                self.limit >> 20
            )));
        }
        self.held.fetch_add(bytes, Relaxed);
        Ok(())
    }

    /// Gives back `bytes` charged earlier.
    pub fn release(&self, bytes: u64) {
        use std::sync::atomic::Ordering::Relaxed;
        let _ = self
            .held
            .fetch_update(Relaxed, Relaxed, |h| Some(h.saturating_sub(bytes)));
    }

    /// An empty vector with room for `n` elements, charged to the account and reserved
    /// fallibly (see [`try_with_capacity`]).
    pub fn vec<T>(&self, what: &str, n: usize) -> Result<Vec<T>> {
        let bytes = (n as u64).saturating_mul(std::mem::size_of::<T>() as u64);
        self.charge(what, bytes)?;
        try_with_capacity(what, n)
    }
}

/// An empty vector with room for `n` elements, for a size read from input:
/// [`check_memory`]ed, then reserved fallibly (an allocation failure is an error, not an
/// abort).
pub fn try_with_capacity<T>(what: &str, n: usize) -> Result<Vec<T>> {
    let bytes = (n as u64).saturating_mul(std::mem::size_of::<T>() as u64);
    check_memory(what, bytes)?;
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        Error::InvalidParameter(format!("{what}: cannot allocate {} MiB", bytes >> 20))
    })?;
    Ok(v)
}

/// A zeroed vector of `n` elements for a size read from input (see [`try_with_capacity`]).
pub fn try_zeroed<T: Clone + Default>(what: &str, n: usize) -> Result<Vec<T>> {
    let mut v = try_with_capacity(what, n)?;
    v.resize(n, T::default());
    Ok(v)
}

/// The largest text input (experiment file, score CSV, JSON description) read: 256 MiB.
pub const MAX_TEXT_FILE: u64 = 256 << 20;

/// Where the bytes of an output go: what the path names decides it, so that no node that is
/// not a regular file is ever replaced.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OutputTarget {
    /// A regular file (or none yet), replaced atomically; symbolic links resolved, so that a
    /// link to a file keeps pointing at it.
    File(PathBuf),
    /// A FIFO or a character device (a terminal, `/dev/null`): written into, never replaced.
    Through(PathBuf),
    /// `-`, `/dev/stdout`, `/dev/fd/1`, `/proc/self/fd/1`: the standard output.
    Stdout,
    /// `/dev/stderr`, `/dev/fd/2`, `/proc/self/fd/2`: the standard error.
    Stderr,
}

/// The longest file name (one path component) that Linux and most file systems take
/// (`NAME_MAX`).
pub const NAME_MAX: usize = 255;

/// What writing to `path` would do ([`OutputTarget`]), or why it is refused: a folder, a
/// block device, a socket, or a regular file reached through an open descriptor
/// (`/proc/self/fd/N`), whose replacement would not be the file the descriptor holds. A
/// symbolic link to a file not there yet names that file.
pub fn output_target(path: &Path) -> Result<OutputTarget> {
    if let Some(std) = standard_stream(path) {
        return Ok(std);
    }
    let node = match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(OutputTarget::File(path.to_path_buf()))
        }
        Err(e) => return Err(Error::io(path, e)),
        Ok(m) => m,
    };
    let linked = node.file_type().is_symlink();
    let meta = if linked {
        match std::fs::metadata(path) {
            // A link to a file not there yet: the file is created, the link kept.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(OutputTarget::File(link_end(path)));
            }
            Err(e) => return Err(Error::io(path, e)),
            Ok(m) => m,
        }
    } else {
        node
    };
    let kind = meta.file_type();
    if kind.is_dir() {
        return Err(Error::format(path, "the output file is a folder"));
    }
    if kind.is_file() && !linked {
        return Ok(OutputTarget::File(path.to_path_buf()));
    }
    if kind.is_file() {
        if through_descriptor(path) {
            return Err(Error::format(
                path,
                "names an open descriptor of a regular file; give the file's own path",
            ));
        }
        let real = path.canonicalize().map_err(|e| Error::io(path, e))?;
        return Ok(OutputTarget::File(real));
    }
    if is_fifo_or_terminal(&kind) {
        return Ok(OutputTarget::Through(path.to_path_buf()));
    }
    Err(Error::format(
        path,
        "the output is neither a regular file, a FIFO nor a character device (a block device \
         or a socket); not written",
    ))
}

/// Where the chain of symbolic links from `path` ends (a path that does not exist yet),
/// each link read relative to its own folder.
fn link_end(path: &Path) -> PathBuf {
    let mut hop = path.to_path_buf();
    // 40: the kernel's own limit on the links of one lookup (MAXSYMLINKS).
    for _ in 0..40 {
        match std::fs::read_link(&hop) {
            Ok(next) => hop = parent_or_dot(&hop).join(next),
            Err(_) => break,
        }
    }
    hop
}

/// The standard stream a path names by convention, if any.
fn standard_stream(path: &Path) -> Option<OutputTarget> {
    let text = path.to_str()?;
    match text {
        "-" | "/dev/stdout" | "/dev/fd/1" | "/proc/self/fd/1" => Some(OutputTarget::Stdout),
        "/dev/stderr" | "/dev/fd/2" | "/proc/self/fd/2" => Some(OutputTarget::Stderr),
        _ => None,
    }
}

/// Whether the symbolic link `path`, or a link it leads through, lies in a folder of `/proc`
/// (`/proc/self/fd/N`, `/dev/fd/N`): a link to an open descriptor rather than to a path.
fn through_descriptor(path: &Path) -> bool {
    let mut hop = path.to_path_buf();
    // 40: the kernel's own limit on the links of one lookup (MAXSYMLINKS).
    for _ in 0..40 {
        let parent = parent_or_dot(&hop).to_path_buf();
        if parent.canonicalize().is_ok_and(|d| d.starts_with("/proc")) {
            return true;
        }
        match std::fs::read_link(&hop) {
            Ok(next) => hop = parent.join(next),
            Err(_) => return false,
        }
    }
    false
}

#[cfg(unix)]
fn is_fifo_or_terminal(kind: &std::fs::FileType) -> bool {
    use std::os::unix::fs::FileTypeExt;
    kind.is_fifo() || kind.is_char_device()
}

#[cfg(not(unix))]
fn is_fifo_or_terminal(_: &std::fs::FileType) -> bool {
    false
}

/// Writes `bytes` into the FIFO or character device `path` (see [`OutputTarget::Through`]).
/// A FIFO is opened without waiting: one that nobody reads is an error, not a hang.
fn write_through(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut file = open_through(path).map_err(|e| match no_reader(&e) {
        true => Error::format(path, "a FIFO that nobody reads; not written"),
        false => Error::io(path, e),
    })?;
    file.write_all(bytes)
        .and_then(|()| file.flush())
        .map_err(|e| Error::io(path, e))
}

#[cfg(unix)]
fn open_through(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::AsRawFd;
    let file = std::fs::OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    // Blocking again for the writes: a reader slower than us is waited for.
    let fd = file.as_raw_fd();
    // SAFETY: fcntl on a descriptor this function owns, with integer arguments only.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    if flags < 0 || unsafe { libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(file)
}

/// Whether opening a FIFO failed for want of a reader (`ENXIO` of a non-blocking open).
#[cfg(unix)]
fn no_reader(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(libc::ENXIO)
}

#[cfg(not(unix))]
fn no_reader(_: &std::io::Error) -> bool {
    false
}

#[cfg(not(unix))]
fn open_through(path: &Path) -> std::io::Result<std::fs::File> {
    std::fs::OpenOptions::new().write(true).open(path)
}

/// Writes `bytes` to `path`: a regular file atomically (temporary file + fsync + rename), a
/// FIFO, a terminal or a standard stream by writing into it ([`output_target`]); nothing
/// that is not a regular file is ever replaced.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    match output_target(path)? {
        OutputTarget::File(file) => replace_file(&file, bytes).map_err(|e| Error::io(path, e)),
        OutputTarget::Through(node) => write_through(&node, bytes),
        OutputTarget::Stdout => {
            let mut out = std::io::stdout().lock();
            out.write_all(bytes)
                .and_then(|()| out.flush())
                .map_err(|e| Error::io(path, e))
        }
        OutputTarget::Stderr => std::io::stderr()
            .lock()
            .write_all(bytes)
            .map_err(|e| Error::io(path, e)),
    }
}

/// The atomic replacement of the regular file `path` by `bytes`; the temporary is removed on
/// failure.
fn replace_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = parent_or_dot(path);
    std::fs::create_dir_all(dir)?;
    let tmp = temp_path(path);
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// `path`'s folder, `.` for a bare file name.
fn parent_or_dot(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// `.<name>.tmp<pid>` beside `path`, hidden and distinct per process; `<name>` is cut so that
/// the whole fits [`NAME_MAX`] whatever the length of the final name.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    parent_or_dot(path).join(temp_name(&name, std::process::id()))
}

/// The name of [`temp_path`] for the final name `name` and the process `pid`.
fn temp_name(name: &str, pid: u32) -> String {
    let suffix = format!(".tmp{pid}");
    let mut keep = NAME_MAX.saturating_sub(1 + suffix.len()).min(name.len());
    while !name.is_char_boundary(keep) {
        keep -= 1;
    }
    format!(".{}{suffix}", &name[..keep])
}

/// The process whose [`temp_name`] for `name` the entry `entry` is, if it is one.
fn temp_owner(entry: &str, name: &str) -> Option<u32> {
    let (_, digits) = entry.rsplit_once(".tmp")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let pid: u32 = digits.parse().ok()?;
    (temp_name(name, pid) == entry).then_some(pid)
}

/// Whether the process `pid` may still be running (`kill(pid, 0)`: it exists, or it exists
/// and is another user's); a pid that no process can have (0, past `i32::MAX`) counts as
/// running, so that nothing is removed on its account.
#[cfg(unix)]
fn process_alive(pid: u32) -> bool {
    let Ok(id) = libc::pid_t::try_from(pid) else {
        return true;
    };
    if id <= 0 {
        return true;
    }
    // SAFETY: signal 0 sends nothing; it only checks that the process exists.
    if unsafe { libc::kill(id, 0) } == 0 {
        return true;
    }
    std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
}

#[cfg(not(unix))]
fn process_alive(_: u32) -> bool {
    true
}

/// Removes the stage folders of `out` ([`StagedFolder`]: `.<name>.tmp<pid>` beside it) that
/// a process killed before its commit left behind: only folders (a link of that name is
/// left alone, and nothing is followed), only of this name, only where no process `pid`
/// runs any more. The stage of a run still going on, this process' own, is kept.
fn remove_dead_stages(out: &Path) {
    let (Some(name), Some(parent)) = (out.file_name(), out.parent()) else {
        return;
    };
    let name = name.to_string_lossy();
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for entry in entries.flatten() {
        let entry_name = entry.file_name();
        let Some(pid) = entry_name.to_str().and_then(|e| temp_owner(e, &name)) else {
            continue;
        };
        let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
        if is_dir && pid != std::process::id() && !process_alive(pid) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// Opens `path` for reading if it is a regular file (symlinks followed).
///
/// # Errors
/// [`Error::Io`] if it cannot be inspected or opened; [`Error::Format`] if it is a directory,
/// a FIFO, a device or a socket.
pub fn open_regular(path: &Path) -> Result<std::fs::File> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::format(path, "not a regular file"));
    }
    std::fs::File::open(path).map_err(|e| Error::io(path, e))
}

/// Reads all of the regular file `path` (see [`open_regular`]).
pub fn read_regular(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let mut bytes = Vec::new();
    open_regular(path)?
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    Ok(bytes)
}

/// Reads the regular file `path`, refusing one longer than `max` bytes (from its size before
/// reading, and counted while reading, so that a file that grows, or a special file, cannot
/// exhaust memory) or one whose bytes exceed the memory limit.
pub fn read_limited(path: &Path, max: u64) -> Result<Vec<u8>> {
    use std::io::Read;
    let file = open_regular(path)?;
    let too_long = || Error::format(path, format!("larger than the limit of {} MiB", max >> 20));
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if len > max {
        return Err(too_long());
    }
    // Room for the announced bytes at once (no doubling while reading), the limit checked.
    let what = format!(
        "{}: reading its {} MiB",
        path.display(),
        len.div_ceil(1 << 20)
    );
    let mut bytes = try_with_capacity(&what, len as usize + 1)?;
    file.take(max.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max {
        return Err(too_long());
    }
    Ok(bytes)
}

/// Reads the regular UTF-8 text file `path` of at most [`MAX_TEXT_FILE`] bytes.
pub fn read_text(path: &Path) -> Result<String> {
    String::from_utf8(read_limited(path, MAX_TEXT_FILE)?)
        .map_err(|e| Error::format(path, format!("not UTF-8 text: {e}")))
}

/// `dir/name` for a file name `name` read from `origin` (a data file): a relative path of
/// normal components only, so that it stays inside `dir` — an absolute path, `..`, or an
/// empty name is refused, naming `origin` and the entry, and so is a path that leads out of
/// `dir` through a symbolic link ([`resolves_inside`]).
pub fn inside(dir: &Path, name: &str, origin: &Path) -> Result<PathBuf> {
    let rel = Path::new(name);
    let plain = !name.is_empty() && rel.components().all(|c| matches!(c, Component::Normal(_)));
    if !plain {
        return Err(Error::format(
            origin,
            format!(
                "entry {}: a file name must stay inside {} (no absolute path, no `..`)",
                crate::error::excerpt(name),
                dir.display()
            ),
        ));
    }
    let path = dir.join(rel);
    resolves_inside(dir, &path)?;
    Ok(path)
}

/// Refuses `path`, a file or folder of the data folder `root`, when it resolves (through
/// symbolic links) outside `root`: a downloaded data set stays inside its folder, so that it
/// cannot have a file elsewhere read (and quoted in an error message). A path that does not
/// exist passes (its reader says so).
pub fn resolves_inside(root: &Path, path: &Path) -> Result<()> {
    let (Ok(base), Ok(real)) = (root.canonicalize(), path.canonicalize()) else {
        return Ok(());
    };
    if real.starts_with(&base) {
        return Ok(());
    }
    Err(Error::format(
        path,
        format!(
            "a symbolic link out of the data folder {} (to {}); copy the file in, or give \
             its own folder",
            root.display(),
            real.display()
        ),
    ))
}

/// Checks an output folder before any work: `dir` is created if absent, must be a folder one
/// can write into, and must not lie inside (or be) one of the input folders `inputs` (a run
/// would otherwise mix its results into the next run's data). Input files are skipped.
pub fn prepare_out(dir: &Path, inputs: &[&Path]) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::format(dir, "the output folder is a file"));
    }
    // Resolved before the folder is created: a refused folder is not left inside the data
    // (an empty class folder in an image folder would change the next run's classes).
    let out = resolved(dir)?;
    for input in inputs.iter().filter(|p| p.is_dir()) {
        let data = input.canonicalize().map_err(|e| Error::io(*input, e))?;
        if out.starts_with(&data) {
            return Err(Error::format(
                dir,
                format!(
                    "the output folder lies inside the input data folder {}",
                    input.display()
                ),
            ));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let probe = dir.join(format!(".bidirnet-write-test{}", std::process::id()));
    std::fs::write(&probe, b"")
        .and_then(|()| std::fs::remove_file(&probe))
        .map_err(|e| Error::format(dir, format!("cannot write into the output folder: {e}")))
}

/// What a folder that bidirnet wrote holds, recognised by the file that only that kind has:
/// an output of one kind is never written over a folder of another.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FolderKind {
    /// A model directory (`model.safetensors`): `train --out`, and inside `office`, `poc`,
    /// `detector`.
    Model,
    /// A features directory (`features.safetensors`): `features --out`.
    Features,
    /// The results of an experiment (`office`, `poc`, `detector`, …): its model folders
    /// inside, never one itself.
    Results,
}

impl FolderKind {
    /// The kind `dir` holds, if it is a model or features directory; `None` for a folder
    /// without either (new, empty, or of results).
    pub fn of(dir: &Path) -> Option<Self> {
        [Self::Model, Self::Features]
            .into_iter()
            .find(|kind| std::fs::symlink_metadata(dir.join(kind.marker())).is_ok())
    }

    /// The file that only a folder of this kind holds: `model.safetensors` (the model's
    /// `WEIGHTS_FILE`, defined from it), `features.safetensors` (the features directory's
    /// `FEATURES_FILE`); none for results. Named here, below both, so that this module
    /// imports neither.
    pub const fn marker(self) -> &'static str {
        match self {
            Self::Model => "model.safetensors",
            Self::Features => "features.safetensors",
            Self::Results => "",
        }
    }

    fn describe(self) -> &'static str {
        match self {
            Self::Model => "a model directory (model.safetensors)",
            Self::Features => "a features directory (features.safetensors)",
            Self::Results => "the results of an experiment",
        }
    }
}

/// Refuses, before any work, to write a folder of kind `writes` over `dir` when `dir` holds
/// a folder of another kind (`train --out` a features directory, `features --out` a model
/// directory): the other one's files would be replaced or mixed with these.
pub fn check_folder_kind(dir: &Path, writes: FolderKind) -> Result<()> {
    match FolderKind::of(dir) {
        Some(held) if held != writes => Err(Error::format(
            dir,
            format!(
                "holds {}, and this command writes {}; give another folder",
                held.describe(),
                writes.describe()
            ),
        )),
        _ => Ok(()),
    }
}

/// An output folder written aside and swapped in whole: [`StagedFolder::begin`] makes a
/// hidden sibling holding (as hard links, nothing copied) everything the folder holds; the run
/// writes, replaces and removes files there; [`StagedFolder::commit`] exchanges the two in
/// one `renameat2(RENAME_EXCHANGE)` and removes the old one. A run that fails or is killed
/// before the commit leaves the folder as it was, every file of one run (a file elsewhere that
/// a symbolic link of the folder points at is written through it, as before). Where no
/// sibling can be created, the folder is written in place; where the two cannot be exchanged
/// (a mount point, a system without `renameat2`), the staged files are moved in one by one.
#[derive(Debug)]
pub struct StagedFolder {
    /// The folder as given, which errors name.
    given: PathBuf,
    /// The folder, symbolic links resolved: what is swapped.
    out: PathBuf,
    stage: PathBuf,
    in_place: bool,
}

impl StagedFolder {
    /// Stages the folder `out` (created empty if absent); the entries named in `skip` (at
    /// any depth: a checkpoint the run has consumed) are left out of the new folder.
    pub fn begin(out: &Path, skip: &[&str]) -> Result<Self> {
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let real = out.canonicalize().map_err(|e| Error::io(out, e))?;
        let in_place = || Self {
            given: out.to_path_buf(),
            out: real.clone(),
            stage: real.clone(),
            in_place: true,
        };
        if real.parent().is_none() {
            return Ok(in_place());
        }
        remove_dead_stages(&real);
        let stage = temp_path(&real);
        if std::fs::symlink_metadata(&stage).is_ok() {
            let _ = std::fs::remove_dir_all(&stage);
        }
        if std::fs::create_dir(&stage).is_err() {
            return Ok(in_place()); // the folder above is not ours to write in
        }
        let staged = Self {
            given: out.to_path_buf(),
            out: real.clone(),
            stage,
            in_place: false,
        };
        if let Ok(meta) = std::fs::metadata(&real) {
            let _ = std::fs::set_permissions(&staged.stage, meta.permissions());
        }
        mirror(&real, &staged.stage, skip)?;
        stages().push((
            staged.given.clone(),
            staged.out.clone(),
            staged.stage.clone(),
        ));
        Ok(staged)
    }

    /// Where the run writes the folder's files.
    pub fn path(&self) -> &Path {
        &self.stage
    }

    /// `e` with the paths inside the staged folder named as the folder's own (where the run
    /// wrote them is no business of its user).
    pub fn rename_error(&self, e: anyhow::Error) -> anyhow::Error {
        match e.downcast::<Error>() {
            Ok(err) => self.renamed(err).into(),
            // The library's error under a context: kept whole (its kind decides an exit
            // status, a Python exception).
            Err(e) if e.chain().any(|c| c.downcast_ref::<Error>().is_some()) => e,
            // Another error (of a crate below, a message): its one line, renamed.
            Err(e) => {
                let mut line = String::new();
                for cause in e.chain().map(|c| c.to_string()) {
                    match line.is_empty() {
                        true => line = cause,
                        false if line.ends_with(&cause) => {}
                        false => line = format!("{line}: {cause}"),
                    }
                }
                let stage = self.stage.display().to_string();
                match self.in_place || !line.contains(&stage) {
                    true => e,
                    false => {
                        anyhow::anyhow!(line.replace(&stage, &self.given.display().to_string()))
                    }
                }
            }
        }
    }

    /// [`Self::rename_error`] of the library's own error.
    pub fn renamed(&self, e: Error) -> Error {
        let fix = |p: PathBuf| match p.strip_prefix(&self.stage) {
            Ok(rest) => self.given.join(rest),
            Err(_) => p,
        };
        match e {
            Error::Io { path, source } => Error::Io {
                path: fix(path),
                source,
            },
            Error::Format { path, message } => Error::Format {
                path: fix(path),
                message,
            },
            other => other,
        }
    }

    /// Puts the staged folder in place of the folder, and removes the old one.
    pub fn commit(mut self) -> Result<()> {
        if self.in_place {
            return Ok(());
        }
        let old = self.stage.clone();
        match exchange(&self.stage, &self.out) {
            Ok(()) => {}
            Err(_) => move_into(&self.stage, &self.out).map_err(|e| Error::io(&self.given, e))?,
        }
        self.in_place = true; // nothing left to clean on drop but `old`
        forget_stage(&old);
        let _ = std::fs::remove_dir_all(&old);
        Ok(())
    }
}

impl Drop for StagedFolder {
    fn drop(&mut self) {
        if !self.in_place {
            forget_stage(&self.stage);
            let _ = std::fs::remove_dir_all(&self.stage);
        }
    }
}

/// The folders this process stages now: (the folder as given, resolved, its stage).
type Stage = (PathBuf, PathBuf, PathBuf);
static STAGES: std::sync::Mutex<Vec<Stage>> = std::sync::Mutex::new(Vec::new());

fn stages() -> std::sync::MutexGuard<'static, Vec<Stage>> {
    STAGES.lock().unwrap_or_else(|e| e.into_inner())
}

fn forget_stage(stage: &Path) {
    stages().retain(|(_, _, s)| s != stage);
}

/// Where the file or folder that will be `path` once a [`StagedFolder`] of this process
/// commits is now: inside its stage (a features directory that a run learned and then
/// borrows, under the name it will have and that its model records). Any other path is
/// itself.
pub fn staged_location(path: &Path) -> PathBuf {
    let list = stages();
    for (given, real, stage) in list.iter().rev() {
        if let Ok(rest) = path.strip_prefix(given) {
            return stage.join(rest);
        }
        if let Ok(rest) = resolved(path).as_deref().unwrap_or(path).strip_prefix(real) {
            return stage.join(rest);
        }
    }
    path.to_path_buf()
}

/// The name that `path`, inside the stage of a [`StagedFolder`] of this process, will have
/// once it commits (the folder as given); any other path is itself.
pub fn final_location(path: &Path) -> PathBuf {
    final_name(path, false)
}

/// [`final_location`] with the folder resolved (absolute, symbolic links resolved) instead
/// of as given.
pub fn final_location_resolved(path: &Path) -> PathBuf {
    final_name(path, true)
}

fn final_name(path: &Path, resolved: bool) -> PathBuf {
    let list = stages();
    let mut path = path.to_path_buf();
    // Innermost first: a stage inside another's stage names a path inside that one.
    for (given, real, stage) in list.iter().rev() {
        if let Ok(rest) = path.strip_prefix(stage) {
            path = if resolved { real } else { given }.join(rest);
        }
    }
    path
}

/// Fills `dst` (an empty folder) with hard links to the entries of `src`, folders recreated,
/// a file that cannot be linked copied; the names in `skip` left out.
fn mirror(src: &Path, dst: &Path, skip: &[&str]) -> Result<()> {
    let entries = std::fs::read_dir(src).map_err(|e| Error::io(src, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(src, e))?;
        let name = entry.file_name();
        if skip.iter().any(|s| name == std::ffi::OsStr::new(s)) {
            continue;
        }
        let (from, to) = (entry.path(), dst.join(&name));
        let kind = entry.file_type().map_err(|e| Error::io(&from, e))?;
        let done = if kind.is_dir() {
            std::fs::create_dir(&to).map_err(|e| Error::io(&to, e))?;
            if let Ok(meta) = std::fs::metadata(&from) {
                let _ = std::fs::set_permissions(&to, meta.permissions());
            }
            mirror(&from, &to, skip)?;
            Ok(())
        } else {
            std::fs::hard_link(&from, &to).or_else(|e| match kind.is_file() {
                true => std::fs::copy(&from, &to).map(|_| ()),
                false => copy_link(&from, &to).map_err(|_| e),
            })
        };
        done.map_err(|e| Error::io(&from, e))?;
    }
    Ok(())
}

#[cfg(unix)]
fn copy_link(from: &Path, to: &Path) -> std::io::Result<()> {
    std::os::unix::fs::symlink(std::fs::read_link(from)?, to)
}

#[cfg(not(unix))]
fn copy_link(from: &Path, _: &Path) -> std::io::Result<()> {
    Err(std::io::Error::other(format!(
        "cannot copy {}",
        from.display()
    )))
}

/// Exchanges the folders `a` and `b` at once (Linux's `renameat2(RENAME_EXCHANGE)`).
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes());
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: two NUL-terminated paths this function owns, integer flags.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    match rc {
        0 => Ok(()),
        _ => Err(std::io::Error::last_os_error()),
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> std::io::Result<()> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

/// The fallback of a swap: every entry of `stage` renamed into `out` (folders merged), then
/// what `out` holds and `stage` did not removed.
fn move_into(stage: &Path, out: &Path) -> std::io::Result<()> {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(stage)? {
        let entry = entry?;
        let name = entry.file_name();
        let (from, to) = (entry.path(), out.join(&name));
        let both_dirs =
            entry.file_type()?.is_dir() && std::fs::symlink_metadata(&to).is_ok_and(|m| m.is_dir());
        match both_dirs {
            true => move_into(&from, &to)?,
            false => std::fs::rename(&from, &to)?,
        }
        names.push(name);
    }
    for entry in std::fs::read_dir(out)? {
        let entry = entry?;
        if !names.contains(&entry.file_name()) {
            match entry.file_type()?.is_dir() {
                true => std::fs::remove_dir_all(entry.path())?,
                false => std::fs::remove_file(entry.path())?,
            }
        }
    }
    Ok(())
}

/// `path` absolute with its symbolic links resolved, also where its end does not exist yet:
/// its nearest existing ancestor canonicalized, the missing rest appended (`..` there taken
/// lexically, as creating the missing folders would give).
fn resolved(path: &Path) -> Result<PathBuf> {
    for base in path.ancestors() {
        let canonical = if base.as_os_str().is_empty() {
            std::env::current_dir().and_then(|d| d.canonicalize())
        } else {
            base.canonicalize()
        };
        let Ok(mut out) = canonical else {
            continue;
        };
        let rest = path.strip_prefix(base).unwrap_or(Path::new(""));
        for c in rest.components() {
            match c {
                Component::ParentDir => {
                    out.pop();
                }
                Component::Normal(n) => out.push(n),
                _ => {}
            }
        }
        return Ok(out);
    }
    Err(Error::format(path, "cannot resolve the folder"))
}

/// Checks an output file before any work: `path` must not be a folder, nor a node that
/// cannot be written into ([`output_target`]), nor one of the input files `inputs` (it would
/// be overwritten); a regular file's name must fit [`NAME_MAX`] and its folder is checked as
/// by [`prepare_out`] (created if absent, writable, outside the input folders). A FIFO, a
/// character device or a standard stream is written into: no folder is checked.
pub fn prepare_out_file(path: &Path, inputs: &[&Path]) -> Result<()> {
    if standard_stream(path).is_none() && path.file_name().is_none() {
        return Err(match path.is_dir() {
            true => Error::format(path, "the output file is a folder"),
            false => Error::format(path, "the output file has no file name"),
        });
    }
    if standard_stream(path).is_none() {
        check_name_length(path)?;
    }
    let OutputTarget::File(file) = output_target(path)? else {
        return Ok(());
    };
    check_name_length(&file)?;
    prepare_out(parent_or_dot(&file), inputs)?;
    let Ok(target) = file.canonicalize() else {
        return Ok(()); // not there yet: no input can be it
    };
    for input in inputs.iter().filter(|p| p.is_file()) {
        if input.canonicalize().is_ok_and(|i| i == target) {
            return Err(Error::format(
                path,
                format!("the output file is the input {}", input.display()),
            ));
        }
    }
    Ok(())
}

/// The longest path the kernel takes in one call (Linux's `PATH_MAX`, its final NUL counted).
const PATH_MAX: usize = 4096;

/// Refuses a file name longer than [`NAME_MAX`] bytes, or a path longer than `PATH_MAX`,
/// before any work (the write would fail after it).
pub fn check_name_length(path: &Path) -> Result<()> {
    let name = path.file_name().map_or(0, |n| n.as_encoded_bytes().len());
    if name > NAME_MAX {
        return Err(Error::format(
            path,
            format!("the file name is {name} bytes long; file systems take at most {NAME_MAX}"),
        ));
    }
    let whole = path.as_os_str().as_encoded_bytes().len();
    if whole >= PATH_MAX {
        return Err(Error::format(
            path,
            format!(
                "the path is {whole} bytes long; the system takes at most {}",
                PATH_MAX - 1
            ),
        ));
    }
    Ok(())
}

/// `head` then `tail` as a file name of at most [`NAME_MAX`] bytes: the last path component of
/// `head` (a name taken from the input, say) is cut at a character boundary where the whole
/// would be longer, so that a long but legal input name never fails the write after the work.
pub fn fitted_name(head: &str, tail: &str) -> String {
    let start = head.rfind('/').map_or(0, |i| i + 1);
    let room = NAME_MAX.saturating_sub(tail.len());
    let mut end = head.len().min(start + room);
    while !head.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}{tail}", &head[..end])
}

/// Refuses, before any work, two outputs of one command that name the same file or folder
/// (after resolving symbolic links; `-` and `/dev/stdout` are the same): `outputs` are
/// (option, path) pairs, and the error names both options.
pub fn distinct_outputs(outputs: &[(&str, &Path)]) -> Result<()> {
    let key = |p: &Path| match output_target(p) {
        Ok(OutputTarget::Stdout) => PathBuf::from("/dev/stdout"),
        Ok(OutputTarget::Stderr) => PathBuf::from("/dev/stderr"),
        Ok(OutputTarget::File(f) | OutputTarget::Through(f)) => resolved(&f).unwrap_or(f),
        Err(_) => resolved(p).unwrap_or_else(|_| p.to_path_buf()),
    };
    let keys: Vec<PathBuf> = outputs.iter().map(|(_, p)| key(p)).collect();
    for (j, (flag, path)) in outputs.iter().enumerate() {
        if let Some(i) = keys[..j].iter().position(|k| *k == keys[j]) {
            return Err(Error::format(
                path,
                format!("{} and {flag} name the same output", outputs[i].0),
            ));
        }
    }
    Ok(())
}

/// Removes the regular file (or symbolic link) `path` if there is one: a figure an earlier
/// run wrote and this one does not, which would otherwise sit next to the new results.
/// Any other node (a folder, a FIFO, a device) is left alone.
pub fn remove_stale(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_file() || m.file_type().is_symlink() => {
            std::fs::remove_file(path).map_err(|e| Error::io(path, e))
        }
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// Serializes `value` as pretty JSON and writes it atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::format(path, format!("cannot serialize: {e}")))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Encodes an image as PNG in memory and writes it atomically.
pub fn write_png<P, C>(path: &Path, img: &image::ImageBuffer<P, C>) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, buf.get_ref())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn a_temporary_name_fits_name_max_whatever_the_final_name() {
        let dir = tempfile::tempdir().unwrap();
        // 255 bytes, the longest legal name: ".<name>.tmp<pid>" would be longer.
        let long = dir.path().join(format!("{}.json", "é".repeat(125)));
        assert_eq!(long.file_name().unwrap().len(), NAME_MAX);
        let tmp = temp_path(&long);
        assert!(
            tmp.file_name().unwrap().len() <= NAME_MAX,
            "{}",
            tmp.display()
        );
        write_atomic(&long, b"x").unwrap();
        assert_eq!(std::fs::read(&long).unwrap(), b"x");
        let longer = dir.path().join(format!("{}.json", "a".repeat(NAME_MAX)));
        let e = prepare_out_file(&longer, &[]).unwrap_err().to_string();
        assert!(e.contains("file systems take at most 255"), "{e}");
        // A name built from the input is cut to fit, at a character boundary.
        let name = fitted_name(&format!("sub/{}", "é".repeat(200)), "_sofa.png");
        let last = name.rsplit('/').next().unwrap();
        assert!(
            last.len() <= NAME_MAX && last.ends_with("_sofa.png"),
            "{name}"
        );
        assert_eq!(fitted_name("a/b", ".png"), "a/b.png");
    }

    #[cfg(unix)]
    #[test]
    fn outputs_that_are_not_regular_files_are_written_into_or_refused() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("f.json");
        std::fs::write(&file, b"old").unwrap();
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink(&file, &link).unwrap();
        let target = |p: &Path| output_target(p);
        // Classified only (nothing written to the real devices).
        assert_eq!(target(Path::new("-")).unwrap(), OutputTarget::Stdout);
        assert_eq!(
            target(Path::new("/dev/stdout")).unwrap(),
            OutputTarget::Stdout
        );
        assert_eq!(
            target(Path::new("/proc/self/fd/2")).unwrap(),
            OutputTarget::Stderr
        );
        let null = Path::new("/dev/null");
        assert_eq!(target(null).unwrap(), OutputTarget::Through(null.into()));
        assert!(prepare_out_file(null, &[]).is_ok());
        // A link to a file: the file is replaced, the link kept.
        let real = file.canonicalize().unwrap();
        assert_eq!(target(&link).unwrap(), OutputTarget::File(real));
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        // A link to a file not there yet: the file is created, the link kept.
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink("new.json", &dangling).unwrap();
        let new = dir.path().join("new.json");
        assert_eq!(target(&dangling).unwrap(), OutputTarget::File(new.clone()));
        write_atomic(&dangling, b"x").unwrap();
        assert_eq!(std::fs::read(&new).unwrap(), b"x");
        assert!(std::fs::symlink_metadata(&dangling)
            .unwrap()
            .file_type()
            .is_symlink());
        let e = target(dir.path()).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        // A regular file reached through a descriptor: its replacement would not be the file
        // the descriptor holds.
        let open = std::fs::File::open(&file).unwrap();
        let fd = format!(
            "/proc/self/fd/{}",
            std::os::unix::io::AsRawFd::as_raw_fd(&open)
        );
        let e = target(Path::new(&fd)).unwrap_err().to_string();
        assert!(e.contains("open descriptor"), "{e}");
        // A stale figure is removed, a FIFO of the same name is not.
        remove_stale(&file).unwrap();
        assert!(!file.exists());
        remove_stale(&file).unwrap();
        let fifo = dir.path().join("fifo.png");
        let name = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo on a NUL-terminated path this test owns.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
        remove_stale(&fifo).unwrap();
        assert!(fifo.exists());
        // Nobody reads it: an error, not a hang, and the FIFO stays.
        let e = write_atomic(&fifo, b"x").unwrap_err().to_string();
        assert!(e.contains("a FIFO that nobody reads"), "{e}");
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    }

    #[cfg(unix)]
    #[test]
    fn a_stage_that_a_killed_run_left_is_removed_by_the_next_one() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("results");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("report.json"), b"old").unwrap();
        // A process that ran and ended: its pid is free now.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let stage = |pid: u32| dir.path().join(temp_name("results", pid));
        let stale = stage(dead);
        std::fs::create_dir_all(stale.join("model")).unwrap();
        std::fs::write(stale.join("model/model.safetensors"), b"half").unwrap();
        // Left alone: a live process' stage (pid 1 always runs), another output's, a file of
        // the pattern, and a link of the pattern with what it points at.
        let live = stage(1);
        std::fs::create_dir(&live).unwrap();
        let other = dir.path().join(temp_name("other", dead));
        std::fs::create_dir(&other).unwrap();
        let elsewhere = tempfile::tempdir().unwrap();
        std::fs::write(elsewhere.path().join("keep"), b"k").unwrap();
        let link = stage(dead.wrapping_add(1_000_000));
        std::os::unix::fs::symlink(elsewhere.path(), &link).unwrap();
        let file = stage(dead.wrapping_add(2_000_000));
        std::fs::write(&file, b"f").unwrap();
        let staged = StagedFolder::begin(&out, &[]).unwrap();
        assert!(!stale.exists(), "the dead run's stage is still there");
        for kept in [&live, &other, &file] {
            assert!(kept.exists(), "{} removed", kept.display());
        }
        assert!(std::fs::symlink_metadata(&link).is_ok());
        assert!(elsewhere.path().join("keep").exists());
        std::fs::write(staged.path().join("report.json"), b"new").unwrap();
        staged.commit().unwrap();
        assert_eq!(std::fs::read(out.join("report.json")).unwrap(), b"new");
        assert_eq!(temp_owner(&temp_name("results", 42), "results"), Some(42));
        assert_eq!(temp_owner(".results.tmp", "results"), None);
        assert_eq!(temp_owner(".results.tmp4x", "results"), None);
        assert_eq!(temp_owner(".resultsX.tmp42", "results"), None);
    }

    #[test]
    fn staged_paths_map_to_their_final_names_and_back() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("results");
        let staged = StagedFolder::begin(&out, &[]).unwrap();
        let inner = staged.path().join("self_taught/features");
        assert_eq!(final_location(&inner), out.join("self_taught/features"));
        let real = out.canonicalize().unwrap().join("self_taught/features");
        assert_eq!(final_location_resolved(&inner), real);
        assert_eq!(staged_location(&out.join("self_taught/features")), inner);
        let other = dir.path().join("other");
        assert_eq!(staged_location(&other), other);
        let stage = staged.path().to_path_buf();
        drop(staged);
        assert!(!stage.exists());
        assert_eq!(final_location(&inner), inner);
    }

    #[test]
    fn two_outputs_naming_the_same_file_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.png");
        let b = dir.path().join("sub/../a.png");
        assert!(distinct_outputs(&[("--json", &a), ("--png", &dir.path().join("b"))]).is_ok());
        let e = distinct_outputs(&[("--json", &a), ("--png", &b)]).unwrap_err();
        assert!(
            e.to_string()
                .contains("--json and --png name the same output"),
            "{e}"
        );
        let (dash, stdout) = (Path::new("-"), Path::new("/dev/stdout"));
        assert!(distinct_outputs(&[("--out", dash), ("--json", stdout)]).is_err());
    }

    #[test]
    fn sizes_above_the_memory_limit_are_refused_before_allocating() {
        assert!(default_memory_limit() >= 1 << 20);
        assert!(check_memory("x", 1024).is_ok());
        let e = check_memory("the data", u64::MAX).unwrap_err().to_string();
        assert!(
            e.contains("the data needs about") && e.contains("--max-memory"),
            "{e}"
        );
        assert!(try_zeroed::<f32>("v", usize::MAX / 8).is_err());
        assert_eq!(try_zeroed::<f32>("v", 3).unwrap(), vec![0.0; 3]);
    }

    #[test]
    fn names_from_data_stay_inside_their_folder() {
        let d = Path::new("/data");
        let o = Path::new("scenes.json");
        assert_eq!(inside(d, "a/b.png", o).unwrap(), Path::new("/data/a/b.png"));
        for bad in ["../x.png", "/etc/x.png", "a/../../x", "", "."] {
            let e = inside(d, bad, o).unwrap_err().to_string();
            assert!(e.starts_with("scenes.json: entry"), "{bad}: {e}");
        }
    }

    #[test]
    fn limited_reads_refuse_long_files_and_fifos() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        std::fs::write(&p, b"12345").unwrap();
        assert_eq!(read_limited(&p, 5).unwrap(), b"12345");
        assert!(read_limited(&p, 4)
            .unwrap_err()
            .to_string()
            .contains("limit"));
        assert!(read_text(Path::new("/dev/zero")).is_err());
    }

    #[test]
    fn output_files_are_checked_before_work() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        std::fs::create_dir(&data).unwrap();
        let input = dir.path().join("model.json");
        std::fs::write(&input, b"{}").unwrap();
        let fresh = dir.path().join("new/report.json");
        assert!(prepare_out_file(&fresh, &[&data, &input]).is_ok());
        let cases = [
            (dir.path().to_path_buf(), "is a folder"),
            (data.join("x.json"), "inside the input data folder"),
            (input.clone(), "is the input"),
        ];
        for (path, needle) in cases {
            let e = prepare_out_file(&path, &[&data, &input]).unwrap_err();
            assert!(e.to_string().contains(needle), "{}: {e}", path.display());
        }
    }
}
