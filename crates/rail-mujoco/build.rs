//! With the `mujoco` feature, bakes the folder of libmujoco.so (MUJOCO_DYNAMIC_LINK_DIR, the
//! variable mujoco-rs's own build script links from) into the rpath of this crate's tests and
//! binaries, so they run without LD_LIBRARY_PATH. Without the feature it does nothing. The one
//! build script of every crate that links MuJoCo (rail-mujoco, rail-pickplace, rail-cli: their
//! manifests point `build` here).
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    // Relative to the package being built: this file, from rail-mujoco or from a sibling.
    let here = match std::env::var("CARGO_PKG_NAME").as_deref() {
        Ok("rail-mujoco") => "build.rs",
        _ => "../rail-mujoco/build.rs",
    };
    println!("cargo::rerun-if-changed={here}");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    match std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(dir) if !dir.is_empty() => {
            println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
        }
        _ => {
            // mujoco-rs's build script has already stopped the build with its own message by
            // now unless pkg-config found MuJoCo; say what this project expects.
            println!(
                "cargo::warning={}: MUJOCO_DYNAMIC_LINK_DIR is not set; run \
                 scripts/setup-mujoco.sh and build with \
                 MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib (otherwise libmujoco.so must be \
                 on LD_LIBRARY_PATH at run time)",
                std::env::var("CARGO_PKG_NAME").unwrap_or_default()
            );
        }
    }
}
