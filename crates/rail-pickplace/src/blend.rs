//! Learned chunks made ones the arm's controller can follow (`rail pickplace eval --blend`):
//! onto the held target, then acceleration-limited. Needs no simulator.

use crate::safety::{admitted_accel, DT};

/// The joint target the controller holds and the step that reached it (target minus the one
/// before; the controller's reference moves at `motion / dt` there).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldTarget {
    pub q: [f64; 7],
    pub motion: [f64; 7],
}

/// Brings a proposal onto `held`, the controller's target when the proposal's first action is
/// due, over its first `steps` actions.
///
/// A learned chunk seldom starts where the arm is (the shipped ACT's first action is 0.03 rad
/// off on its own training data), and a jump of a few mrad in one 50 ms step already asks
/// the controller for more than the accelerations the arm filter's tracking buffer was
/// measured for (its cubic peaks at `4 |second difference| / dt^2`). So the chunk, seen as
/// continuing one step back from its first action (`a_-1 = 2 a_0 - a_1`), is shifted by a
/// cubic Hermite offset: at `a_-1` it equals the held target and moves as the reference does
/// (position and per-step motion offsets, basis `h00`, `h10`), and at action `steps - 1` the
/// offset and its slope are zero, so from there on the chunk is the policy's.
///
/// Then every step's change of motion is limited (in order, from the held target) to
/// [`BLEND_ACCEL_SHARE`] of what the arm filter admits ([`admitted_accel`]), as
/// a controller's acceleration limiter would: the chunks' own step-to-step jitter (the shipped
/// policies': 2.5 to 10 times the demonstrations') otherwise asks for more. Where the limit
/// binds the blended chunk lags the policy's. Joint targets only; the gripper command is the
/// policy's.
///
/// A proposal with a non-finite joint target is left as it is (the filter refuses it, naming
/// the target).
pub fn blend_onto(proposal: &mut [[f64; 8]], held: &HeldTarget, steps: usize) {
    let (Some(&a0), true) = (proposal.first(), steps > 0) else {
        return;
    };
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(proposal.iter().all(|a| finite(&a[..7])) && finite(&held.q) && finite(&held.motion)) {
        return;
    }
    let a1 = proposal.get(1).copied().unwrap_or(a0);
    let n = steps as f64;
    let dp: [f64; 7] = std::array::from_fn(|j| held.q[j] - (2.0 * a0[j] - a1[j]));
    // The offset's slope per unit of u = (k + 1) / steps is `steps` times its slope per step.
    let dv: [f64; 7] = std::array::from_fn(|j| n * (held.motion[j] - (a1[j] - a0[j])));
    for (k, a) in proposal.iter_mut().enumerate().take(steps) {
        let u = (k + 1) as f64 / n;
        let h00 = (2.0 * u - 3.0) * u * u + 1.0;
        let h10 = ((u - 2.0) * u + 1.0) * u;
        for j in 0..7 {
            a[j] += h00 * dp[j] + h10 * dv[j];
        }
    }
    let admitted = admitted_accel();
    let dt2 = DT * DT;
    for j in 0..7 {
        // The cubic through p_{k-1}, p_k peaks at 4 |second difference| / dt^2.
        let c = BLEND_ACCEL_SHARE * admitted[j] * dt2 / 4.0;
        let (mut prev, mut motion) = (held.q[j], held.motion[j]);
        for a in proposal.iter_mut() {
            let d = (a[j] - prev).clamp(motion - c, motion + c);
            a[j] = prev + d;
            prev = a[j];
            motion = d;
        }
    }
}

/// Share of the arm filter's admitted accelerations [`blend_onto`] limits a chunk to (the rest
/// is room for the rounding of the knots).
pub const BLEND_ACCEL_SHARE: f64 = 0.95;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safety::{cubic_peak_acc, RefState};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The controller's peak accelerations along `targets` from `held`, as the arm filter
    /// computes them before it admits a head (`ArmSafety::executed_plan`).
    fn peaks(held: &HeldTarget, targets: &[[f64; 8]]) -> Vec<[f64; 7]> {
        let mut r = RefState {
            q: held.q,
            qd: std::array::from_fn(|j| held.motion[j] / DT),
        };
        targets
            .iter()
            .map(|a| {
                let p: [f64; 7] = std::array::from_fn(|j| a[j]);
                let acc = std::array::from_fn(|j| cubic_peak_acc(r.q[j], r.qd[j], p[j]));
                r = r.after(&p);
                acc
            })
            .collect()
    }

    /// A smooth chunk (a cubic in time per joint) starting `jump` rad off the held target.
    fn chunk(rng: &mut ChaCha8Rng, held: &HeldTarget, jump: f64, len: usize) -> Vec<[f64; 8]> {
        let c: Vec<[f64; 3]> = (0..7)
            .map(|_| std::array::from_fn(|_| rng.gen_range(-0.02..0.02)))
            .collect();
        let off: Vec<f64> = (0..7).map(|_| rng.gen_range(-jump..=jump)).collect();
        (0..len)
            .map(|k| {
                let t = (k + 1) as f64 / 10.0;
                let mut a = [0.0; 8];
                for j in 0..7 {
                    a[j] = held.q[j] + off[j] + c[j][0] * t + c[j][1] * t * t + c[j][2] * t * t * t;
                }
                a[7] = rng.gen_range(0.0..0.04);
                a
            })
            .collect()
    }

    fn held(rng: &mut ChaCha8Rng) -> HeldTarget {
        HeldTarget {
            q: std::array::from_fn(|_| rng.gen_range(-1.5..1.5)),
            motion: std::array::from_fn(|_| rng.gen_range(-0.02..0.02)),
        }
    }

    #[test]
    fn blended_chunks_are_admitted_and_keep_the_gripper() {
        let admitted = admitted_accel();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for case in 0..2000 {
            let h = held(&mut rng);
            let jump = [0.0, 0.003, 0.03, 0.3][case % 4];
            let raw = chunk(&mut rng, &h, jump, 32);
            let raw_peak = peaks(&h, &raw).iter().flatten().fold(0.0f64, |m, &a| m.max(a));
            let mut b = raw.clone();
            blend_onto(&mut b, &h, [1, 8, 16, 32][case % 4]);
            for (k, acc) in peaks(&h, &b).iter().enumerate() {
                for j in 0..7 {
                    assert!(
                        acc[j] <= BLEND_ACCEL_SHARE * admitted[j] * (1.0 + 1e-9),
                        "case {case} action {k} joint {j}: {} > {} (unblended peak {raw_peak})",
                        acc[j],
                        admitted[j]
                    );
                }
            }
            assert!(
                b.iter().zip(&raw).all(|(x, y)| x[7] == y[7]),
                "case {case}: gripper changed"
            );
        }
    }

    #[test]
    fn a_chunk_the_controller_can_follow_is_kept_past_the_blend() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for case in 0..500 {
            let h = held(&mut rng);
            // Starting where the reference heads (its first two actions continue the held
            // motion), then accelerating gently.
            let raw: Vec<[f64; 8]> = (0..32usize)
                .map(|k| {
                    let late = 1e-5 * (k.saturating_sub(1) * k.saturating_sub(1)) as f64;
                    std::array::from_fn(|j| {
                        if j < 7 {
                            h.q[j] + h.motion[j] * (k + 1) as f64 + late
                        } else {
                            0.0
                        }
                    })
                })
                .collect();
            let steps = 1 + case % 20;
            let mut b = raw.clone();
            blend_onto(&mut b, &h, steps);
            for (k, (x, y)) in b.iter().zip(&raw).enumerate() {
                for j in 0..7 {
                    assert!(
                        (x[j] - y[j]).abs() < 1e-12,
                        "case {case} action {k} joint {j}: {} vs {}",
                        x[j],
                        y[j]
                    );
                }
            }
        }
        // An offset chunk equals the policy's from action `steps - 1` on while the limit does not bind.
        let h = HeldTarget {
            q: [0.0; 7],
            motion: [0.0; 7],
        };
        let raw: Vec<[f64; 8]> = (0..32).map(|_| [0.004; 8]).collect();
        let mut b = raw.clone();
        blend_onto(&mut b, &h, 24);
        assert!((b[0][0] - 0.0).abs() < 0.004 && b[0][0] > 0.0, "{}", b[0][0]);
        assert!(b[23..].iter().zip(&raw[23..]).all(|(x, y)| (x[0] - y[0]).abs() < 1e-15));
    }

    #[test]
    fn off_steps_and_bad_numbers_leave_the_chunk_alone() {
        let h = HeldTarget {
            q: [0.1; 7],
            motion: [0.0; 7],
        };
        let raw: Vec<[f64; 8]> = (0..8).map(|k| [0.5 + k as f64; 8]).collect();
        let mut b = raw.clone();
        blend_onto(&mut b, &h, 0);
        assert_eq!(b, raw);
        for bad in [f64::NAN, f64::INFINITY, -1e308 * 10.0] {
            let mut c = raw.clone();
            c[3][2] = bad;
            let before = c.clone();
            blend_onto(&mut c, &h, 8);
            assert!(c
                .iter()
                .zip(&before)
                .all(|(x, y)| x.iter().zip(y).all(|(p, q)| p == q || (p.is_nan() && q.is_nan()))));
            let bad_held = HeldTarget { q: [bad; 7], ..h };
            let mut d = raw.clone();
            blend_onto(&mut d, &bad_held, 8);
            assert_eq!(d, raw);
        }
        let mut empty: Vec<[f64; 8]> = Vec::new();
        blend_onto(&mut empty, &h, 8);
        // Huge but finite numbers do not panic; the limiter keeps the motion finite.
        let mut huge: Vec<[f64; 8]> = (0..8).map(|_| [1e300; 8]).collect();
        blend_onto(&mut huge, &h, 4);
        assert!(huge.iter().all(|a| a[..7].iter().all(|x| x.is_finite())));
    }
}
