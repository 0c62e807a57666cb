//! # rail-py
//!
//! The Python extension `rail._rail` (re-exported by the package `rail`, python/rail): thin
//! bindings over rail-robot (scenes, URDF robots, head-plan verification), rail-plan (the
//! ARMTD backup planner) and rail-filter (the RAIL loop) through rail-arm's and rail-maze's
//! SafetyModels.
//! Nothing is computed here that the crates do not compute for the CLI:
//!
//! - inputs are NumPy float64 arrays (anything `numpy.asarray` takes), shape-checked, and
//!   validated by the same schema code as `rail verify` (`PlanSpec::build`,
//!   `SceneSpec::build`), so errors are `ValueError`s with the CLI's field names;
//! - verification and planning run with the GIL released (`Python::detach`), a batch in
//!   parallel on rayon's pool, results in input order;
//! - every object is `Send + Sync` (scenes are immutable, the filter's state sits behind a
//!   mutex), so one object may be shared by Python threads;
//! - a Rust panic is caught at the boundary and raised as `RuntimeError`.

mod convert;
mod filter;
mod maze;

use convert::{known_keys, mat2, panic_error, required, robot_error, value_error, vec1};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};
use rail_robot::scene::{BaseSpec, ObstacleSpec, RobotSpec};
use rail_robot::{HeadPlan, HeadPlanVerifier, OccupancyConfig, PlanSpec, RobotModel, SceneSpec, VerifierConfig};
use rail_sets::ArcEnclosure;
use rayon::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// A robot model: the built-in Panda or a URDF file.
#[pyclass(frozen, module = "rail")]
#[derive(Clone)]
pub struct Robot {
    pub(crate) model: Arc<RobotModel>,
    /// How to make it again (`{"urdf": absolute path}` for URDF), for `to_dict` and pickling.
    pub(crate) spec: RobotSpec,
}

fn f64_list<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, numpy::PyArray1<f64>> {
    numpy::PyArray1::from_slice(py, v)
}

#[pymethods]
impl Robot {
    /// The built-in Franka Panda (7 joints; links link1..link7, hand, fingers).
    #[staticmethod]
    fn panda() -> Self {
        Robot {
            model: Arc::new(rail_robot::panda()),
            spec: RobotSpec::Builtin("panda".into()),
        }
    }

    /// Load a URDF file (revolute, continuous and fixed joints; box, cylinder or sphere
    /// collision geometry; `<limit velocity>` required).
    #[staticmethod]
    fn from_urdf(path: PathBuf) -> PyResult<Self> {
        let abs = std::path::absolute(&path).unwrap_or(path);
        let model = rail_robot::urdf::load_urdf(&abs).map_err(robot_error)?;
        Ok(Robot {
            model: Arc::new(model),
            spec: RobotSpec::Urdf { urdf: abs },
        })
    }

    #[getter]
    fn name(&self) -> String {
        self.model.name.clone()
    }
    #[getter]
    fn n_joints(&self) -> usize {
        self.model.n_joints
    }
    /// Names of the links, in the model's order (those with volumes are checked).
    #[getter]
    fn link_names(&self) -> Vec<String> {
        self.model.links.iter().map(|l| l.name.clone()).collect()
    }
    #[getter]
    fn q_min<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        f64_list(py, &self.model.limits.q_min)
    }
    #[getter]
    fn q_max<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        f64_list(py, &self.model.limits.q_max)
    }
    #[getter]
    fn qd_max<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        f64_list(py, &self.model.limits.qd_max)
    }
    /// Acceleration limits, `None` for URDF robots (plans must then give `accel_bound`).
    #[getter]
    fn qdd_max<'py>(&self, py: Python<'py>) -> Option<Bound<'py, numpy::PyArray1<f64>>> {
        self.model.limits.qdd_max.as_ref().map(|a| f64_list(py, a))
    }

    fn __repr__(&self) -> String {
        match &self.spec {
            RobotSpec::Builtin(n) => format!("Robot.panda()  # {n}, {} joints", self.model.n_joints),
            RobotSpec::Urdf { urdf } => format!(
                "Robot.from_urdf({:?})  # {} joints",
                urdf.display().to_string(),
                self.model.n_joints
            ),
        }
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let cls = py.get_type::<Robot>();
        match &slf.get().spec {
            RobotSpec::Builtin(_) => Ok((cls.getattr("panda")?, PyTuple::empty(py))),
            RobotSpec::Urdf { urdf } => Ok((cls.getattr("from_urdf")?, PyTuple::new(py, [urdf.clone()])?)),
        }
    }
}

/// A robot among box obstacles, immutable; verification is thread-safe.
#[pyclass(frozen, module = "rail")]
pub struct Scene {
    pub(crate) inner: Arc<rail_robot::Scene>,
    pub(crate) robot: Robot,
    pub(crate) spec: SceneSpec,
}

fn obstacle_from_dict(d: &Bound<'_, PyDict>, field: &str) -> PyResult<ObstacleSpec> {
    known_keys(d, field, &["center", "half_extents", "rotation"])?;
    let center = convert::fixed::<3>(
        &required(d, "center", &format!("{field}.center"))?,
        &format!("{field}.center"),
    )?;
    let half_extents = convert::fixed::<3>(
        &required(d, "half_extents", &format!("{field}.half_extents"))?,
        &format!("{field}.half_extents"),
    )?;
    let rotation = match d.get_item("rotation")? {
        Some(r) if !r.is_none() => Some(convert::fixed::<4>(&r, &format!("{field}.rotation"))?),
        _ => None,
    };
    Ok(ObstacleSpec {
        center,
        half_extents,
        rotation,
    })
}

/// Obstacles as a sequence of dicts `{"center", "half_extents", "rotation"?}`, or as one
/// dict of arrays `{"center": (N, 3), "half_extents": (N, 3), "rotation": (N, 4)?}`.
fn obstacles_from(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<ObstacleSpec>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    if let Ok(d) = obj.cast::<PyDict>() {
        known_keys(d, "obstacles", &["center", "half_extents", "rotation"])?;
        let c = mat2(&required(d, "center", "obstacles.center")?, "obstacles.center", Some(3))?;
        let h = mat2(
            &required(d, "half_extents", "obstacles.half_extents")?,
            "obstacles.half_extents",
            Some(3),
        )?;
        let r = match d.get_item("rotation")? {
            Some(r) if !r.is_none() => Some(mat2(&r, "obstacles.rotation", Some(4))?),
            _ => None,
        };
        if h.len() != c.len() {
            return Err(value_error(format!(
                "obstacles.half_extents: {} rows, but obstacles.center has {}",
                h.len(),
                c.len()
            )));
        }
        if let Some(r) = &r {
            if r.len() != c.len() {
                return Err(value_error(format!(
                    "obstacles.rotation: {} rows, but obstacles.center has {}",
                    r.len(),
                    c.len()
                )));
            }
        }
        return Ok((0..c.len())
            .map(|i| ObstacleSpec {
                center: [c[i][0], c[i][1], c[i][2]],
                half_extents: [h[i][0], h[i][1], h[i][2]],
                rotation: r.as_ref().map(|r| [r[i][0], r[i][1], r[i][2], r[i][3]]),
            })
            .collect());
    }
    if obj.is_instance_of::<PyString>() {
        return Err(value_error(
            "obstacles: expected a list of dicts or a dict of arrays, got str",
        ));
    }
    let items = obj
        .try_iter()
        .map_err(|_| value_error("obstacles: expected a list of dicts or a dict of arrays"))?;
    let mut out = Vec::new();
    for (i, item) in items.enumerate() {
        let item = item?;
        let field = format!("obstacles[{i}]");
        let d = item.cast::<PyDict>().map_err(|_| {
            value_error(format!(
                "{field}: expected a dict with center, half_extents and optional rotation"
            ))
        })?;
        out.push(obstacle_from_dict(d, &field)?);
    }
    Ok(out)
}

fn base_from(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<BaseSpec>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let d = obj
        .cast::<PyDict>()
        .map_err(|_| value_error("base: expected None or a dict {\"position\": [3], \"rotation\": [w, x, y, z]}"))?;
    known_keys(d, "base", &["position", "rotation"])?;
    let position = match d.get_item("position")? {
        Some(p) if !p.is_none() => convert::fixed::<3>(&p, "base.position")?,
        _ => [0.0; 3],
    };
    let rotation = match d.get_item("rotation")? {
        Some(r) if !r.is_none() => Some(convert::fixed::<4>(&r, "base.rotation")?),
        _ => None,
    };
    Ok(Some(BaseSpec { position, rotation }))
}

fn obstacle_dict<'py>(py: Python<'py>, o: &ObstacleSpec) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("center", o.center.to_vec())?;
    d.set_item("half_extents", o.half_extents.to_vec())?;
    if let Some(r) = o.rotation {
        d.set_item("rotation", r.to_vec())?;
    }
    Ok(d)
}

/// The verifier options of `rail verify` (`--partitions`, `--refine`, `--arc`).
fn verifier_config(
    partitions: Option<&Bound<'_, PyAny>>,
    refine: Option<&Bound<'_, PyAny>>,
    arc: Option<&str>,
) -> PyResult<VerifierConfig> {
    let partitions = match partitions {
        Some(p) if !p.is_none() => convert::int_in(p, "partitions", 1, VerifierConfig::MAX_PARTITIONS as i64)?,
        _ => 1,
    };
    let refine = match refine {
        Some(r) if !r.is_none() => convert::int_in(r, "refine", 0, VerifierConfig::MAX_REFINE as i64)?,
        _ => 3,
    };
    let arc = match arc.unwrap_or("taylor") {
        "taylor" => ArcEnclosure::Taylor,
        "rectangle" => ArcEnclosure::Rectangle,
        other => {
            return Err(value_error(format!(
                "arc: must be \"taylor\" or \"rectangle\", got \"{other}\""
            )))
        }
    };
    let cfg = VerifierConfig {
        partitions,
        refine,
        occupancy: OccupancyConfig {
            arc,
            ..OccupancyConfig::default()
        },
        stop_at_first: false,
    };
    cfg.validate().map_err(robot_error)?;
    Ok(cfg)
}

/// One plan from Python values, validated exactly as `rail verify` validates a plan file
/// (`prefix` = `"[i]."` in a batch, as the CLI names fields of a batch).
fn plan_from(
    robot: &RobotModel,
    q: &Bound<'_, PyAny>,
    qd: &Bound<'_, PyAny>,
    dt: &Bound<'_, PyAny>,
    accel_bound: Option<&Bound<'_, PyAny>>,
    prefix: &str,
) -> PyResult<HeadPlan> {
    let spec = PlanSpec {
        dt: convert::float(dt, &format!("{prefix}dt"))?,
        q: mat2(q, &format!("{prefix}q"), None)?,
        qd: mat2(qd, &format!("{prefix}qd"), None)?,
        accel_bound: match accel_bound {
            Some(a) if !a.is_none() => Some(vec1(a, &format!("{prefix}accel_bound"), None)?),
            _ => None,
        },
    };
    spec.build(robot).map_err(|e| value_error(format!("{prefix}{e}")))
}

/// Verify `plans` on `scene` with the GIL released (in parallel for more than one plan);
/// each verdict timed as the CLI times it (the verifier call alone).
fn verify_all(
    py: Python<'_>,
    scene: &Arc<rail_robot::Scene>,
    cfg: VerifierConfig,
    plans: &[HeadPlan],
) -> PyResult<Vec<Verdict>> {
    py.detach(|| {
        catch_unwind(AssertUnwindSafe(|| {
            let verifier = HeadPlanVerifier::new(scene.clone(), cfg).map_err(|e| e.to_string())?;
            let one = |p: &HeadPlan| {
                let t0 = Instant::now();
                let v = verifier.verify(p);
                Verdict {
                    v,
                    elapsed_us: t0.elapsed().as_micros() as u64,
                }
            };
            Ok::<_, String>(if plans.len() == 1 {
                vec![one(&plans[0])]
            } else {
                plans.par_iter().map(one).collect()
            })
        }))
    })
    .map_err(|p| panic_error("verify", p))?
    .map_err(value_error)
}

fn read_scene_file(path: &Path) -> PyResult<(SceneSpec, PathBuf)> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        let msg = format!("{}: cannot read: {e}", path.display());
        if e.kind() == std::io::ErrorKind::NotFound {
            PyFileNotFoundError::new_err(msg)
        } else {
            PyOSError::new_err(msg)
        }
    })?;
    let spec = parse_scene(&text).map_err(|m| value_error(format!("{}: {m}", path.display())))?;
    let dir = path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    Ok((spec, dir))
}

/// The CLI's scene parse (serde with the JSON path of the bad field).
fn parse_scene(text: &str) -> Result<SceneSpec, String> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let p = e.path().to_string();
        let inner = e.into_inner();
        if p == "." || p == "?" {
            format!("invalid JSON: {inner}")
        } else {
            format!("{p}: {inner}")
        }
    })
}

impl Scene {
    fn from_spec(mut spec: SceneSpec, dir: &Path, robot: Option<Robot>, prefix: &str) -> PyResult<Self> {
        let err = |e: rail_robot::RobotError| -> PyErr {
            match e {
                rail_robot::RobotError::Io { .. } => robot_error(e),
                e => value_error(format!("{prefix}{e}")),
            }
        };
        let (scene, robot) = match robot {
            // An already loaded robot: the spec's robot is only a placeholder for building.
            Some(r) => {
                let placeholder = SceneSpec {
                    robot: RobotSpec::Builtin("panda".into()),
                    ..spec.clone()
                };
                let mut s = placeholder.build(dir).map_err(err)?;
                s.robot = (*r.model).clone();
                spec.robot = r.spec.clone();
                (s, r)
            }
            None => {
                if let RobotSpec::Urdf { urdf } = &spec.robot {
                    let abs = std::path::absolute(dir.join(urdf)).unwrap_or_else(|_| dir.join(urdf));
                    spec.robot = RobotSpec::Urdf { urdf: abs };
                }
                let s = spec.build(dir).map_err(err)?;
                let r = Robot {
                    model: Arc::new(s.robot.clone()),
                    spec: spec.robot.clone(),
                };
                (s, r)
            }
        };
        Ok(Scene {
            inner: Arc::new(scene),
            robot,
            spec,
        })
    }

    fn to_json(&self) -> String {
        serde_json::to_string(&self.spec).unwrap_or_else(|_| "{}".into())
    }
}

#[pymethods]
impl Scene {
    /// `Scene(robot="panda" | Robot, obstacles=[...], base=None)`.
    #[new]
    #[pyo3(signature = (robot=None, obstacles=None, base=None), text_signature = "(robot='panda', obstacles=None, base=None)")]
    fn new(
        robot: Option<&Bound<'_, PyAny>>,
        obstacles: Option<&Bound<'_, PyAny>>,
        base: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (robot_spec, loaded) = match robot {
            None => (RobotSpec::Builtin("panda".into()), None),
            Some(r) if r.is_none() => (RobotSpec::Builtin("panda".into()), None),
            Some(r) => {
                if let Ok(rb) = r.cast::<Robot>() {
                    (rb.get().spec.clone(), Some(rb.get().clone()))
                } else if let Ok(name) = r.extract::<String>() {
                    (RobotSpec::Builtin(name), None)
                } else {
                    return Err(value_error("robot: expected \"panda\" or a rail.Robot"));
                }
            }
        };
        let spec = SceneSpec {
            robot: robot_spec,
            base: base_from(base)?,
            obstacles: obstacles_from(obstacles)?,
        };
        Scene::from_spec(spec, Path::new("."), loaded, "")
    }

    /// A scene from a JSON file (the CLI's `--scene` format; a relative URDF path is
    /// relative to the file) or from a dict of the same form (relative to the working
    /// directory).
    #[staticmethod]
    fn from_json(path_or_dict: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = path_or_dict.py();
        if path_or_dict.is_instance_of::<PyDict>() {
            let text: String = py
                .import("json")?
                .call_method1("dumps", (path_or_dict,))
                .map_err(|e| value_error(format!("scene: not JSON-serialisable ({})", e.value(py))))?
                .extract()?;
            let spec = parse_scene(&text).map_err(value_error)?;
            return Scene::from_spec(spec, Path::new("."), None, "");
        }
        let path: PathBuf = path_or_dict
            .extract()
            .map_err(|_| value_error("path_or_dict: expected a path (str or os.PathLike) or a dict"))?;
        let (spec, dir) = read_scene_file(&path)?;
        Scene::from_spec(spec, &dir, None, &format!("{}: ", path.display()))
    }

    #[getter]
    fn robot(&self) -> Robot {
        self.robot.clone()
    }
    #[getter]
    fn n_joints(&self) -> usize {
        self.inner.robot.n_joints
    }
    /// The obstacles as dicts (`center`, `half_extents`, `rotation` when given).
    #[getter]
    fn obstacles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let l = PyList::empty(py);
        for o in &self.spec.obstacles {
            l.append(obstacle_dict(py, o)?)?;
        }
        Ok(l)
    }

    /// The scene in the JSON form `rail verify --scene` reads.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?.call_method1("loads", (self.to_json(),))
    }

    /// Certify one head plan (the claim of `rail verify`): knots `q`, `qd` of shape
    /// (N, n_joints) at spacing `dt`, tracked with `|qdd| <= accel_bound` (default: the
    /// robot's acceleration limits). The GIL is released while verifying.
    #[pyo3(
        signature = (q, qd, dt, accel_bound=None, partitions=None, refine=None, arc=None),
        text_signature = "(self, q, qd, dt, accel_bound=None, partitions=1, refine=3, arc='taylor')"
    )]
    #[allow(clippy::too_many_arguments)]
    fn verify(
        &self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
        qd: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
        accel_bound: Option<&Bound<'_, PyAny>>,
        partitions: Option<&Bound<'_, PyAny>>,
        refine: Option<&Bound<'_, PyAny>>,
        arc: Option<&str>,
    ) -> PyResult<Verdict> {
        let cfg = verifier_config(partitions, refine, arc)?;
        let plan = plan_from(&self.inner.robot, q, qd, dt, accel_bound, "")?;
        let mut out = verify_all(py, &self.inner, cfg, std::slice::from_ref(&plan))?;
        Ok(out.remove(0))
    }

    /// Certify many plans, each a dict `{"dt", "q", "qd", "accel_bound"?}` (a `rail verify`
    /// batch); in parallel in Rust with the GIL released; verdicts in input order. Errors
    /// name the plan as the CLI does (`[3].q[0]: expected 7 joint values, got 6`).
    #[pyo3(
        signature = (plans, partitions=None, refine=None, arc=None),
        text_signature = "(self, plans, partitions=1, refine=3, arc='taylor')"
    )]
    fn verify_batch(
        &self,
        py: Python<'_>,
        plans: &Bound<'_, PyAny>,
        partitions: Option<&Bound<'_, PyAny>>,
        refine: Option<&Bound<'_, PyAny>>,
        arc: Option<&str>,
    ) -> PyResult<Vec<Verdict>> {
        let cfg = verifier_config(partitions, refine, arc)?;
        if plans.is_instance_of::<PyDict>() || plans.is_instance_of::<PyString>() {
            return Err(value_error("plans: expected a list of plan dicts"));
        }
        let items = plans
            .try_iter()
            .map_err(|_| value_error("plans: expected a list of plan dicts"))?;
        let mut parsed = Vec::new();
        for (i, item) in items.enumerate() {
            let item = item?;
            let prefix = format!("[{i}].");
            let d = item.cast::<PyDict>().map_err(|_| {
                value_error(format!(
                    "[{i}]: expected a dict {{\"dt\", \"q\", \"qd\", \"accel_bound\"?}}"
                ))
            })?;
            known_keys(d, &format!("[{i}]"), &["dt", "q", "qd", "accel_bound"])?;
            let dt = required(d, "dt", &format!("{prefix}dt"))?;
            let q = required(d, "q", &format!("{prefix}q"))?;
            let qd = required(d, "qd", &format!("{prefix}qd"))?;
            let a = d.get_item("accel_bound")?;
            parsed.push(plan_from(&self.inner.robot, &q, &qd, &dt, a.as_ref(), &prefix)?);
        }
        if parsed.is_empty() {
            return Ok(Vec::new());
        }
        verify_all(py, &self.inner, cfg, &parsed)
    }

    /// Benchmark helper (README, overhead of a Python call): `iters` verifications of one
    /// plan timed inside Rust, each as `verify` does it (verifier built, plan verified, default
    /// options); nanoseconds per call.
    fn _bench_verify(
        &self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
        qd: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
        iters: usize,
    ) -> PyResult<Vec<u64>> {
        let plan = plan_from(&self.inner.robot, q, qd, dt, None, "")?;
        let cfg = VerifierConfig::default();
        let scene = &self.inner;
        py.detach(|| {
            catch_unwind(AssertUnwindSafe(|| {
                (0..iters)
                    .map(|_| {
                        let t0 = Instant::now();
                        let safe = HeadPlanVerifier::new(scene.clone(), cfg).map(|v| v.verify(&plan).safe);
                        std::hint::black_box(safe).ok();
                        t0.elapsed().as_nanos() as u64
                    })
                    .collect()
            }))
        })
        .map_err(|p| panic_error("_bench_verify", p))
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene(robot={:?}, obstacles=<{} boxes>)",
            self.inner.robot.name,
            self.spec.obstacles.len()
        )
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let d = slf.get().to_dict(py)?;
        Ok((py.get_type::<Scene>().getattr("from_json")?, PyTuple::new(py, [d])?))
    }
}

/// The verdict on one plan, as `rail verify` prints it.
#[pyclass(frozen, module = "rail")]
pub struct Verdict {
    v: rail_robot::Verdict,
    elapsed_us: u64,
}

#[pymethods]
impl Verdict {
    /// Certified: collision-free and within limits for all time (see the README's claim).
    #[getter]
    fn safe(&self) -> bool {
        self.v.safe
    }
    #[getter]
    fn collision_free(&self) -> bool {
        self.v.collision_free
    }
    #[getter]
    fn limits_ok(&self) -> bool {
        self.v.limits_ok
    }
    /// `[{"step", "link", "obstacle"}]`: step i is the interval between knots i and i+1.
    #[getter]
    fn conflicts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let l = PyList::empty(py);
        for c in &self.v.conflicts {
            let d = PyDict::new(py);
            d.set_item("step", c.step)?;
            d.set_item("link", &c.link)?;
            d.set_item("obstacle", c.obstacle)?;
            l.append(d)?;
        }
        Ok(l)
    }
    /// `[{"step", "joint", "kind"}]`, kind `position`, `velocity` or `infeasible_knots`.
    #[getter]
    fn violations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let l = PyList::empty(py);
        for x in &self.v.violations {
            let d = PyDict::new(py);
            d.set_item("step", x.step)?;
            d.set_item("joint", x.joint)?;
            d.set_item("kind", x.kind.as_str())?;
            l.append(d)?;
        }
        Ok(l)
    }
    /// Time of the verification itself, microseconds.
    #[getter]
    fn elapsed_us(&self) -> u64 {
        self.elapsed_us
    }
    /// The JSON object `rail verify` prints for this plan.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("safe", self.v.safe)?;
        d.set_item("collision_free", self.v.collision_free)?;
        d.set_item("limits_ok", self.v.limits_ok)?;
        d.set_item("conflicts", self.conflicts(py)?)?;
        d.set_item("violations", self.violations(py)?)?;
        d.set_item("elapsed_us", self.elapsed_us)?;
        Ok(d)
    }
    fn __repr__(&self) -> String {
        format!(
            "Verdict(safe={}, collision_free={}, limits_ok={}, conflicts=<{}>, violations=<{}>, elapsed_us={})",
            py_bool(self.v.safe),
            py_bool(self.v.collision_free),
            py_bool(self.v.limits_ok),
            self.v.conflicts.len(),
            self.v.violations.len(),
            self.elapsed_us
        )
    }
}

fn py_bool(b: bool) -> &'static str {
    if b {
        "True"
    } else {
        "False"
    }
}

#[pymodule]
fn _rail(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Robot>()?;
    m.add_class::<Scene>()?;
    m.add_class::<Verdict>()?;
    m.add_class::<filter::ArmFilter>()?;
    m.add_class::<maze::MazeFilter>()?;
    Ok(())
}
