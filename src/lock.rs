//! An exclusive lock on an output folder, so two runs never write into one
//! folder at once. The lock is an advisory `flock` on `DIR/.latentact.lock`,
//! which holds the holder's pid: the kernel drops it when the holder exits,
//! however it exits, so a lock file left by a killed run (a stale lock) is
//! simply taken over. Dropping the `DirLock` removes the file.

use std::fs::{File, OpenOptions};
use std::io::{Read as _, Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};

pub const LOCK_FILE: &str = ".latentact.lock";

#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
    file: File,
}

impl DirLock {
    /// Takes the lock on `dir` (created if needed) for `what` (e.g.
    /// "train hctformer"); an error names the pid holding it.
    pub fn acquire(dir: &Path, what: &str) -> anyhow::Result<DirLock> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(LOCK_FILE);
        for _ in 0..8 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .with_context(|| format!("opening the lock file {}", path.display()))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let holder = read_holder(&mut file);
                    bail!(
                        "{} is in use by another run ({}; lock file {}): wait for it to end, \
                         or choose another --out",
                        dir.display(),
                        holder.unwrap_or_else(|| "pid unknown".into()),
                        path.display()
                    );
                }
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("locking {}", path.display()))
                }
            }
            // The holder before us may have removed the file between our
            // open and our lock: then we locked a file no one else sees.
            if !same_file(&file, &path) {
                continue;
            }
            if let Some(stale) = read_holder(&mut file) {
                eprintln!(
                    "note: {} held a stale lock ({stale}, no longer running); taking it over",
                    dir.display()
                );
            }
            file.set_len(0)?;
            file.seek(SeekFrom::Start(0))?;
            writeln!(file, "pid {} {what}", std::process::id())?;
            file.sync_all()?;
            return Ok(DirLock { path, file });
        }
        bail!(
            "could not lock {}: the lock file keeps changing",
            path.display()
        )
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        // Remove while still holding the lock, so no one locks the old file.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

/// "pid 1234 train hctformer", from the lock file's content.
fn read_holder(file: &mut File) -> Option<String> {
    let mut s = String::new();
    file.seek(SeekFrom::Start(0)).ok()?;
    file.read_to_string(&mut s).ok()?;
    let s = s.trim();
    (!s.is_empty()).then(|| s.to_string())
}

#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_: &File, path: &Path) -> bool {
    path.exists()
}
