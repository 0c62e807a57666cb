//! `rail.MazeFilter`: the RAIL filter (rail-filter's `RailFilter`) over rail-maze's
//! `MazeSafety` (exact point-mass rollouts, swept-ball checks against the inflated walls, the
//! point-mass backup planner), the model `rail maze eval --filter rail` uses. Calls are
//! serialised by a mutex, each with the GIL released.

use crate::convert::{filter_step, finite, mat2, panic_error, start_filter, step_info, value_error, vec1};
use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use rail_env::{MazeLayout, PointMassParams, PointMaze, SafetySpec};
use rail_filter::{RailFilter, SafetyModel};
use rail_maze::MazeSafety;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Mutex;

/// The RAIL filter on the PointMaze ball.
#[pyclass(frozen, module = "rail")]
pub struct MazeFilter {
    layout: MazeLayout,
    params: PointMassParams,
    spec: SafetySpec,
    action_horizon: usize,
    /// For `predict` (stateless, so outside the mutex).
    model: MazeSafety,
    inner: Mutex<Option<RailFilter<MazeSafety>>>,
}

fn layout_from(obj: &Bound<'_, PyAny>) -> PyResult<MazeLayout> {
    // As `rail maze --maze`: a built-in name, else a layout file.
    let name: String = if obj.is_instance_of::<PyString>() {
        obj.extract()?
    } else {
        let p: std::path::PathBuf = obj
            .extract()
            .map_err(|_| value_error("maze: expected u, medium, large or a layout file path"))?;
        p.display().to_string()
    };
    if let Some(l) = MazeLayout::by_name(&name) {
        return Ok(l);
    }
    let text = std::fs::read_to_string(&name).map_err(|e| {
        value_error(format!(
            "maze: {name}: not u, medium or large, and not a readable layout file ({e})"
        ))
    })?;
    MazeLayout::parse(&text).map_err(|e| value_error(format!("maze: {name}: {e}")))
}

impl MazeFilter {
    fn new_model(&self) -> MazeSafety {
        MazeSafety::new(&self.layout, &self.params, &self.spec)
    }

    fn state(obj: &Bound<'_, PyAny>) -> PyResult<[f64; 4]> {
        let v = vec1(obj, "state", Some(4))?;
        finite(&v, "state")?;
        Ok([v[0], v[1], v[2], v[3]])
    }

    fn actions(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Vec<[f64; 2]>> {
        let rows = mat2(obj, field, Some(2))?;
        for (i, r) in rows.iter().enumerate() {
            finite(r, &format!("{field}[{i}]"))?;
        }
        Ok(rows.into_iter().map(|r| [r[0], r[1]]).collect())
    }
}

fn rows2<'py, const N: usize>(py: Python<'py>, v: &[[f64; N]]) -> Bound<'py, PyArray2<f64>> {
    let rows: Vec<Vec<f64>> = v.iter().map(|r| r.to_vec()).collect();
    match PyArray2::from_vec2(py, &rows) {
        Ok(a) => a,
        // Only when `v` is empty: from_vec2 cannot know the row length.
        Err(_) => PyArray2::zeros(py, [0, N], false),
    }
}

#[pymethods]
impl MazeFilter {
    /// `MazeFilter(maze="medium", action_horizon=16, wall_margin=0.1, speed_limit=5.0)`: the
    /// D4RL PointMaze ball (MuJoCo's point-mass step at 100 Hz, actions = forces in
    /// [-1, 1]^2) in `maze` (`u`, `medium`, `large` or a layout file, as `rail maze --maze`),
    /// under the runtime specification: walls inflated by `wall_margin` (m, 0..=10) and
    /// `||v|| <= speed_limit` (m/s, (0, 1000], or None for no bound).
    #[new]
    #[pyo3(signature = (maze=None, action_horizon=None, wall_margin=None, speed_limit=Some(5.0)),
           text_signature = "(maze='medium', action_horizon=16, wall_margin=0.1, speed_limit=5.0)")]
    fn new(
        maze: Option<&Bound<'_, PyAny>>,
        action_horizon: Option<&Bound<'_, PyAny>>,
        wall_margin: Option<&Bound<'_, PyAny>>,
        speed_limit: Option<f64>,
    ) -> PyResult<Self> {
        let layout = match maze {
            Some(m) if !m.is_none() => layout_from(m)?,
            _ => MazeLayout::medium(),
        };
        let action_horizon = match action_horizon {
            Some(a) if !a.is_none() => crate::convert::int_in(a, "action_horizon", 1, 10_000)?,
            _ => rail_maze::ACTION_HORIZON,
        };
        let wall_margin = match wall_margin {
            Some(w) if !w.is_none() => crate::convert::float(w, "wall_margin")?,
            _ => 0.1,
        };
        if !(0.0..=10.0).contains(&wall_margin) {
            return Err(value_error(format!(
                "wall_margin: must be in 0..=10, got {wall_margin}"
            )));
        }
        if let Some(v) = speed_limit {
            if !(v > 0.0 && v <= 1000.0) {
                return Err(value_error(format!(
                    "speed_limit: must be in (0, 1000] or None, got {v}"
                )));
            }
        }
        let spec = SafetySpec {
            wall_margin,
            speed_limit,
        };
        // The environment's own ball, so the filter and the simulator share one source.
        let params = *PointMaze::new(layout.clone(), None, 0.2).params();
        let model = MazeSafety::new(&layout, &params, &spec);
        Ok(MazeFilter {
            layout,
            params,
            spec,
            action_horizon,
            model,
            inner: Mutex::new(None),
        })
    }

    #[getter]
    fn action_horizon(&self) -> usize {
        self.action_horizon
    }
    /// Seconds per action (the simulator's step).
    #[getter]
    fn dt(&self) -> f64 {
        self.params.dt
    }
    #[getter]
    fn wall_margin(&self) -> f64 {
        self.spec.wall_margin
    }
    #[getter]
    fn speed_limit(&self) -> Option<f64> {
        self.spec.speed_limit
    }
    /// Re-plans in which the filter intervened since the last reset.
    #[getter]
    fn interventions(&self) -> usize {
        let g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        g.as_ref().map(|f| f.telemetry().interventions()).unwrap_or(0)
    }

    /// The filter's model of the ball: the states (len(actions), 4) after each action from
    /// `state` = `[x, y, vx, vy]` (the simulator's step, up to floating-point order).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let s = Self::state(state)?;
        let a = Self::actions(actions, "actions")?;
        let out = py
            .detach(|| catch_unwind(AssertUnwindSafe(|| self.model.predict(&s, &a))))
            .map_err(|p| panic_error("MazeFilter.predict", p))?;
        Ok(rows2(py, &out))
    }

    /// Start an episode at `state` = `[x, y, vx, vy]`: plan a first backup (Alg. 1 lines
    /// 2-4). Raises `ValueError` when no certified backup plan exists from this state.
    fn reset(&self, py: Python<'_>, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let s = Self::state(state)?;
        let (model, ta) = (self.new_model(), self.action_horizon);
        let started = py.detach(|| start_filter(model, ta, &s));
        let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        *g = None;
        *g = Some(started.map_err(|e| e.into_py("MazeFilter.reset"))?);
        Ok(())
    }

    /// Filter the policy's `plan` (H, 2) of forces from `state` (Alg. 2), H >= action_horizon.
    /// Returns `(actions, info)`: `action_horizon` forces, the policy's head if it is safe in
    /// continuous time and a backup exists after it, else the stored backup's; `info` has
    /// `intervened`, `reason`, `backup_left`, `replan`, `reset` and `elapsed_us`.
    fn filter<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
        plan: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>)> {
        let s = Self::state(state)?;
        let plan = Self::actions(plan, "plan")?;
        if plan.len() < self.action_horizon {
            return Err(value_error(format!(
                "plan: expected at least {} rows (the action horizon), got {}",
                self.action_horizon,
                plan.len()
            )));
        }
        let step = py
            .detach(|| {
                let mut g = self.inner.lock().unwrap_or_else(|e| e.into_inner());
                let fresh = g.is_none().then(|| (self.new_model(), self.action_horizon));
                filter_step(&mut g, fresh, &s, &plan)
            })
            .map_err(|e| e.into_py("MazeFilter.filter"))?;
        let info = step_info(py, &step)?;
        Ok((rows2(py, &step.actions), info))
    }

    fn __repr__(&self) -> String {
        format!(
            "MazeFilter(<{}x{} layout>, action_horizon={}, wall_margin={}, speed_limit={})",
            self.layout.rows(),
            self.layout.cols(),
            self.action_horizon,
            self.spec.wall_margin,
            self.spec.speed_limit.map_or("None".to_string(), |v| v.to_string())
        )
    }
}
