//! DDPM noise schedule and DDIM sampling steps (spec `policies.md`, "Noise").
//!
//! The schedule is `squaredcos_cap_v2` (Nichol & Dhariwal's cosine schedule) as in diffusers and
//! LeRobot: `alpha_bar(s) = cos^2(((s + 0.008) / 1.008) * pi / 2)`,
//! `beta_i = min(1 - alpha_bar((i + 1) / T) / alpha_bar(i / T), 0.999)` and
//! `alphas_cumprod_i = prod_{j <= i} (1 - beta_j)`. Everything is computed in `f64`.

/// Number of diffusion steps the published Diffusion Policy trains with.
pub const NUM_TRAIN_TIMESTEPS: usize = 100;

/// Largest beta of the capped cosine schedule.
pub const MAX_BETA: f64 = 0.999;

/// `alpha_bar(s)` of the cosine schedule, `s` in `[0, 1]`.
pub fn alpha_bar(s: f64) -> f64 {
    let c = ((s + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos();
    c * c
}

/// A discrete DDPM noise schedule: betas and their cumulative products.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseSchedule {
    betas: Vec<f64>,
    alphas_cumprod: Vec<f64>,
}

impl NoiseSchedule {
    /// The `squaredcos_cap_v2` schedule with `num_train_timesteps` steps.
    ///
    /// # Panics
    /// If `num_train_timesteps` is zero.
    pub fn squaredcos_cap_v2(num_train_timesteps: usize) -> Self {
        assert!(num_train_timesteps > 0, "a noise schedule needs at least one step");
        let t = num_train_timesteps as f64;
        let betas: Vec<f64> = (0..num_train_timesteps)
            .map(|i| {
                let (s1, s2) = (i as f64 / t, (i + 1) as f64 / t);
                (1.0 - alpha_bar(s2) / alpha_bar(s1)).min(MAX_BETA)
            })
            .collect();
        let alphas_cumprod = betas
            .iter()
            .scan(1.0, |acc, b| {
                *acc *= 1.0 - b;
                Some(*acc)
            })
            .collect();
        Self { betas, alphas_cumprod }
    }

    /// Number of training diffusion steps `T`.
    pub fn num_train_timesteps(&self) -> usize {
        self.betas.len()
    }

    /// `beta_i` for `i` in `0..T`.
    pub fn betas(&self) -> &[f64] {
        &self.betas
    }

    /// `alpha_bar_i = prod_{j <= i} (1 - beta_j)` for `i` in `0..T`.
    pub fn alphas_cumprod(&self) -> &[f64] {
        &self.alphas_cumprod
    }

    /// Forward diffusion `x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) eps`, element-wise.
    pub fn add_noise(&self, x0: &[f32], eps: &[f32], t: usize) -> Vec<f32> {
        let ab = self.alphas_cumprod[t];
        let (a, b) = (ab.sqrt(), (1.0 - ab).sqrt());
        x0.iter()
            .zip(eps)
            .map(|(&x, &e)| (a * x as f64 + b * e as f64) as f32)
            .collect()
    }
}

/// Deterministic DDIM sampler (eta = 0, epsilon prediction, x0 clipped to `[-1, 1]`).
///
/// Timesteps follow diffusers' `DDIMScheduler` with "leading" spacing and `set_alpha_to_one`:
/// `step_ratio = T / n`, timesteps `(0..n).rev() * step_ratio`, and `ab_prev = 1` past the last step.
#[derive(Debug, Clone, PartialEq)]
pub struct Ddim {
    schedule: NoiseSchedule,
    step_ratio: usize,
    timesteps: Vec<usize>,
}

impl Ddim {
    /// A sampler with `num_inference_steps` steps over `schedule`.
    ///
    /// # Panics
    /// If `num_inference_steps` is zero or larger than the schedule's `T`.
    pub fn new(schedule: NoiseSchedule, num_inference_steps: usize) -> Self {
        let t = schedule.num_train_timesteps();
        assert!(
            (1..=t).contains(&num_inference_steps),
            "DDIM needs 1..={t} inference steps, got {num_inference_steps}"
        );
        let step_ratio = t / num_inference_steps;
        let timesteps = (0..num_inference_steps).rev().map(|i| i * step_ratio).collect();
        Self {
            schedule,
            step_ratio,
            timesteps,
        }
    }

    /// The schedule this sampler walks.
    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }

    /// The timesteps visited, from the noisiest down to `0`.
    pub fn timesteps(&self) -> &[usize] {
        &self.timesteps
    }

    /// `(ab_t, ab_prev)` for a step from timestep `t`.
    pub fn alphas(&self, t: usize) -> (f64, f64) {
        let ac = self.schedule.alphas_cumprod();
        let prev = t.checked_sub(self.step_ratio).map_or(1.0, |p| ac[p]);
        (ac[t], prev)
    }

    /// One DDIM step from `x_t` given the predicted noise `eps`:
    /// `x0 = clamp((x_t - sqrt(1 - ab_t) eps) / sqrt(ab_t), -1, 1)`,
    /// `x_prev = sqrt(ab_prev) x0 + sqrt(1 - ab_prev) eps`.
    pub fn step(&self, t: usize, x_t: &[f32], eps: &[f32]) -> Vec<f32> {
        let (ab, ab_prev) = self.alphas(t);
        let (sa, sb) = (ab.sqrt(), (1.0 - ab).sqrt());
        let (pa, pb) = (ab_prev.sqrt(), (1.0 - ab_prev).sqrt());
        x_t.iter()
            .zip(eps)
            .map(|(&x, &e)| {
                let (x, e) = (x as f64, e as f64);
                let x0 = ((x - sb * e) / sa).clamp(-1.0, 1.0);
                (pa * x0 + pb * e) as f32
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_constants() {
        let s = NoiseSchedule::squaredcos_cap_v2(NUM_TRAIN_TIMESTEPS);
        let b = s.betas();
        // Spec check values.
        assert!((b[0] - 6.31e-4).abs() < 5e-6, "beta_0 = {}", b[0]);
        assert!(
            (s.alphas_cumprod()[49] - 0.494).abs() < 1e-3,
            "{}",
            s.alphas_cumprod()[49]
        );
        assert_eq!(b[99], 0.999);
        // Exact values against the formula.
        let exact0 = 1.0 - alpha_bar(0.01) / alpha_bar(0.0);
        assert!((b[0] - exact0).abs() < 1e-15);
        // alpha_bar telescopes: prod (alpha_bar(i+1)/alpha_bar(i)) = alpha_bar(s)/alpha_bar(0).
        let exact49 = alpha_bar(0.5) / alpha_bar(0.0);
        assert!((s.alphas_cumprod()[49] - exact49).abs() < 1e-12);
        assert!(b.windows(2).all(|w| w[0] <= w[1]), "betas increase");
    }

    #[test]
    fn ddim_leading_timesteps_and_final_alpha() {
        let d = Ddim::new(NoiseSchedule::squaredcos_cap_v2(100), 10);
        assert_eq!(d.timesteps(), &[90, 80, 70, 60, 50, 40, 30, 20, 10, 0]);
        let ac = d.schedule().alphas_cumprod().to_vec();
        assert_eq!(d.alphas(90), (ac[90], ac[80]));
        assert_eq!(d.alphas(0), (ac[0], 1.0));
        let d100 = Ddim::new(NoiseSchedule::squaredcos_cap_v2(100), 100);
        assert_eq!(d100.timesteps().len(), 100);
        assert_eq!(d100.timesteps()[0], 99);
    }

    #[test]
    fn ddim_step_recovers_x0_with_true_noise() {
        let s = NoiseSchedule::squaredcos_cap_v2(100);
        let d = Ddim::new(s.clone(), 10);
        let x0 = [0.3f32, -0.7, 0.9];
        let eps = [0.5f32, -1.2, 0.1];
        // At the last step (ab_prev = 1) the exact noise gives back x0.
        let xt = s.add_noise(&x0, &eps, 0);
        let back = d.step(0, &xt, &eps);
        for (a, b) in back.iter().zip(x0) {
            assert!((a - b).abs() < 1e-5);
        }
        // x0 is clipped: a huge x_t gives an x0 estimate of 1.
        let out = d.step(0, &[100.0], &[0.0]);
        assert!((out[0] - 1.0).abs() < 1e-6);
    }
}
