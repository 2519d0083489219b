//! Atomic output: every file is written to a temporary name in its own directory and renamed
//! into place only when complete, so a failed or interrupted run never leaves a half file.
//! The temporary files being written are listed, so that an interrupt (Ctrl-C, SIGTERM) can
//! remove them before the process exits ([`remove_in_flight`]).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The temporary files [`write_with`] is writing now.
static IN_FLIGHT: Mutex<BTreeSet<PathBuf>> = Mutex::new(BTreeSet::new());

fn in_flight() -> std::sync::MutexGuard<'static, BTreeSet<PathBuf>> {
    // A panic elsewhere while the set was held leaves it intact; it is still the list.
    IN_FLIGHT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Remove every temporary file being written, and hold the list until the process ends so
/// that no further one is started: for an interrupt handler that then exits. Returns how many
/// were removed.
pub fn remove_in_flight() -> usize {
    let guard = in_flight();
    let removed = guard
        .iter()
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count();
    std::mem::forget(guard);
    removed
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // The prefix keeps the original extension (`.nii.gz`, `.stl`) for writers that look at it.
    path.with_file_name(format!(".tmp-{}-{name}", std::process::id()))
}

/// The file a temporary file of [`write_with`] was to become, from its name
/// (`.tmp-<pid>-<name>` → `<name>`); `None` for any other name. An interrupted run leaves
/// such files behind.
pub fn temp_target(file_name: &str) -> Option<&str> {
    let (pid, name) = file_name.strip_prefix(".tmp-")?.split_once('-')?;
    (!pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) && !name.is_empty()).then_some(name)
}

/// Run `write` against a temporary path beside `path`, then rename it to `path`.
/// Creates missing parent directories. On error the temporary file is removed.
pub fn write_with(
    path: &Path,
    write: impl FnOnce(&Path) -> std::io::Result<()>,
) -> std::io::Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let tmp = temp_path(path);
    in_flight().insert(tmp.clone());
    let result = write(&tmp).and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    in_flight().remove(&tmp);
    result
}

/// Write `bytes` to `path` atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_with(path, |tmp| std::fs::write(tmp, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_nothing() {
        let dir = std::env::temp_dir().join(format!("kneeprep-atomic-{}", std::process::id()));
        let target = dir.join("out.txt");
        let err = write_with(&target, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(std::io::Error::other("boom"))
        });
        assert!(err.is_err());
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        write_bytes(&target, b"whole").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"whole");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_temporary_name_gives_back_its_target() {
        let name = temp_path(Path::new("out/kinematics.csv"));
        let name = name.file_name().unwrap().to_str().unwrap();
        assert_eq!(temp_target(name), Some("kinematics.csv"));
        for other in [
            "kinematics.csv",
            ".tmp-x1-a.csv",
            ".tmp--a.csv",
            ".tmp-12-",
            ".tmp-12",
        ] {
            assert_eq!(temp_target(other), None, "{other}");
        }
    }
}
