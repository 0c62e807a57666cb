use std::path::PathBuf;

/// Errors of model building and input validation. Every message names the offending field.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// A field of a scene, plan or model is malformed.
    #[error("{field}: {msg}")]
    Invalid { field: String, msg: String },
    #[error("cannot read URDF {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("URDF {path}: {msg}")]
    Urdf { path: PathBuf, msg: String },
}

impl RobotError {
    pub fn invalid(field: impl Into<String>, msg: impl Into<String>) -> Self {
        RobotError::Invalid {
            field: field.into(),
            msg: msg.into(),
        }
    }
}
