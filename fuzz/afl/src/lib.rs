//! Shared pieces of poco's AFL++ harnesses: each target writes the fuzzer's input to a file
//! (poco's parsers read files, as users hand them files) and runs the parser on it. A panic
//! or abort is a crash for AFL++; a refusal must name the file (checked here, so a refusal
//! without it is a crash too).

use std::path::PathBuf;

/// The file a harness writes each input to: one per process, in memory where `/dev/shm`
/// exists.
pub fn scratch_file(ext: &str) -> PathBuf {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    dir.join(format!("poco-afl-{}.{ext}", std::process::id()))
}

/// Writes `bytes` to `file` (a failed write is an environment error, not a finding).
pub fn put(file: &std::path::Path, bytes: &[u8]) {
    std::fs::write(file, bytes).expect("write the scratch file");
}

/// Asserts that a refusal names the file it refused.
pub fn refused(message: &str, file: &std::path::Path) {
    let name = file.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    assert!(
        message.contains(name),
        "a refusal that does not name the file: {message}"
    );
}
