//! What the end-to-end tests share: running the `rail` binary.

use std::process::Command;

/// Runs `rail args...`; returns (exit code, stdout, stderr).
pub fn rail(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rail"))
        .args(args)
        .output()
        .expect("run rail");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}
