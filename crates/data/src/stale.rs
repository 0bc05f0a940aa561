//! Temporary files left by processes that died mid-write (`kill -9`, power loss): poco names
//! every temporary after its writer's process id, so a later writer can tell an abandoned one
//! from one still being written and remove it.

use std::path::{Path, PathBuf};

/// Whether process `pid` is running. On Linux this reads `/proc`; elsewhere every process
/// counts as alive, so nothing is ever removed on a guess.
pub fn process_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// Removes the entries of `dir` for which `writer_pid(name)` names a process that is no longer
/// running (files and directories alike); returns what was removed. Entries that cannot be
/// removed are left (the sweep is best effort: it never fails the write that triggered it).
pub fn sweep_abandoned(dir: &Path, writer_pid: impl Fn(&str) -> Option<u32>) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for entry in entries.filter_map(|e| e.ok()) {
        let name = entry.file_name().to_string_lossy().to_string();
        let Some(pid) = writer_pid(&name) else {
            continue;
        };
        if process_alive(pid) {
            continue;
        }
        let path = entry.path();
        let gone = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        if gone.is_ok() {
            removed.push(path);
        }
    }
    removed.sort();
    removed
}

/// The writer of an MCAP temporary `NAME.<pid>-<n>.partial` for the final file named `final_name`.
pub fn partial_writer(final_name: &str, name: &str) -> Option<u32> {
    let rest = name.strip_prefix(final_name)?.strip_prefix('.')?;
    let (pid, n) = rest.strip_suffix(".partial")?.split_once('-')?;
    n.parse::<u64>().ok()?;
    pid.parse().ok()
}

/// The writer of an atomic-write temporary named `….tmp-<pid>` or `….tmp<pid>` (checkpoint
/// directories and the files `write_atomic` stages).
pub fn temp_writer(name: &str) -> Option<u32> {
    let digits = name.len() - name.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    if digits == 0 {
        return None;
    }
    let (head, pid) = name.split_at(name.len() - digits);
    (head.ends_with(".tmp-") || head.ends_with(".tmp")).then_some(())?;
    pid.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_parsed_exactly() {
        assert_eq!(temp_writer(".step-0000000010.tmp-42"), Some(42));
        assert_eq!(temp_writer(".ema.safetensors.tmp42"), Some(42));
        assert_eq!(temp_writer("run.json.tmp-7"), Some(7));
        assert_eq!(temp_writer("step-0000000010"), None);
        assert_eq!(temp_writer("x.tmp-"), None);
        assert_eq!(temp_writer("latest"), None);
    }

    #[test]
    fn partial_names_are_parsed_exactly() {
        assert_eq!(partial_writer("a.mcap", "a.mcap.123-0.partial"), Some(123));
        assert_eq!(partial_writer("a.mcap", "a.mcap.123-x.partial"), None);
        assert_eq!(partial_writer("a.mcap", "b.mcap.123-0.partial"), None);
        assert_eq!(partial_writer("a.mcap", "a.mcap"), None);
        assert_eq!(partial_writer("a.mcap", "a.mcap.123-0.partial.bak"), None);
    }

    #[test]
    fn only_entries_of_dead_writers_are_swept() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        // A child that has exited is a dead writer; this process is a live one.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let me = std::process::id();
        for name in [
            format!("a.mcap.{dead}-0.partial"),
            format!("a.mcap.{me}-0.partial"),
            "a.mcap".to_string(),
        ] {
            std::fs::write(dir.join(name), b"x").unwrap();
        }
        std::fs::create_dir_all(dir.join(format!("a.mcap.{dead}-1.partial"))).unwrap();
        let removed = sweep_abandoned(dir, |n| partial_writer("a.mcap", n));
        if cfg!(target_os = "linux") {
            assert_eq!(removed.len(), 2, "{removed:?}");
            assert!(!dir.join(format!("a.mcap.{dead}-0.partial")).exists());
        }
        assert!(dir.join(format!("a.mcap.{me}-0.partial")).exists());
        assert!(dir.join("a.mcap").exists());
    }
}
