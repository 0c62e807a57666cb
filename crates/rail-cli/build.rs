//! With the `mujoco` feature, bakes the folder of libmujoco.so (MUJOCO_DYNAMIC_LINK_DIR, the
//! variable mujoco-rs's own build script links from) into the rpath of this crate's tests and
//! binaries, so they run without LD_LIBRARY_PATH. Without the feature it does nothing.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=build.rs");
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
                "cargo::warning=rail-cli: MUJOCO_DYNAMIC_LINK_DIR is not set; run \
                 scripts/setup-mujoco.sh and build with \
                 MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib (otherwise libmujoco.so must be \
                 on LD_LIBRARY_PATH at run time)"
            );
        }
    }
}
