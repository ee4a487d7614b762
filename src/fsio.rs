//! Crash- and race-safe file system steps shared by the run folder ([`crate::output`]) and the
//! study store ([`crate::study::store`]).
//!
//! - [`write_atomic`]: a file written whole into `<path>.tmp`, `fsync`ed, renamed, and its folder
//!   `fsync`ed, so after a crash or a power loss the file is either absent or complete.
//! - [`Lock`]: a lock file naming its holder (`pid` and `host`) and held with an advisory
//!   `flock` for the holder's lifetime. The kernel drops the `flock` when the holder dies, so a
//!   lock file left by a killed process is stale: the next process takes it over. Where the file
//!   system has no `flock`, a lock is stale when it names this host and a pid that no longer
//!   runs.
//! - [`vacancy`] / [`is_vacant`]: the one test of whether a new folder may be made at a path
//!   (the run folder's `--out`, a new study store, a merge target): a folder that does not
//!   exist, is empty, or holds only leftovers of an interrupted write (`*.tmp` files, a lock
//!   file) counts as new; [`clear_leftovers`] removes those leftovers.
//! - [`create_locked`]: makes a folder (its entry `fsync`ed) and takes the lock file inside it.
//! - [`open_nofollow`] / [`refuse_symlink`]: every file this tool creates or writes (lock files,
//!   `.tmp` files, atomic writes' targets, appended tables, `<dir>.partial`) is refused where a
//!   symbolic link stands in its place, never written through: the link is checked with
//!   `lstat` first and the file opened with `O_NOFOLLOW` (on Linux), so a link made between the
//!   check and the open fails too.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// File name of a store's lock file.
pub const LOCK_NAME: &str = ".lock";

/// An [`Error::Io`] reading `cannot {what} {path}`.
pub fn io_err(what: &str, p: &Path, e: std::io::Error) -> Error {
    Error::io(format!("cannot {what} {}", p.display()), e)
}

/// `O_NOFOLLOW` of `open(2)` on Linux x86-64 and aarch64 (`0o400000`, `<asm-generic/fcntl.h>`;
/// other architectures use other values, so they rely on the `lstat` check alone): an open of
/// a symbolic link fails with `ELOOP` instead of following it. The crate has no `libc`
/// dependency for this one constant.
#[cfg(all(
    target_os = "linux",
    any(target_arch = "x86_64", target_arch = "aarch64")
))]
const O_NOFOLLOW: i32 = 0o400000;

/// An [`Error::Io`] saying that `path` is a symbolic link that this tool will not write
/// through (naming its target where it can be read).
pub fn symlink_err(path: &Path) -> Error {
    let target = std::fs::read_link(path)
        .map_or_else(|_| String::new(), |t| format!(" (to {})", t.display()));
    Error::io(
        format!("cannot write {}", path.display()),
        std::io::Error::other(format!(
            "it is a symbolic link{target}, and ceslam will not write through a symbolic link; \
             remove the link or choose another path"
        )),
    )
}

/// Whether `path` itself (not what it points to) is a symbolic link.
fn is_symlink(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink())
}

/// Refuses `path` ([`symlink_err`]) when a symbolic link stands there, dangling or not.
pub fn refuse_symlink(path: &Path) -> Result<()> {
    if is_symlink(path) {
        Err(symlink_err(path))
    } else {
        Ok(())
    }
}

/// Opens `path` with `options` and never through a symbolic link: one in its place is refused
/// ([`symlink_err`]) before the open, and (on Linux) the open itself carries `O_NOFOLLOW`, so a
/// link made in between fails too. `what` names the step in other errors (`cannot {what}
/// {path}`).
pub fn open_nofollow(options: &mut OpenOptions, path: &Path, what: &str) -> Result<File> {
    refuse_symlink(path)?;
    #[cfg(all(
        target_os = "linux",
        any(target_arch = "x86_64", target_arch = "aarch64")
    ))]
    {
        use std::os::unix::fs::OpenOptionsExt as _;
        options.custom_flags(O_NOFOLLOW);
    }
    options.open(path).map_err(|e| {
        if is_symlink(path) {
            symlink_err(path)
        } else {
            io_err(what, path, e)
        }
    })
}

/// `fsync`s a folder, so that a rename or a new entry in it survives a power loss.
pub fn sync_dir(dir: &Path) -> Result<()> {
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| io_err("sync", dir, e))
}

/// The folder `path` is in (`.` for a bare name).
pub fn parent_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Opens `path` for writing, created or truncated, never through a symbolic link
/// ([`open_nofollow`]).
fn create_nofollow(path: &Path) -> Result<File> {
    open_nofollow(
        OpenOptions::new().write(true).create(true).truncate(true),
        path,
        "create",
    )
}

/// Writes `bytes` to a new file `path` and `fsync`s it (not atomic: for files inside a folder
/// that is renamed into place as a whole). A symbolic link at `path` is refused.
pub fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = create_nofollow(path)?;
    f.write_all(bytes).map_err(|e| io_err("write", path, e))?;
    f.sync_all().map_err(|e| io_err("sync", path, e))
}

/// Writes `path` whole: into `path.tmp`, `fsync`, rename, `fsync` the folder. A failed write
/// removes the `.tmp` file it made. A symbolic link at `path` or at `path.tmp` is refused
/// (the rename would replace a link at `path`, not write through it, but a link there is
/// never this tool's file): nothing is written and the link is left as it is.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    refuse_symlink(path)?;
    let tmp = PathBuf::from(format!("{}.tmp", path.display()));
    let mut f = create_nofollow(&tmp)?;
    let result = f
        .write_all(bytes)
        .map_err(|e| io_err("write", &tmp, e))
        .and_then(|()| f.sync_all().map_err(|e| io_err("sync", &tmp, e)))
        .and_then(|()| refuse_symlink(path))
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| io_err("rename", path, e)));
    drop(f);
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result?;
    sync_dir(parent_of(path))
}

/// Whether `name` is left over by an interrupted write of this tool: a `*.tmp` file or a lock.
fn leftover(name: &std::ffi::OsStr) -> bool {
    let name = name.to_string_lossy();
    name.ends_with(".tmp") || name == LOCK_NAME
}

/// What is at a path where a new folder is to be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Vacancy {
    /// Nothing (not even a dangling symbolic link).
    Absent,
    /// An empty folder.
    Empty,
    /// A folder holding only leftovers of an interrupted write (`*.tmp` files, a lock file).
    Leftovers,
    /// Anything else: a file, a dangling link, or a folder with other entries.
    Taken,
}

/// What is at `dir` (a symbolic link to a folder is judged by the folder).
pub fn vacancy(dir: &Path) -> Result<Vacancy> {
    match std::fs::metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            // Absent, or a dangling symbolic link (taken: nothing can be made there).
            return Ok(if std::fs::symlink_metadata(dir).is_err() {
                Vacancy::Absent
            } else {
                Vacancy::Taken
            });
        }
        Err(e) => return Err(io_err("inspect", dir, e)),
        Ok(m) if !m.is_dir() => return Ok(Vacancy::Taken),
        Ok(_) => {}
    }
    let entries = std::fs::read_dir(dir).map_err(|e| io_err("list", dir, e))?;
    let mut found = Vacancy::Empty;
    for entry in entries {
        let entry = entry.map_err(|e| io_err("list", dir, e))?;
        let regular = entry.file_type().is_ok_and(|t| t.is_file());
        if !(regular && leftover(&entry.file_name())) {
            return Ok(Vacancy::Taken);
        }
        found = Vacancy::Leftovers;
    }
    Ok(found)
}

/// Whether `dir` can be taken as a new folder: it does not exist, is empty, or holds only
/// leftovers of an interrupted write (`*.tmp` files, a lock file). A path that exists and is
/// not a folder is not vacant.
pub fn is_vacant(dir: &Path) -> Result<bool> {
    Ok(vacancy(dir)? != Vacancy::Taken)
}

/// Makes the folder `dir` if needed (and `fsync`s its parent, so the new entry survives a
/// power loss), then takes the lock file [`LOCK_NAME`] inside it for `what`.
pub fn create_locked(dir: &Path, what: &str) -> Result<Lock> {
    if !dir.is_dir() {
        std::fs::create_dir_all(dir).map_err(|e| io_err("create", dir, e))?;
        sync_dir(parent_of(dir))?;
    }
    Lock::acquire(&dir.join(LOCK_NAME), what)
}

/// Removes the `*.tmp` leftovers of an interrupted write from `dir`.
pub fn clear_leftovers(dir: &Path) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| io_err("list", dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| io_err("list", dir, e))?;
        let name = entry.file_name();
        if name.to_string_lossy().ends_with(".tmp") && entry.file_type().is_ok_and(|t| t.is_file())
        {
            std::fs::remove_file(entry.path()).map_err(|e| io_err("remove", &entry.path(), e))?;
        }
    }
    Ok(())
}

/// This machine's host name (`/proc/sys/kernel/hostname`, else `$HOSTNAME`, else `unknown`).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "unknown".into())
}

/// Whether process `pid` runs on this machine; `true` where this cannot be told (no `/proc`).
fn pid_alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    Path::new(&format!("/proc/{pid}")).exists()
}

/// The holder a lock file names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Holder {
    /// Process id.
    pub pid: u32,
    /// Host name.
    pub host: String,
}

impl Holder {
    fn me() -> Holder {
        Holder {
            pid: std::process::id(),
            host: host_name(),
        }
    }

    fn text(&self) -> String {
        format!("pid {}\nhost {}\n", self.pid, self.host)
    }

    fn parse(text: &str) -> Option<Holder> {
        let mut pid = None;
        let mut host = None;
        for line in text.lines() {
            match line.split_once(' ') {
                Some(("pid", v)) => pid = v.trim().parse().ok(),
                Some(("host", v)) => host = Some(v.trim().to_string()),
                _ => {}
            }
        }
        Some(Holder {
            pid: pid?,
            host: host?,
        })
    }
}

/// An exclusive lock on a folder's contents: the lock file, held until dropped (then removed).
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    file: Option<File>,
}

/// Whether the open file `a` is the file at `path` itself (a symbolic link there is not).
fn same_file(a: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    match (a.metadata(), std::fs::symlink_metadata(path)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

impl Lock {
    /// Takes the lock file `path` for `what` (named in the error): refused with an error naming
    /// the holder's pid and host while a live process holds it; a stale lock is taken over. A
    /// symbolic link at `path` is refused ([`open_nofollow`]), its target left untouched.
    pub fn acquire(path: &Path, what: &str) -> Result<Lock> {
        for _ in 0..8 {
            let mut file = open_nofollow(
                OpenOptions::new()
                    .read(true)
                    .write(true)
                    .create(true)
                    .truncate(false),
                path,
                "create the lock file",
            )?;
            let held = match file.try_lock() {
                Ok(()) => false,
                Err(TryLockError::WouldBlock) => true,
                Err(TryLockError::Error(_)) => {
                    // No flock on this file system: the pid and host decide.
                    let mut text = String::new();
                    let _ = file.read_to_string(&mut text);
                    match Holder::parse(&text) {
                        Some(h) if h == Holder::me() => false,
                        Some(h) => h.host != host_name() || pid_alive(h.pid),
                        None => false,
                    }
                }
            };
            if held {
                let holder = holder_of(&mut file);
                return Err(Error::Locked {
                    what: what.to_string(),
                    holder,
                    path: path.to_path_buf(),
                });
            }
            // The holder before us may have removed the file after we opened it: the lock
            // must be on the file the path names now.
            if !same_file(&file, path) {
                continue;
            }
            file.set_len(0)
                .and_then(|()| file.write_all(Holder::me().text().as_bytes()))
                .and_then(|()| file.sync_all())
                .map_err(|e| io_err("write the lock file", path, e))?;
            return Ok(Lock {
                path: path.to_path_buf(),
                file: Some(file),
            });
        }
        Err(Error::Locked {
            what: what.to_string(),
            holder: "other processes taking and releasing it in turn".into(),
            path: path.to_path_buf(),
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The holder a held lock file names, in words.
fn holder_of(file: &mut File) -> String {
    let mut text = String::new();
    let _ = file.read_to_string(&mut text);
    describe_holder(&text)
}

/// The holder the text of a lock file names, in words.
fn describe_holder(text: &str) -> String {
    Holder::parse(text).map_or_else(
        || "another process (it has not written its pid yet)".to_string(),
        |h| format!("pid {} on host {}", h.pid, h.host),
    )
}

/// Who holds the lock file `path` now, in words, found without taking the lock, writing or
/// making the file: `None` where there is no lock file or no live process holds it (the lock
/// of a killed holder is stale). A reader uses it to refuse a folder that a live writer is
/// still changing.
pub fn lock_holder(path: &Path) -> Result<Option<String>> {
    if std::fs::symlink_metadata(path).is_err() {
        return Ok(None);
    }
    let mut file = match open_nofollow(OpenOptions::new().read(true), path, "read the lock file") {
        Ok(f) => f,
        // Released (and removed) by its holder since the look.
        Err(_) if std::fs::symlink_metadata(path).is_err() => return Ok(None),
        Err(e) => return Err(e),
    };
    let mut text = String::new();
    let _ = file.read_to_string(&mut text);
    let held = match file.try_lock_shared() {
        Ok(()) => false,
        Err(TryLockError::WouldBlock) => true,
        Err(TryLockError::Error(_)) => {
            // No flock on this file system: the pid and host decide, as in [`Lock::acquire`].
            match Holder::parse(&text) {
                Some(h) if h == Holder::me() => false,
                Some(h) => h.host != host_name() || pid_alive(h.pid),
                None => false,
            }
        }
    };
    Ok(held.then(|| describe_holder(&text)))
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Remove while still holding the flock, then release.
        let _ = std::fs::remove_file(&self.path);
        drop(self.file.take());
    }
}

/// Reads a text file of at most `limit` bytes; a larger one (or an endless one such as
/// `/dev/zero`) is refused without reading more than `limit + 1` bytes.
pub fn read_text_limited(path: &Path, what: &str, limit: u64) -> Result<String> {
    let file = File::open(path).map_err(|e| io_err(&format!("read {what}"), path, e))?;
    let mut bytes = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io_err(&format!("read {what}"), path, e))?;
    if bytes.len() as u64 > limit {
        return Err(Error::invalid(
            what,
            format!("{} (more than {limit} bytes)", path.display()),
            &format!("a file of at most {limit} bytes"),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        Error::invalid(
            what,
            path.display(),
            &format!("UTF-8 text (byte {} is not)", e.utf8_error().valid_up_to()),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A test's empty folder (each test removes it at its end; a failed one leaves it).
    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ceslam-fsio-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_held_lock_is_refused_with_its_holder_and_released_on_drop() {
        let d = scratch("lock");
        let path = d.join(LOCK_NAME);
        let a = Lock::acquire(&path, "the store").unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(Holder::parse(&text), Some(Holder::me()));
        let e = Lock::acquire(&path, "the store").unwrap_err().to_string();
        assert!(
            e.contains("the store") && e.contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        drop(a);
        assert!(!path.exists());
        drop(Lock::acquire(&path, "the store").unwrap());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_lock_file_without_a_live_flock_is_stale() {
        let d = scratch("stale");
        let path = d.join(LOCK_NAME);
        std::fs::write(&path, "pid 4000000\nhost elsewhere\n").unwrap();
        let a = Lock::acquire(&path, "x").unwrap();
        assert_eq!(
            Holder::parse(&std::fs::read_to_string(&path).unwrap()),
            Some(Holder::me())
        );
        drop(a);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn leftovers_count_as_vacant_anything_else_not() {
        let d = scratch("vacant");
        assert_eq!(vacancy(&d.join("missing")).unwrap(), Vacancy::Absent);
        assert_eq!(vacancy(&d).unwrap(), Vacancy::Empty);
        std::fs::write(d.join("study.json.tmp"), "{").unwrap();
        std::fs::write(d.join(LOCK_NAME), "").unwrap();
        assert_eq!(vacancy(&d).unwrap(), Vacancy::Leftovers);
        assert!(is_vacant(&d).unwrap());
        clear_leftovers(&d).unwrap();
        assert!(!d.join("study.json.tmp").exists());
        std::fs::write(d.join("notes.txt"), "keep").unwrap();
        assert!(!is_vacant(&d).unwrap());
        assert!(!is_vacant(&d.join("notes.txt")).unwrap());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn symbolic_links_are_refused_never_written_through() {
        use std::os::unix::fs::symlink;
        let d = scratch("links");
        let precious = d.join("precious.txt");
        std::fs::write(&precious, "keep").unwrap();
        let refused = |e: Error, name: &str| {
            let e = e.to_string();
            assert!(
                e.contains(&format!("{name}: it is a symbolic link"))
                    && e.contains("will not write through"),
                "{e}"
            );
        };
        // The lock file, an atomic write's target and its `.tmp`, a synced file, an append.
        symlink(&precious, d.join(LOCK_NAME)).unwrap();
        refused(
            Lock::acquire(&d.join(LOCK_NAME), "x").unwrap_err(),
            LOCK_NAME,
        );
        symlink(&precious, d.join("study.json")).unwrap();
        refused(
            write_atomic(&d.join("study.json"), b"{}").unwrap_err(),
            "study.json",
        );
        assert!(!d.join("study.json.tmp").exists());
        symlink(&precious, d.join("runs.csv.tmp")).unwrap();
        refused(
            write_atomic(&d.join("runs.csv"), b"x").unwrap_err(),
            "runs.csv.tmp",
        );
        assert!(!d.join("runs.csv").exists() && is_symlink(&d.join("runs.csv.tmp")));
        symlink(&precious, d.join("summary.json")).unwrap();
        refused(
            write_synced(&d.join("summary.json"), b"{}").unwrap_err(),
            "summary.json",
        );
        let mut append = OpenOptions::new();
        append.append(true);
        refused(
            open_nofollow(&mut append, &d.join("summary.json"), "open").unwrap_err(),
            "summary.json",
        );
        // A dangling link is refused too (nothing is made through it).
        symlink(d.join("made"), d.join("dangling")).unwrap();
        refused(
            write_synced(&d.join("dangling"), b"x").unwrap_err(),
            "dangling",
        );
        assert!(!d.join("made").exists());
        assert_eq!(std::fs::read_to_string(&precious).unwrap(), "keep");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn endless_files_are_cut_off_at_the_limit() {
        let e = read_text_limited(Path::new("/dev/zero"), "--config", 1024)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--config") && e.contains("at most 1024 bytes"),
            "{e}"
        );
    }
}
