//! Output files: written whole or not at all (a temporary file in the same directory, then a
//! rename, so a full disk or a kill leaves the old file or none, never a truncated one), never
//! overwritten without `--force`, and checked writable before a long run starts.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Makes a write to a closed stdout (`rail verify ... | head -2`) end the process quietly, as
/// it does `cat`'s, instead of panicking in `println!`: Rust ignores SIGPIPE by default, so the
/// write fails and `println!` panics; with the default action the process just stops.
pub fn quiet_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to the default, before any other thread runs.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// The temporary sibling `path` is written to before the rename (same directory, so the rename
/// stays on one file system).
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temp_path(path);
    let result = (|| {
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

/// Renders into memory with `draw`, then writes the result to `path` through [`write_atomic`].
pub fn write_atomic_with<E: std::fmt::Display>(
    path: &Path,
    draw: impl FnOnce(&mut String) -> Result<(), E>,
) -> Result<(), String> {
    let mut text = String::new();
    draw(&mut text).map_err(|e| e.to_string())?;
    write_atomic(path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))
}

/// Checks, before any work, that `--{option} path` can be written: not a directory, not an
/// existing file unless `force`, and its directory exists and takes a new file.
pub fn check_out_file(option: &str, path: &Path, force: bool) -> Result<(), String> {
    let shown = path.display();
    if path.is_dir() {
        return Err(format!("--{option} {shown}: is a directory"));
    }
    if path.exists() && !force {
        return Err(format!(
            "--{option} {shown}: exists (nothing was overwritten; --force replaces it)"
        ));
    }
    let tmp = temp_path(path);
    match std::fs::File::create(&tmp) {
        Ok(_) => {
            let _ = std::fs::remove_file(&tmp);
            Ok(())
        }
        Err(e) => Err(format!("--{option} {shown}: cannot be written ({e})")),
    }
}

/// Checks that `--{option} dir` is a directory that takes new files, or can be created.
pub fn check_out_dir(option: &str, dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("--{option} {}: {e}", dir.display()))?;
    let probe = dir.join(format!(".rail-write-test.{}", std::process::id()));
    match std::fs::File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(format!("--{option} {}: cannot be written ({e})", dir.display())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_whole_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("rail-output-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.json");
        write_atomic(&p, b"one").unwrap();
        assert!(check_out_file("out", &p, false).unwrap_err().contains("exists"));
        check_out_file("out", &p, true).unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "a temporary file was left");
        // A write that cannot happen leaves nothing behind.
        assert!(write_atomic(&dir.join("no/such/dir/x"), b"x").is_err());
        assert!(check_out_file("out", &dir.join("no/such/dir/x"), false).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
