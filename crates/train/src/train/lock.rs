//! One process per run directory: `poco train` (and the demo's and ablations' training) holds an
//! exclusive OS lock on `RUN/.lock` while it runs, so a second process writing into the same run
//! is refused instead of interleaving configs, checkpoints and metrics. The lock is advisory
//! (`flock` on Unix) and released by the OS when the holder exits, however it exits, so a lock
//! left by a killed process never blocks anyone; the file keeps the last holder's pid for the
//! message.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

use crate::error::{EvalError, Result};

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".lock";

/// An exclusive lock on a run directory, held until dropped.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// Locks `run_dir` (creating it), or fails naming the process that holds it.
    pub fn acquire(run_dir: &Path) -> Result<RunLock> {
        std::fs::create_dir_all(run_dir).map_err(|e| EvalError::io(run_dir, "create", e))?;
        Self::lock(
            &run_dir.join(LOCK_FILE),
            run_dir,
            "is in use by another poco process",
        )
    }

    /// Locks the data file `path` a writer is about to produce (through `.NAME.lock` beside
    /// it), so two `poco collect` into one file are refused instead of the later rename
    /// silently replacing the other's episodes.
    pub fn acquire_for_file(path: &Path) -> Result<RunLock> {
        let name = path.file_name().ok_or_else(|| EvalError::Input {
            what: "--out",
            message: format!("{} names no file", path.display()),
        })?;
        let lock = path.with_file_name(format!(".{}.lock", name.to_string_lossy()));
        Self::lock(&lock, path, "is being written by another poco process")
    }

    fn lock(path: &Path, subject: &Path, busy: &str) -> Result<RunLock> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| EvalError::io(path, "open", e))?;
        // A holder that lets go is seen within half a second: the lock lives on the open file
        // description, which a child process being spawned by another thread of this process
        // shares for the instant between its fork and its exec (Rust opens files close-on-exec,
        // so the exec'd program never holds it). A real second poco process holds it for its
        // whole run and is refused after the wait.
        let mut outcome = file.try_lock();
        for _ in 0..50 {
            if !matches!(outcome, Err(TryLockError::WouldBlock)) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
            outcome = file.try_lock();
        }
        match outcome {
            Ok(()) => {
                let pid = std::process::id().to_string();
                file.set_len(0)
                    .and_then(|()| file.seek(SeekFrom::Start(0)))
                    .and_then(|_| file.write_all(pid.as_bytes()))
                    .map_err(|e| EvalError::io(path, "write", e))?;
                Ok(RunLock { _file: file })
            }
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                // The pid is informative only; an unreadable one is left out of the message.
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                Err(EvalError::checkpoint(
                    subject,
                    format!(
                        "{busy}{} (it holds {}); wait for it to finish or choose another --out",
                        if holder.is_empty() {
                            String::new()
                        } else {
                            format!(" (pid {holder})")
                        },
                        path.display()
                    ),
                ))
            }
            Err(TryLockError::Error(e)) => Err(EvalError::io(path, "lock", e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::TempDir;

    #[test]
    fn a_second_holder_is_refused_by_pid_until_the_first_lets_go() {
        let dir = TempDir::new("run-lock");
        let run = dir.path().join("run");
        let first = RunLock::acquire(&run).unwrap();
        let err = RunLock::acquire(&run).unwrap_err().to_string();
        assert!(err.contains("in use by another poco process"), "{err}");
        assert!(
            err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        drop(first);
        let again = RunLock::acquire(&run).unwrap();
        drop(again);
        // The file stays behind and does not block anyone.
        assert!(run.join(LOCK_FILE).is_file());
        RunLock::acquire(&run).unwrap();
    }

    #[test]
    fn a_data_file_being_written_is_refused_to_a_second_writer() {
        let dir = TempDir::new("file-lock");
        let out = dir.path().join("plug.mcap");
        let first = RunLock::acquire_for_file(&out).unwrap();
        let err = RunLock::acquire_for_file(&out).unwrap_err().to_string();
        assert!(
            err.contains("plug.mcap") && err.contains("being written by another poco process"),
            "{err}"
        );
        // Another file in the same directory is not affected.
        RunLock::acquire_for_file(&dir.path().join("other.mcap")).unwrap();
        drop(first);
        RunLock::acquire_for_file(&out).unwrap();
        assert!(dir.path().join(".plug.mcap.lock").is_file());
    }
}
