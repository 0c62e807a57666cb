//! Errors of this crate.

/// Why a maze layout was rejected. Lines and columns are 1-based and refer to the text as
/// given (blank lines and indentation included), so they can be located in an editor.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EnvError {
    #[error("maze layout is empty")]
    Empty,
    #[error("line {line}, column {column}: unexpected character {found:?} (expected '#', 'O' or 'G')")]
    BadChar { line: usize, column: usize, found: char },
    #[error("line {line}: row has {found} cells, expected {expected} like the first row")]
    Ragged { line: usize, expected: usize, found: usize },
    #[error("line {line}, column {column}: border cell must be a wall '#' (the maze must be closed)")]
    OpenBorder { line: usize, column: usize },
    #[error("line {line}, column {column}: second goal cell 'G' (at most one is allowed)")]
    MultipleGoals { line: usize, column: usize },
    #[error("maze layout has no free cell ('O' or 'G')")]
    NoFreeCell,
}
