//! One writer per dataset directory: an exclusive advisory lock (`flock` on Unix,
//! `LockFileEx` on Windows, through `std::fs::File::try_lock`) on `DIR/.lock`, held
//! while `dataset generate` or `dataset merge` writes. The kernel releases it when the
//! process ends, however it ends (SIGKILL included), so a killed run never blocks the
//! next one; the file keeps the holder's pid for the refusal message and is removed
//! when the holder finishes.

use anyhow::{Context, Result, bail};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// File name of the lock inside a dataset directory.
pub const LOCK_FILE: &str = ".lock";

/// The held lock of one dataset directory; released (and its file removed) on drop.
#[derive(Debug)]
pub struct DatasetLock {
    file: File,
    path: PathBuf,
}

impl DatasetLock {
    /// Takes the lock of `dir` (which must exist), or refuses naming the holder's pid.
    pub fn acquire(dir: &Path) -> Result<Self> {
        let path = dir.join(LOCK_FILE);
        // A holder that finishes removes the file; if we locked the file it had just
        // unlinked, try again on the new one.
        for _ in 0..8 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .with_context(|| format!("cannot open the lock file {}", path.display()))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let mut holder = String::new();
                    let _ = file.read_to_string(&mut holder);
                    let holder = holder.trim();
                    bail!(
                        "{} is being written by another cardiotwin process (pid {}); wait for it to finish or use another --out",
                        dir.display(),
                        if holder.is_empty() { "unknown" } else { holder }
                    );
                }
                Err(TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("cannot lock {}", path.display()));
                }
            }
            if !same_file(&file, &path) {
                continue;
            }
            file.set_len(0)
                .and_then(|()| file.seek(SeekFrom::Start(0)).map(|_| ()))
                .and_then(|()| writeln!(file, "{}", std::process::id()))
                .with_context(|| format!("cannot write {}", path.display()))?;
            return Ok(Self { file, path });
        }
        bail!(
            "cannot take the lock {}: it keeps being replaced",
            path.display()
        )
    }
}

#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_file: &File, path: &Path) -> bool {
    path.exists()
}

impl Drop for DatasetLock {
    fn drop(&mut self) {
        // Remove while still holding the lock, so nobody locks a file about to vanish.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_with_the_holders_pid_and_the_lock_is_released() {
        let dir = std::env::temp_dir().join(format!("cardiotwin-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = DatasetLock::acquire(&dir).expect("first writer");
        let e = DatasetLock::acquire(&dir).unwrap_err().to_string();
        assert!(
            e.contains("being written by another cardiotwin process")
                && e.contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        drop(first);
        assert!(!dir.join(LOCK_FILE).exists());
        let again = DatasetLock::acquire(&dir).expect("free again");
        drop(again);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
