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

/// Parse a JSON file into `T`; errors carry the JSON path of the bad field.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, InputError> {
    let text = std::fs::read_to_string(path).map_err(|e| InputError::new(path, format!("cannot read: {e}")))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let p = e.path().to_string();
        let inner = e.into_inner();
        if p == "." || p == "?" {
            InputError::new(path, format!("invalid JSON: {inner}"))
        } else {
            InputError::new(path, format!("{p}: {inner}"))
        }
    })
}

/// One object or an array of objects (then `batch`), parsed straight into the typed schema
/// (the first non-blank byte says which); errors carry the JSON path of the bad field.
pub fn one_or_many<T: serde::de::DeserializeOwned>(path: &Path) -> Result<(Vec<T>, bool), InputError> {
    let text = std::fs::read_to_string(path).map_err(|e| InputError::new(path, format!("cannot read: {e}")))?;
    let batch = text.trim_start().starts_with('[');
    let de = &mut serde_json::Deserializer::from_str(&text);
    let items: Vec<T> = if batch {
        serde_path_to_error::deserialize(de)
    } else {
        serde_path_to_error::deserialize::<_, T>(de).map(|p| vec![p])
    }
    .map_err(|e| {
        let p = e.path().to_string();
        if p == "." || p == "?" || p.is_empty() {
            InputError::new(path, format!("invalid JSON: {}", e.inner()))
        } else {
            InputError::new(path, format!("{p}: {}", e.inner()))
        }
    })?;
    if items.is_empty() {
        return Err(InputError::new(path, "an empty array: give at least one"));
    }
    Ok((items, batch))
}
