//! What every checkpoint load checks before a policy is built from it: the directory and its
//! `config.json` exist and parse (each failure named as such), the weights match the config in
//! a message short enough to read, and every weight is finite.

use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::Tensor;
use burn::store::ApplyResult;
use serde::de::DeserializeOwned;

use crate::error::PolicyError;

/// Problems listed by name in a mismatch message; the rest are counted.
const LISTED: usize = 3;

/// Reads and parses `dir/file`: a missing directory or file is [`PolicyError::NotFound`], a
/// file that does not parse names itself.
pub(crate) fn read_json<T: DeserializeOwned>(dir: &Path, file: &str) -> Result<T, PolicyError> {
    if !dir.is_dir() {
        return Err(PolicyError::NotFound(format!("checkpoint directory {}", dir.display())));
    }
    let path = dir.join(file);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(PolicyError::NotFound(path.display().to_string()))
        }
        Err(e) => return Err(PolicyError::Checkpoint(format!("{}: {e}", path.display()))),
    };
    serde_json::from_str(&text).map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", path.display())))
}

/// A one-line summary of how loaded tensors differ from the module (`None` when they match):
/// the first few problems by name, the others counted, so that a changed `down_dims` reads as
/// one line rather than every tensor of the network.
pub(crate) fn mismatch_summary(result: &ApplyResult) -> Option<String> {
    use burn::store::ApplyError;
    let mut problems: Vec<String> = result
        .errors
        .iter()
        .map(|e| match e {
            ApplyError::ShapeMismatch { path, expected, found } => {
                format!(
                    "{path} has shape {:?}, the config implies {:?}",
                    found.as_slice(),
                    expected.as_slice()
                )
            }
            ApplyError::DTypeMismatch { path, expected, found } => {
                format!("{path} has dtype {found:?}, expected {expected:?}")
            }
            other => other.to_string(),
        })
        .collect();
    let (shape, missing, unused) = (problems.len(), result.missing.len(), result.unused.len());
    problems.extend(result.missing.iter().map(|(p, _)| format!("missing tensor {p}")));
    problems.extend(result.unused.iter().map(|p| format!("unexpected tensor {p}")));
    if problems.is_empty() {
        return None;
    }
    let more = problems.len().saturating_sub(LISTED);
    problems.truncate(LISTED);
    Some(format!(
        "does not match config.json ({shape} tensors of another shape, {missing} missing, {unused} unexpected): {}{}",
        problems.join("; "),
        if more > 0 {
            format!("; and {more} more")
        } else {
            String::new()
        }
    ))
}

/// Finds the first parameter with a NaN or infinite value, by module path.
#[derive(Default)]
struct NonFinite {
    path: Vec<String>,
    found: Option<String>,
}

impl ModuleVisitor for NonFinite {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if self.found.is_some() {
            return;
        }
        let data = param.val().into_data();
        let finite = match data.as_slice::<f32>() {
            Ok(v) => v.iter().all(|x| x.is_finite()),
            Err(_) => data.iter::<f64>().all(f64::is_finite),
        };
        if !finite {
            self.found = Some(if self.path.is_empty() {
                "a parameter".into()
            } else {
                self.path.join(".")
            });
        }
    }
}

/// The module path of the first parameter holding NaN or infinity, if any.
pub(crate) fn first_non_finite<M: Module>(module: &M) -> Option<String> {
    let mut v = NonFinite::default();
    module.visit(&mut v);
    v.found
}

/// [`PolicyError::Diverged`] when `loss` is not finite (`step` is 1-based).
pub(crate) fn check_loss(step: usize, loss: f32) -> Result<(), PolicyError> {
    if loss.is_finite() {
        Ok(())
    } else {
        Err(PolicyError::Diverged {
            step,
            detail: format!("loss {loss}"),
        })
    }
}

/// [`PolicyError::Diverged`] when a weight of `module` is not finite: checked before every save,
/// so a checkpoint on disk always holds the last good weights.
pub(crate) fn check_weights<M: Module>(step: usize, module: &M) -> Result<(), PolicyError> {
    match first_non_finite(module) {
        None => Ok(()),
        Some(p) => Err(PolicyError::Diverged {
            step,
            detail: format!("weight tensor {p} holds NaN or infinite values"),
        }),
    }
}

/// Writes `path` whole or not at all: `write` fills a temporary sibling, which is then renamed
/// over `path` (a full disk or a kill leaves the previous file, never a truncated one).
pub(crate) fn write_then_rename(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), PolicyError>,
) -> Result<(), PolicyError> {
    // The extension is kept: the stores add theirs to a path that lacks it.
    let stem = path
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{stem}.tmp-{}{ext}", std::process::id()));
    let result = write(&tmp).and_then(|()| Ok(std::fs::rename(&tmp, path)?));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
