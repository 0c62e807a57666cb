//! Reading user files: every failure names the file and the field, and maps to exit code 2.

use serde::de::DeserializeOwned;
use std::fmt;
use std::path::{Path, PathBuf};

#[derive(Debug)]
pub struct InputError {
    pub path: PathBuf,
    pub msg: String,
}

impl InputError {
    pub fn new(path: &Path, msg: impl Into<String>) -> Self {
        InputError {
            path: path.to_path_buf(),
            msg: msg.into(),
        }
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.msg)
    }
}

impl std::error::Error for InputError {}

/// Parse `text` into `T`; errors carry the JSON path of the bad field. The path is tracked
/// only when the plain parse fails (a second, tracked parse then names the field): tracking
/// every value cost a fifth of the parse of a batch of plans.
fn parse_tracked<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, InputError> {
    if let Ok(v) = serde_json::from_str::<T>(text) {
        return Ok(v);
    }
    let mut de = serde_json::Deserializer::from_str(text);
    match serde_path_to_error::deserialize::<_, T>(&mut de) {
        // The plain parse failed after the value: characters after it.
        Ok(v) => match de.end() {
            Ok(()) => Ok(v),
            Err(e) => Err(InputError::new(path, format!("invalid JSON: {e}"))),
        },
        Err(e) => {
            let p = e.path().to_string();
            if p == "." || p == "?" || p.is_empty() {
                Err(InputError::new(path, format!("invalid JSON: {}", e.inner())))
            } else {
                Err(InputError::new(path, format!("{p}: {}", e.inner())))
            }
        }
    }
}

/// Parse a JSON file into `T`; errors carry the JSON path of the bad field.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, InputError> {
    let text = std::fs::read_to_string(path).map_err(|e| InputError::new(path, format!("cannot read: {e}")))?;
    parse_tracked(path, &text)
}

/// One object or an array of objects (then `batch`), parsed straight into the typed schema
/// (the first non-blank byte says which); errors carry the JSON path of the bad field.
pub fn one_or_many<T: serde::de::DeserializeOwned>(path: &Path) -> Result<(Vec<T>, bool), InputError> {
    let text = std::fs::read_to_string(path).map_err(|e| InputError::new(path, format!("cannot read: {e}")))?;
    let batch = text.trim_start().starts_with('[');
    let items: Vec<T> = if batch {
        parse_tracked(path, &text)?
    } else {
        vec![parse_tracked::<T>(path, &text)?]
    };
    if items.is_empty() {
        return Err(InputError::new(path, "an empty array: give at least one"));
    }
    Ok((items, batch))
}
