//! `cargo run --release -p rail-pickplace --features mujoco --example pickplace_data -- N SEED OUT`:
//! the library call behind `rail pickplace data` (for runs without the CLI).
#[cfg(not(feature = "mujoco"))]
fn main() {
    eprintln!("build with --features mujoco");
    std::process::exit(2);
}

#[cfg(feature = "mujoco")]
fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 4 {
        eprintln!("usage: pickplace_data EPISODES SEED OUT");
        std::process::exit(2);
    }
    let (n, seed): (usize, u64) = match (a[1].parse(), a[2].parse()) {
        (Ok(n), Ok(s)) => (n, s),
        _ => {
            eprintln!("EPISODES and SEED must be non-negative integers");
            std::process::exit(2);
        }
    };
    let t0 = std::time::Instant::now();
    match rail_pickplace::data::write_dataset(std::path::Path::new(&a[3]), n, seed, |k, c| {
        eprintln!("{k} kept of {c} candidates")
    }) {
        Ok(s) => println!(
            "{} episodes, {} frames, {} candidates, {} skipped, {:.1} s",
            s.episodes,
            s.frames,
            s.candidates,
            s.skipped.len(),
            t0.elapsed().as_secs_f64()
        ),
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    }
}
