//! `rail.ArmFilter`: the RAIL filter (rail-filter's `RailFilter`, Alg. 1 and 2) over
//! rail-arm's `ArmModel` (head plans certified by rail-robot's verifier, backup plans from
//! rail-plan's ARMTD planner). The state sits behind a mutex: calls from several threads
//! are serialised, each one with the GIL released.

use crate::convert::{filter_step, finite, mat2, start_filter, step_info, value_error, vec1};
use crate::Scene;
use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rail_arm::{ArmModel, ArmState};
use rail_filter::RailFilter;
use rail_plan::arm::{ArmPlanner, ArmPlannerConfig, PlanError};
use std::sync::{Arc, Mutex};

fn plan_error(e: PlanError) -> PyErr {
    value_error(e.to_string())
}

/// The RAIL filter on an arm.
#[pyclass(frozen, module = "rail")]
pub struct ArmFilter {
    scene: Arc<rail_robot::Scene>,
    cfg: ArmPlannerConfig,
    action_horizon: usize,
    /// The family's acceleration bound (the given one, or the robot's limits).
    accel: Vec<f64>,
    /// `None` until `reset` (or the first `filter`, which resets from its state).
    inner: Mutex<Option<RailFilter<ArmModel>>>,
}

impl ArmFilter {
    fn state(&self, q: &Bound<'_, PyAny>, qd: &Bound<'_, PyAny>) -> PyResult<ArmState> {
        let n = self.scene.robot.n_joints;
        let q = vec1(q, "q", Some(n))?;
        let qd = vec1(qd, "qd", Some(n))?;
        finite(&q, "q")?;
        finite(&qd, "qd")?;
        Ok(ArmState { q, qd })
    }

    fn new_model(&self) -> PyResult<ArmModel> {
        let planner = ArmPlanner::new((*self.scene).clone(), self.cfg.clone()).map_err(plan_error)?;
        Ok(ArmModel::new(planner, None))
    }
}

/// Velocities of the knots `p_1..p_H` after `p_0 = q` at spacing `dt`: central differences
/// inside, the second-order one-sided difference at the end (both exact for motion at
/// constant acceleration).
fn knot_velocities(q: &[f64], plan_q: &[Vec<f64>], dt: f64) -> Vec<Vec<f64>> {
    let h = plan_q.len();
    let p = |i: usize| -> &[f64] {
        if i == 0 {
            q
        } else {
            &plan_q[i - 1]
        }
    };
    (1..=h)
        .map(|i| {
            (0..q.len())
                .map(|j| {
                    if i < h {
                        (p(i + 1)[j] - p(i - 1)[j]) / (2.0 * dt)
                    } else if i >= 2 {
                        (3.0 * p(i)[j] - 4.0 * p(i - 1)[j] + p(i - 2)[j]) / (2.0 * dt)
                    } else {
                        (p(i)[j] - p(i - 1)[j]) / dt
                    }
                })
                .collect()
        })
        .collect()
}

#[pymethods]
impl ArmFilter {
    /// `ArmFilter(scene, dt, action_horizon, accel_bound=None)`: plans are knots at spacing
    /// `dt`; the first `action_horizon` of each are executed (T_a) and the ARMTD backup
    /// plans' planning phase is as long; `accel_bound` (default: the robot's limits) is the
    /// tracking assumption of the head plans and the backup family.
    #[new]
    #[pyo3(signature = (scene, dt, action_horizon, accel_bound=None))]
    fn new(
        scene: &Bound<'_, Scene>,
        dt: &Bound<'_, PyAny>,
        action_horizon: &Bound<'_, PyAny>,
        accel_bound: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let scene = scene.get().inner.clone();
        let dt = crate::convert::float(dt, "dt")?;
        let action_horizon = crate::convert::int_in(action_horizon, "action_horizon", 1, 10_000)?;
        let accel_bound = match accel_bound {
            Some(a) if !a.is_none() => Some(vec1(a, "accel_bound", Some(scene.robot.n_joints))?),
            _ => None,
        };
        let cfg = ArmPlannerConfig {
            dt,
            plan_steps: action_horizon,
            accel_bound,
            ..ArmPlannerConfig::default()
        };
        // Check the configuration now (dt, accel_bound), naming the field.
        let accel = ArmPlanner::new((*scene).clone(), cfg.clone())
            .map_err(plan_error)?
            .family()
            .accel_bound
            .clone();
        Ok(ArmFilter {
            scene,
            cfg,
            action_horizon,
            accel,
            inner: Mutex::new(None),
        })
    }

    #[getter]
    fn dt(&self) -> f64 {
        self.cfg.dt
    }
    #[getter]
    fn action_horizon(&self) -> usize {
        self.action_horizon
    }
    /// The acceleration bound of head plans and backups.
    #[getter]
    fn accel_bound<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.accel)
    }
    /// Re-plans in which the filter intervened since the last reset.
    #[getter]
    fn interventions(&self) -> usize {
        let g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        g.as_ref().map(|f| f.telemetry().interventions()).unwrap_or(0)
    }

    /// Start an episode at `(q, qd)`: forget the stored backup and plan a first one (Alg. 1
    /// lines 2-4). Raises `ValueError` when no certified backup plan exists from this state
    /// (the robot is not known to be able to stop safely from it: nothing can be filtered).
    fn reset(&self, py: Python<'_>, q: &Bound<'_, PyAny>, qd: &Bound<'_, PyAny>) -> PyResult<()> {
        let s = self.state(q, qd)?;
        let model = self.new_model()?;
        let ta = self.action_horizon;
        let started = py.detach(|| start_filter(model, ta, &s));
        let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        *g = None;
        *g = Some(started.map_err(|e| e.into_py("ArmFilter.reset"))?);
        Ok(())
    }

    /// Filter one plan at state `(q, qd)` (Alg. 2). `plan_q`: (H, n_joints) joint positions
    /// at `dt, 2 dt, ...` after now, H >= action_horizon; `plan_qd`: their velocities (default:
    /// finite differences of `plan_q`, exact for motion at constant acceleration).
    /// Returns `(actions, info)`: `actions` (action_horizon, n_joints) positions to execute,
    /// the policy's head if certified, else the stored backup plan's next knots; `info` has
    /// `intervened`, `reason` (None, "head_unsafe" or "no_backup_after_head"), `qd` (the
    /// actions' velocities), `backup_left`, `replan`, `reset` (whether this call reset the
    /// filter first, as the first call after construction does) and `elapsed_us`.
    #[pyo3(signature = (q, qd, plan_q, plan_qd=None))]
    fn filter<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        plan_q: &Bound<'py, PyAny>,
        plan_qd: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
        let n = self.scene.robot.n_joints;
        let s = self.state(q, qd)?;
        let pq = mat2(plan_q, "plan_q", Some(n))?;
        if pq.len() < self.action_horizon {
            return Err(value_error(format!(
                "plan_q: expected at least {} rows (the action horizon), got {}",
                self.action_horizon,
                pq.len()
            )));
        }
        for (i, row) in pq.iter().enumerate() {
            finite(row, &format!("plan_q[{i}]"))?;
        }
        let pqd = match plan_qd {
            Some(v) if !v.is_none() => {
                let v = mat2(v, "plan_qd", Some(n))?;
                if v.len() != pq.len() {
                    return Err(value_error(format!(
                        "plan_qd: {} rows, but plan_q has {}",
                        v.len(),
                        pq.len()
                    )));
                }
                for (i, row) in v.iter().enumerate() {
                    finite(row, &format!("plan_qd[{i}]"))?;
                }
                v
            }
            _ => knot_velocities(&s.q, &pq, self.cfg.dt),
        };
        let plan: Vec<ArmState> = pq.into_iter().zip(pqd).map(|(q, qd)| ArmState { q, qd }).collect();
        let fresh = {
            let g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
            g.is_none()
        };
        let fresh_model = if fresh {
            Some((self.new_model()?, self.action_horizon))
        } else {
            None
        };
        let step = py
            .detach(|| {
                let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                filter_step(&mut g, fresh_model, &s, &plan)
            })
            .map_err(|e| e.into_py("ArmFilter.filter"))?;
        let aq: Vec<Vec<f64>> = step.actions.iter().map(|a| a.q.clone()).collect();
        let aqd: Vec<Vec<f64>> = step.actions.iter().map(|a| a.qd.clone()).collect();
        let info = step_info(py, &step)?;
        info.set_item(
            "qd",
            PyArray2::from_vec2(py, &aqd).map_err(|e| value_error(e.to_string()))?,
        )?;
        Ok((
            PyArray2::from_vec2(py, &aq).map_err(|e| value_error(e.to_string()))?,
            info,
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "ArmFilter(scene=<{} boxes>, dt={}, action_horizon={})",
            self.scene.obstacles.len(),
            self.cfg.dt,
            self.action_horizon
        )
    }
}
