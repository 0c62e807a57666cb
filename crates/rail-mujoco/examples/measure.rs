//! Figures of the MuJoCo world (not a test: times are printed, never asserted):
//! scene build + compile time, mj_step time, time per 20 Hz control step, and the impedance
//! controller's tracking error and peak acceleration in free space and in contact.
//!
//! MUJOCO_DYNAMIC_LINK_DIR=$PWD/.deps/mujoco/lib cargo run --release -p rail-mujoco --features mujoco --example measure
use rail_mujoco::layout::Layout;
use rail_mujoco::mjcf::{default_asset_dir, scene_xml};
use rail_mujoco::monitor::Phase;
use rail_mujoco::script::{grip_yaw, scripted_pick, Script, CARRY_Z};
use rail_mujoco::sim::{Tracking, World};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seeds: Vec<u64> = (0..20).collect();
    let dir = default_asset_dir();
    // 1. Scene: MJCF text from robosuite's files, then MuJoCo's compile.
    let (mut xml_ms, mut compile_ms) = (Vec::new(), Vec::new());
    for &s in &seeds {
        let l = Layout::sample(s)?;
        let t = Instant::now();
        let _ = scene_xml(&l, &dir)?;
        xml_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let w = World::with_layout(l, &dir)?;
        compile_ms.push(w.compile_seconds * 1e3);
    }
    println!(
        "scene: MJCF text {:.2} ms, text + MuJoCo compile {:.1} ms (median of {} seeds; min {:.1}, max {:.1})",
        median(xml_ms),
        median(compile_ms.clone()),
        seeds.len(),
        compile_ms.iter().cloned().fold(f64::INFINITY, f64::min),
        compile_ms.iter().cloned().fold(0.0, f64::max)
    );

    // 2. mj_step alone (arm holding its pose under gravity with constant torques, can on the floor).
    let mut w = World::new(0)?;
    let n = 5000;
    let mut per = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..n {
            w.data_mut().step();
        }
        per.push(t.elapsed().as_secs_f64() / n as f64 * 1e6);
    }
    println!(
        "mj_step: {:.1} us (median of 5 x {n} steps, timestep 0.002 s)",
        median(per)
    );

    // 3. One 20 Hz control step through World::step (25 x: controller, mj_step, mj_forward, monitor).
    let mut w = World::new(1)?;
    let mut s = Script::new(&mut w);
    let t = Instant::now();
    scripted_pick(&mut s)?;
    let steps = s.monitor.steps();
    println!("control step (25 physics steps + monitor): {:.2} ms; the scripted pick ({steps} steps, {:.1} s simulated) took {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3 / steps as f64, steps as f64 * 0.05, t.elapsed().as_secs_f64() * 1e3);

    // 4. Tracking: free space (approach and lift of the scripted pick), contact (pressing the
    //    closed fingers into a clutter box), over seeds.
    let mut free = Tracking::default();
    let mut carry = Tracking::default();
    let mut contact = Tracking::default();
    let mut picked = 0;
    for &seed in &seeds {
        let mut w = World::new(seed)?;
        let mut s = Script::new(&mut w);
        scripted_pick(&mut s)?;
        for (label, tr, _) in &s.segments {
            if label.starts_with("approach") {
                free.merge(tr)
            } else if label.starts_with("lift") {
                carry.merge(tr)
            }
        }
        if s.monitor.violating_steps() == 0 && w.can_pose().0[2] > 0.9 {
            picked += 1;
        }
        let mut w = World::new(seed)?;
        // The clutter box nearest the robot (the far corner of bin 1 is out of top-down reach).
        let base = rail_mujoco::layout::ROBOT_BASE;
        let d = |c: &rail_mujoco::ClutterBox| (c.center[0] - base[0]).hypot(c.center[1] - base[1]);
        let b = w
            .layout()
            .clutter
            .iter()
            .min_by(|a, b| d(a).total_cmp(&d(b)))
            .unwrap()
            .clone();
        let yaw = grip_yaw(&w);
        let q_pre = w.ik([b.center[0], b.center[1], CARRY_Z], yaw, &w.q())?;
        let mut s = Script::new(&mut w);
        s.joint_move("approach", &q_pre, 40, 0.0, Phase::Pick)?;
        let top = b.center[2] + b.half_extents[2];
        s.line(
            "press",
            [b.center[0], b.center[1], top - 0.0306],
            yaw,
            30,
            0.0,
            Phase::Pick,
        )?;
        s.hold("hold", 10, 0.0, Phase::Pick)?;
        for (label, tr, _) in &s.segments {
            if label != "approach" {
                contact.merge(tr)
            }
        }
    }
    let show = |name: &str, t: &Tracking| {
        println!(
        "{name}: max |q - q_des| {:.2e} rad, at the 20 Hz targets {:.2e} rad, rms {:.2e} rad; peak |qdd| {:.2} rad/s^2 (per joint {:?})",
        t.max_error, t.max_error_at_target, t.rms_error(), t.peak_acc, t.peak_acc_joint.map(|a| (a * 100.0).round() / 100.0))
    };
    show("free space (approach, 2 s joint moves)", &free);
    show("carrying the can (lift)", &carry);
    show("contact (closed fingers pressed 2 cm into a clutter box)", &contact);
    println!(
        "scripted pick: {picked}/{} seeds picked the can with no violation",
        seeds.len()
    );
    Ok(())
}
