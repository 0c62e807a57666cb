//! Fuzzing `rail verify`'s whole input path (issue 8): scene and plan JSON from a grammar
//! that mixes valid documents with binary64 extremes (subnormals, +-max, overflowing
//! literals such as 1e400), wrong types, missing and unknown fields, wrong lengths.
//! Asserted for every input: no panic; bad input is an error naming the file (the binary
//! maps it to exit code 2); and a plan reported `"safe": true` has no knot at which the
//! independent `rail-audit` geometry finds a link box inside an obstacle.
//!
//! `RAIL_FUZZ_CASES=N` runs N cases (default 1500, what CI runs); `RAIL_FUZZ_SEED` picks
//! the stream.

use rail_audit::{obb_from_quaternion, obb_overlap, panda_link_obbs};
use rail_robot::VerifierConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;

/// A number as JSON text: mostly moderate, sometimes extreme or of the wrong type (then
/// `moderate` is cleared). `P_BAD` is per case: half the cases are clean.
fn number(rng: &mut ChaCha8Rng, moderate: &mut bool) -> String {
    number_or(rng, moderate, format!("{}", rng.clone().gen_range(-3.0..3.0f64)))
}

thread_local! {
    static P_BAD: std::cell::Cell<f64> = const { std::cell::Cell::new(0.0) };
}

fn number_or(rng: &mut ChaCha8Rng, moderate: &mut bool, fine: String) -> String {
    const EXTREMES: [&str; 14] = [
        "0",
        "-0",
        "5e-324",
        "-5e-324",
        "2.2250738585072014e-308",
        "1e-160",
        "1e154",
        "1e155",
        "1e300",
        "-1e300",
        "1.7976931348623157e308",
        "-1.7976931348623157e308",
        "1e400",
        "-1e400",
    ];
    let p = P_BAD.with(|c| c.get());
    if rng.gen_bool(p) {
        *moderate = false;
        EXTREMES[rng.gen_range(0..EXTREMES.len())].to_string()
    } else if rng.gen_bool(p / 5.0) {
        *moderate = false;
        ["\"1\"", "null", "true", "[]", "{}"][rng.gen_range(0..5)].to_string()
    } else {
        let _ = rng.gen::<u8>();
        fine
    }
}

fn array(rng: &mut ChaCha8Rng, n: usize, moderate: &mut bool) -> String {
    // Occasionally a wrong length.
    let n = if rng.gen_bool(P_BAD.with(|c| c.get()) / 3.0) {
        *moderate = false;
        rng.gen_range(0..n + 2)
    } else {
        n
    };
    let items: Vec<String> = (0..n).map(|_| number(rng, moderate)).collect();
    format!("[{}]", items.join(", "))
}

struct Case {
    scene: String,
    plan: String,
    /// Every number moderate and every field well formed: the independent check applies.
    checkable: bool,
}

fn case(rng: &mut ChaCha8Rng) -> Case {
    let p_bad = if rng.gen_bool(0.5) { 0.0 } else { 0.05 };
    P_BAD.with(|c| c.set(p_bad));
    let mut ok = true;
    let mut scene = String::from("{\"robot\": ");
    scene += if rng.gen_bool(1.0 - p_bad / 2.0) {
        "\"panda\""
    } else {
        "\"ur5\""
    };
    if rng.gen_bool(0.3) {
        let p = array(rng, 3, &mut ok);
        let r = array(rng, 4, &mut ok);
        write!(scene, ", \"base\": {{\"position\": {p}, \"rotation\": {r}}}").unwrap();
    }
    scene += ", \"obstacles\": [";
    let n_obs = rng.gen_range(0..5);
    for i in 0..n_obs {
        if i > 0 {
            scene += ", ";
        }
        // Obstacles near the arm: centres within reach, boxes up to 0.3 m.
        let c: Vec<String> = (0..3)
            .map(|k| {
                let c = rng.gen_range(-0.8..0.8f64) + if k == 2 { 0.4 } else { 0.0 };
                number_or(rng, &mut ok, format!("{c}"))
            })
            .collect();
        let h: Vec<String> = (0..3)
            .map(|_| {
                let h = rng.gen_range(0.0..0.2f64);
                number_or(rng, &mut ok, format!("{h}"))
            })
            .collect();
        write!(
            scene,
            "{{\"center\": [{}], \"half_extents\": [{}]",
            c.join(", "),
            h.join(", ")
        )
        .unwrap();
        if rng.gen_bool(0.5) {
            write!(scene, ", \"rotation\": {}", array(rng, 4, &mut ok)).unwrap();
        }
        if rng.gen_bool(p_bad / 5.0) {
            ok = false;
            scene += ", \"colour\": 1";
        }
        scene += "}";
    }
    scene += "]}";
    // Knots of a constant-acceleration motion from inside the limits (so the plan is
    // feasible and often certified), each number possibly replaced.
    const Q_MID: [f64; 7] = [0.0, 0.0, 0.0, -1.57, 0.0, 1.87, 0.0];
    let knots = if rng.gen_bool(0.95) {
        rng.gen_range(2..6)
    } else {
        rng.gen_range(0..2)
    };
    let dt = rng.gen_range(0.01..0.1f64);
    let q0: [f64; 7] = std::array::from_fn(|j| Q_MID[j] + rng.gen_range(-1.2..1.2f64));
    let v0: [f64; 7] = std::array::from_fn(|_| rng.gen_range(-0.5..0.5f64));
    let acc: [f64; 7] = std::array::from_fn(|_| rng.gen_range(-2.0..2.0f64));
    let mut q = Vec::new();
    let mut qd = Vec::new();
    for i in 0..knots {
        let t = i as f64 * dt;
        let row = |f: &dyn Fn(usize) -> f64, rng: &mut ChaCha8Rng, ok: &mut bool| {
            let items: Vec<String> = (0..7).map(|j| number_or(rng, ok, format!("{}", f(j)))).collect();
            format!("[{}]", items.join(", "))
        };
        q.push(row(&|j| q0[j] + v0[j] * t + 0.5 * acc[j] * t * t, rng, &mut ok));
        qd.push(row(&|j| v0[j] + acc[j] * t, rng, &mut ok));
    }
    let dt = number_or(rng, &mut ok, format!("{dt}"));
    let mut plan = format!("{{\"dt\": {dt}, \"q\": [{}], \"qd\": [{}]", q.join(", "), qd.join(", "));
    if rng.gen_bool(0.5) {
        let a: Vec<String> = (0..7)
            .map(|_| number_or(rng, &mut ok, format!("{}", rng.clone().gen_range(2.0..20.0f64))))
            .collect();
        write!(plan, ", \"accel_bound\": [{}]", a.join(", ")).unwrap();
    }
    plan += "}";
    if rng.gen_bool(p_bad / 5.0) {
        ok = false;
        plan.truncate(plan.len() / 2);
    }
    Case {
        scene,
        plan,
        checkable: ok,
    }
}

/// Normalise `[w, x, y, z]` by its largest component (the audit then normalises again).
fn unit(q: [f64; 4]) -> [f64; 4] {
    let m = q.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    q.map(|x| x / m)
}

/// Does the independent geometry find a link box inside an obstacle at some knot?
fn collides_at_a_knot(scene: &serde_json::Value, plan: &serde_json::Value) -> bool {
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let v3 = |v: &serde_json::Value| -> [f64; 3] { std::array::from_fn(|k| f(&v[k])) };
    let v4 = |v: &serde_json::Value| -> [f64; 4] { std::array::from_fn(|k| f(&v[k])) };
    let (base_pos, base_rot) = match scene.get("base") {
        Some(b) => (v3(&b["position"]), unit(v4(&b["rotation"]))),
        None => ([0.0; 3], [1.0, 0.0, 0.0, 0.0]),
    };
    let obstacles: Vec<_> = scene["obstacles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let rot = o.get("rotation").map_or([1.0, 0.0, 0.0, 0.0], |r| unit(v4(r)));
            obb_from_quaternion(v3(&o["center"]), v3(&o["half_extents"]), rot)
        })
        .collect();
    plan["q"].as_array().unwrap().iter().any(|q| {
        let q: [f64; 7] = std::array::from_fn(|k| f(&q[k]));
        panda_link_obbs(&q, base_pos, base_rot)
            .iter()
            .any(|l| obstacles.iter().any(|o| obb_overlap(l, o)))
    })
}

#[test]
fn fuzzed_verify_inputs_never_panic_and_never_certify_a_knot_collision() {
    let cases: u64 = std::env::var("RAIL_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1500);
    let seed: u64 = std::env::var("RAIL_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("rail-fuzz-{}-{seed}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (scene_path, plan_path) = (dir.join("scene.json"), dir.join("plan.json"));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut accepted, mut refused, mut certified, mut checked) = (0u64, 0u64, 0u64, 0u64);
    // Accepted, well-formed plans that do collide at a knot: the check has something to find.
    let mut colliding = 0u64;
    for i in 0..cases {
        let c = case(&mut rng);
        std::fs::write(&scene_path, &c.scene).unwrap();
        std::fs::write(&plan_path, &c.plan).unwrap();
        let out =
            std::panic::catch_unwind(|| rail_cli::verify_cmd::run(&scene_path, &plan_path, VerifierConfig::default()));
        let out = out.unwrap_or_else(|_| panic!("case {i} panicked:\nscene {}\nplan {}", c.scene, c.plan));
        match out {
            Err(e) => {
                refused += 1;
                assert!(
                    e.to_string().contains(".json"),
                    "case {i}: error does not name the file: {e}"
                );
            }
            Ok(s) => {
                accepted += 1;
                let v: serde_json::Value = serde_json::from_str(&s).unwrap();
                if c.checkable && !v["safe"].as_bool().unwrap() {
                    let scene: serde_json::Value = serde_json::from_str(&c.scene).unwrap();
                    let plan: serde_json::Value = serde_json::from_str(&c.plan).unwrap();
                    colliding += collides_at_a_knot(&scene, &plan) as u64;
                }
                if v["safe"].as_bool().unwrap() {
                    certified += 1;
                    if c.checkable {
                        checked += 1;
                        let scene: serde_json::Value = serde_json::from_str(&c.scene).unwrap();
                        let plan: serde_json::Value = serde_json::from_str(&c.plan).unwrap();
                        assert!(
                            !collides_at_a_knot(&scene, &plan),
                            "case {i}: certified safe, but a knot collides:\nscene {}\nplan {}",
                            c.scene,
                            c.plan
                        );
                    }
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!(
        "fuzz: {cases} cases (seed {seed}): {accepted} accepted, {refused} refused, {certified} certified, {checked} certified and checked, {colliding} uncertified plans colliding at a knot"
    );
    // The grammar must reach every side, or the test proves nothing.
    assert!(
        refused > cases / 20 && accepted > cases / 4 && checked > cases / 50 && colliding > cases / 50,
        "{accepted} {refused} {checked} {colliding}"
    );
}
