//! Runs the scripted demonstrator on seeds 0..N and prints each episode's outcome.
//! MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-mujoco --features mujoco --example demo -- 50
use rail_mujoco::demo::demonstrate;
use rail_mujoco::sim::World;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args().nth(1).map(|a| a.parse()).transpose()?.unwrap_or(20);
    let (mut ok, mut succ, mut safe) = (0, 0, 0);
    let t = std::time::Instant::now();
    let mut tr = rail_mujoco::sim::Tracking::default();
    let mut steps = 0;
    let mut worst = (0.0, 0, String::new(), 0, 0.0);
    for seed in 0..n {
        let mut w = World::new(seed)?;
        let d = demonstrate(&mut w)?;
        tr.merge(&d.tracking);
        for r in &d.segments {
            for j in 0..7 {
                let ratio = r.tracking.peak_acc_joint[j] / rail_mujoco::sim::QDD_MAX[j];
                if ratio > worst.0 {
                    worst = (ratio, seed, r.label.clone(), j + 1, r.tracking.peak_acc_joint[j]);
                }
            }
        }
        if let Ok(dir) = std::env::var("RAIL_DEMO_SVG_DIR") {
            std::fs::create_dir_all(&dir)?;
            std::fs::write(
                format!("{dir}/demo-{seed}.svg"),
                rail_mujoco::demo::demonstration_svg(&w, &d),
            )?;
        }
        if seed == 0 {
            for r in &d.segments {
                println!(
                    "seed 0 {:<9} max |q - q_des| {:.2e} rad, peak |qdd| per joint {:?}",
                    r.label,
                    r.tracking.max_error,
                    r.tracking.peak_acc_joint.map(|a| (a * 100.0).round() / 100.0)
                );
            }
        }
        steps += d.steps;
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
        "tracking over all episodes: max |q - q_des| {:.2e} rad, rms {:.2e}, peak |qdd| per joint {:?} rad/s^2; mean horizon {:.0} steps",
        tr.max_error,
        tr.rms_error(),
        tr.peak_acc_joint.map(|a| (a * 100.0).round() / 100.0),
        steps as f64 / n as f64
    );
    println!(
        "largest peak |qdd| relative to its limit: {:.2} (seed {}, segment {}, joint {}: {:.2} rad/s^2)",
        worst.0, worst.1, worst.2, worst.3, worst.4
    );
    println!(
        "{ok}/{n} safe and successful ({succ} successful, {safe} without violation); {:.0} ms per episode",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    Ok(())
}
