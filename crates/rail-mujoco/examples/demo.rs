//! Runs the scripted demonstrator on seeds 0..N and prints each episode's outcome.
//! MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-mujoco --features mujoco --example demo -- 50
use rail_mujoco::demo::demonstrate;
use rail_mujoco::sim::World;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args().nth(1).map(|a| a.parse()).transpose()?.unwrap_or(20);
    let (mut ok, mut succ, mut safe) = (0, 0, 0);
    let t = std::time::Instant::now();
    for seed in 0..n {
        let mut w = World::new(seed)?;
        let d = demonstrate(&mut w)?;
        if d.success {
            succ += 1
        }
        if d.violating_steps == 0 {
            safe += 1
        }
        if d.is_safe_success() {
            ok += 1
        } else {
            println!(
                "seed {seed}: success {} violations {} failure {:?} can {:?} first events {:?}",
                d.success,
                d.violating_steps,
                d.failure,
                w.can_pose().0,
                d.events.iter().take(3).collect::<Vec<_>>()
            );
        }
    }
    println!(
        "{ok}/{n} safe and successful ({succ} successful, {safe} without violation); {:.0} ms per episode",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    Ok(())
}
