//! The maze with the filter on its own thread beside the ball, paced in real time (paper Sec.
//! VII): while a head runs, the policy proposes the next plan from the predicted state and the
//! filter certifies it; an answer late for its head lets the backup plan continue.

use super::*;
use rail_filter::run_episode_realtime;
use std::time::Duration;

/// What the real-time loop measured over an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RealtimeSummary {
    /// Actions per second = time_scale / dt.
    pub time_scale: f64,
    pub answers_on_time: usize,
    /// Chunks that ran from the backup plan because the answer was late.
    pub late: usize,
    /// Latency of an answer (policy + filter, on their own thread), microseconds.
    pub latency_us_median: Option<f64>,
    pub latency_us_p99: Option<f64>,
    /// The time one head runs for (T_a dt / time_scale): each answer's deadline.
    pub deadline_us: f64,
}

/// `episodes` filtered episodes one after another (the loop needs the machine's time), each
/// paced at one action per `dt / time_scale` seconds.
pub fn evaluate_realtime(
    maze: &str,
    layout: &MazeLayout,
    cfg: &EvalConfig,
    episodes: usize,
    time_scale: f64,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<(EvalReport, RealtimeSummary), MazeError> {
    if !(time_scale.is_finite() && time_scale > 0.0) {
        return Err(MazeError::TimeScale(time_scale));
    }
    let cfg = EvalConfig {
        filter: true,
        resample: 0,
        ..cfg.clone()
    };
    let (mut on_time, mut late, mut lat) = (0, 0, Vec::new());
    let mut rows: Vec<EpisodeOut> = Vec::with_capacity(episodes);
    for index in 0..episodes {
        let Setup {
            env,
            monitor,
            paper_monitor,
            rail,
            policy,
            ..
        } = setup(layout, &cfg, index)?;
        let started_inside = crate::starts_inside(&env);
        let dt = env.params().dt;
        let filter = rail.expect("the real-time loop always filters");
        let mut plant = MazePlant {
            env,
            monitor,
            metrics: EpisodeMetrics::default(),
            paper_monitor,
            paper_unsafe_steps: 0,
            speed_steps: [0, 0],
            trace: None,
        };
        let mut replans = 0;
        let period = Duration::from_secs_f64(dt / time_scale);
        let (_, st, _, f) = run_episode_realtime(&mut plant, policy, filter, period, |_, _| replans += 1);
        (on_time, late) = (on_time + st.on_time, late + st.late);
        let us: Vec<f64> = st.latency.iter().map(|t| t.as_secs_f64() * 1e6).collect();
        lat.extend(&us);
        let m = plant.metrics;
        let record = EpisodeRecord {
            episode: index,
            success: m.success,
            steps: m.steps,
            unsafe_steps: m.unsafe_steps,
            paper_unsafe_steps: plant.paper_unsafe_steps,
            unsafe_speed_steps: plant.speed_steps[0],
            paper_unsafe_speed_steps: plant.speed_steps[1],
            interventions: f.telemetry().interventions(),
            replans,
            resampled_plans: 0,
            resamples_accepted: 0,
            started_inside,
        };
        rows.push((record, us, Vec::new(), Vec::new()));
        if let Some(tick) = progress {
            tick();
        }
    }
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| (!lat.is_empty()).then(|| lat[((lat.len() - 1) as f64 * p).round() as usize]);
    let dt = PointMassParams::default().dt;
    let summary = RealtimeSummary {
        time_scale,
        answers_on_time: on_time,
        late,
        latency_us_median: q(0.5),
        latency_us_p99: q(0.99),
        deadline_us: cfg.action_steps as f64 * dt / time_scale * 1e6,
    };
    Ok((report(maze, &cfg, rows), summary))
}
