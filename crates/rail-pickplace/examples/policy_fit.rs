//! How well a checkpoint fits its training data, without the simulator in the loop: for
//! episodes 0-4 of the dataset at steps 1, 40, 80, 120, 160, the chunk predicted from the two
//! last observations against the dataset's next 8 actions (mean |error| per joint and step, rad)
//! and the mean |second difference| of each (the jitter the controller then follows).
//!
//! `cargo run --release -p rail-pickplace --example policy_fit -- DATASET CHECKPOINT...`
fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 3 {
        eprintln!("usage: policy_fit DATASET CHECKPOINT...");
        std::process::exit(2);
    }
    let ds = match rail_policy::dataset::read_dataset(std::path::Path::new(&a[1])) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("DATASET: {e}");
            std::process::exit(2);
        }
    };
    let second = |x: &[Vec<f32>], k: usize, j: usize| {
        let before = if k > 1 { x[k - 2][j] } else { x[k - 1][j] };
        (x[k][j] - 2.0 * x[k - 1][j] + before).abs() as f64
    };
    for ck in &a[2..] {
        let p = match rail_policy::load_policy(std::path::Path::new(ck)) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("CHECKPOINT {ck}: {e}");
                std::process::exit(2);
            }
        };
        let (mut err, mut jit_p, mut jit_d, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for ep in ds.episodes.iter().take(5) {
            for t in [1usize, 40, 80, 120, 160] {
                let h = vec![ep.observation[t - 1].clone(), ep.observation[t].clone()];
                let c = p.predict_chunk(&h, 7).expect("the checkpoint fits the dataset");
                let d = &ep.action[t..t + 8];
                for k in 0..8 {
                    for j in 0..7 {
                        err += (c[k][j] - d[k][j]).abs() as f64;
                        if k > 0 {
                            jit_p += second(&c, k, j);
                            jit_d += second(d, k, j);
                        }
                    }
                    n += 1;
                }
            }
        }
        let m = (7 * n) as f64;
        println!(
            "{ck}: mean |a_pred - a_data| {:.4} rad; mean |second difference| predicted {:.5}, data {:.5}",
            err / m,
            jit_p / m,
            jit_d / m
        );
    }
}
