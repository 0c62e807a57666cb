//! Python values in, Rust values out: NumPy float64 arrays (anything `numpy.asarray` takes),
//! shape-checked, every error a `ValueError` naming the field as the CLI names it.

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyString};
use rail_robot::RobotError;
use std::any::Any;

pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// `RobotError` as a Python exception: unreadable files are `OSError`
/// (`FileNotFoundError` when missing), everything else `ValueError`; the message is the
/// CLI's (`obstacles[0].half_extents[1]: must be >= 0`).
pub fn robot_error(e: RobotError) -> PyErr {
    match &e {
        RobotError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        RobotError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => value_error(e.to_string()),
    }
}

/// A Rust panic caught at the boundary, as a Python `RuntimeError`.
pub fn panic_error(what: &str, payload: Box<dyn Any + Send>) -> PyErr {
    let msg = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string());
    PyRuntimeError::new_err(format!(
        "internal error in {what} (a bug in rail, please report): {msg}"
    ))
}

fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        ),
    }
}

static ASARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
static FLOAT64: PyOnceLock<Py<PyAny>> = PyOnceLock::new();

/// `numpy.asarray(obj, dtype=float64)`: shape and values in row-major order.
pub fn array(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let py = obj.py();
    if obj.is_none() || obj.is_instance_of::<PyString>() || obj.is_instance_of::<PyDict>() {
        return Err(value_error(format!(
            "{field}: expected an array of numbers, got {}",
            obj.get_type().name()?
        )));
    }
    let asarray = ASARRAY.get_or_try_init(py, || -> PyResult<_> {
        Ok(py.import("numpy")?.getattr("asarray")?.unbind())
    })?;
    let f64_ = FLOAT64.get_or_try_init(py, || -> PyResult<_> {
        Ok(py.import("numpy")?.getattr("float64")?.unbind())
    })?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", f64_.bind(py))?;
    let arr = asarray
        .bind(py)
        .call((obj,), Some(&kwargs))
        .map_err(|e| value_error(format!("{field}: expected an array of numbers ({})", e.value(py))))?;
    let arr = arr
        .cast::<PyArrayDyn<f64>>()
        .map_err(|_| value_error(format!("{field}: expected an array of numbers")))?;
    let shape = arr.shape().to_vec();
    let ro = arr.try_readonly().map_err(|e| value_error(format!("{field}: {e}")))?;
    let data: Vec<f64> = ro.as_array().iter().copied().collect();
    Ok((shape, data))
}

/// A 1-D array; `len`: the length it must have.
pub fn vec1(obj: &Bound<'_, PyAny>, field: &str, len: Option<usize>) -> PyResult<Vec<f64>> {
    let (shape, data) = array(obj, field)?;
    match (shape.as_slice(), len) {
        ([n], Some(want)) if *n != want => Err(value_error(format!(
            "{field}: expected {want} values, got shape {}",
            shape_str(&shape)
        ))),
        ([_], _) => Ok(data),
        _ => Err(value_error(format!(
            "{field}: expected a 1-D array{}, got shape {}",
            len.map(|n| format!(" of {n} values")).unwrap_or_default(),
            shape_str(&shape)
        ))),
    }
}

/// A 2-D array as rows; `cols`: the row length it must have (checked here only when the
/// library does not check it itself).
pub fn mat2(obj: &Bound<'_, PyAny>, field: &str, cols: Option<usize>) -> PyResult<Vec<Vec<f64>>> {
    let (shape, data) = array(obj, field)?;
    match shape.as_slice() {
        [_, c] if cols.is_some_and(|want| want != *c) => Err(value_error(format!(
            "{field}: expected {} columns, got shape {}",
            cols.unwrap_or_default(),
            shape_str(&shape)
        ))),
        [_, 0] => Ok(vec![Vec::new(); shape[0]]),
        [_, c] => Ok(data.chunks(*c).map(|r| r.to_vec()).collect()),
        _ => Err(value_error(format!(
            "{field}: expected a 2-D array (rows, columns), got shape {}",
            shape_str(&shape)
        ))),
    }
}

/// Fixed-length vector (`center`, `half_extents`, `rotation`, `position`).
pub fn fixed<const N: usize>(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<[f64; N]> {
    let v = vec1(obj, field, Some(N))?;
    let mut out = [0.0; N];
    out.copy_from_slice(&v);
    Ok(out)
}

/// A finite float (`dt`).
pub fn float(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<f64> {
    if obj.is_instance_of::<PyString>() {
        return Err(value_error(format!("{field}: expected a number, got str")));
    }
    obj.extract::<f64>().map_err(|_| {
        value_error(format!(
            "{field}: expected a number, got {}",
            obj.get_type().name().map(|n| n.to_string()).unwrap_or_default()
        ))
    })
}

/// An integer option in `lo..=hi` (`partitions`, `refine`, `action_horizon`).
pub fn int_in(obj: &Bound<'_, PyAny>, field: &str, lo: i64, hi: i64) -> PyResult<usize> {
    let v: i64 = if obj.is_instance_of::<pyo3::types::PyBool>() {
        return Err(value_error(format!("{field}: expected an integer, got bool")));
    } else {
        obj.extract::<i64>()
            .map_err(|_| value_error(format!("{field}: expected an integer in {lo}..={hi}")))?
    };
    if !(lo..=hi).contains(&v) {
        return Err(value_error(format!("{field}: must be in {lo}..={hi}, got {v}")));
    }
    Ok(v as usize)
}

/// Keys of `d` must be among `allowed`: an unknown one is named, as serde's
/// `deny_unknown_fields` does for the CLI.
pub fn known_keys(d: &Bound<'_, PyDict>, prefix: &str, allowed: &[&str]) -> PyResult<()> {
    for k in d.keys() {
        let name: String = k
            .extract()
            .map_err(|_| value_error(format!("{prefix}: keys must be strings")))?;
        if !allowed.contains(&name.as_str()) {
            return Err(value_error(format!(
                "{prefix}{}{name}: unknown field, expected one of {}",
                if prefix.is_empty() { "" } else { "." },
                allowed.join(", ")
            )));
        }
    }
    Ok(())
}

/// `d[key]`, or an error naming the missing field.
pub fn required<'py>(d: &Bound<'py, PyDict>, key: &str, field: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?
        .ok_or_else(|| value_error(format!("{field}: missing field")))
}

/// `field[j]: must be a finite number` for the first non-finite entry.
pub fn finite(v: &[f64], field: &str) -> PyResult<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(j) => Err(value_error(format!("{field}[{j}]: must be a finite number"))),
        None => Ok(()),
    }
}

/// What one filtered re-plan returns to Python: the actions, the filter's record of it,
/// the time it took and whether the filter was (re)started from this state first.
pub struct Step<A> {
    pub actions: Vec<A>,
    pub record: rail_filter::ReplanRecord,
    pub elapsed_us: u64,
    pub reset: bool,
}

/// Why a filtered re-plan did not happen.
pub enum StepError {
    /// No certified backup plan at the state the filter was to start from.
    NoBackup(rail_filter::FilterError),
    /// A panic inside rail (a bug), as its payload.
    Panic(Box<dyn Any + Send>),
}

impl StepError {
    /// `ValueError` naming the state for a missing backup, `RuntimeError` for a bug.
    pub fn into_py(self, what: &str) -> PyErr {
        match self {
            StepError::NoBackup(e) => value_error(format!("state: {e}")),
            StepError::Panic(p) => panic_error(what, p),
        }
    }
}

/// A filter started at `s` from `model`, panics caught (the GIL released by the caller).
pub fn start_filter<M: rail_filter::SafetyModel>(
    model: M,
    action_horizon: usize,
    s: &M::State,
) -> Result<rail_filter::RailFilter<M>, StepError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        rail_filter::RailFilter::new(model, action_horizon, s)
    }))
    .map_err(StepError::Panic)?
    .map_err(StepError::NoBackup)
}

/// One re-plan of the filter in `slot` (the Python object's state), with the GIL released by
/// the caller: an empty slot (first call, or after an error) gets a filter started at `s`
/// from `fresh` (model, action horizon); a panic empties the slot and comes back as its
/// payload; no certified backup at `s` leaves the slot empty.
pub fn filter_step<M: rail_filter::SafetyModel>(
    slot: &mut Option<rail_filter::RailFilter<M>>,
    fresh: Option<(M, usize)>,
    s: &M::State,
    plan: &[M::Action],
) -> Result<Step<M::Action>, StepError> {
    let reset = slot.is_none();
    if reset {
        let (model, ta) = fresh.expect("a fresh model is given whenever the slot is empty");
        *slot = Some(start_filter(model, ta, s)?);
    }
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let f = slot.as_mut().expect("the slot was filled above");
        let t0 = std::time::Instant::now();
        let actions = f.filter(s, plan);
        let elapsed_us = t0.elapsed().as_micros() as u64;
        let record = f.last_record().cloned().expect("filter records every re-plan");
        Step {
            actions,
            record,
            elapsed_us,
            reset,
        }
    }));
    if r.is_err() {
        *slot = None;
    }
    r.map_err(StepError::Panic)
}

/// The `info` dict of a re-plan: `intervened`, `reason`, `refusal` (why the head was
/// refused: `{"kind", "step", "detail"}` or None), `backup_left`, `replan`, `reset`,
/// `elapsed_us`.
pub fn step_info<'py, A>(py: Python<'py>, step: &Step<A>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    let info = pyo3::types::PyDict::new(py);
    let rec = &step.record;
    info.set_item("intervened", rec.intervened.is_some())?;
    info.set_item("reason", rec.intervened.map(|i| i.as_str()))?;
    match &rec.refusal {
        Some(r) => {
            let d = pyo3::types::PyDict::new(py);
            d.set_item("kind", r.kind.as_str())?;
            d.set_item("step", r.step)?;
            d.set_item("detail", &r.detail)?;
            info.set_item("refusal", d)?;
        }
        None => info.set_item("refusal", py.None())?,
    }
    info.set_item("backup_left", rec.backup_left)?;
    info.set_item("replan", rec.replan)?;
    info.set_item("reset", step.reset)?;
    info.set_item("elapsed_us", step.elapsed_us)?;
    Ok(info)
}
