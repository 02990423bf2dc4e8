//! The one error type of the renderer library. Every variant that comes from user input names
//! the file and, where there is one, the field and what was expected.

use std::path::{Path, PathBuf};

/// Result with the renderer's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the renderer, with enough context to fix the input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The operating-system error. Shown in the message and not also chained as its
        /// source, so that `{:#}` does not print it twice.
        error: std::io::Error,
    },
    /// A field of an input file is missing or has a bad value.
    #[error("{}: {location}: {message}", path.display())]
    Field {
        /// The file involved (`<built-in>` for embedded data).
        path: PathBuf,
        /// Where in the file: a field name, possibly prefixed by a camera or object.
        location: String,
        /// What was expected and what was found.
        message: String,
    },
    /// A file could not be parsed at all (bad JSON, TOML, OBJ, glTF, image, ...).
    #[error("{}: {message}", path.display())]
    Parse {
        /// The file involved.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A command-line or API argument is invalid.
    #[error("{0}")]
    Invalid(String),
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            error: source,
        }
    }

    /// A bad field in `path` at `location`.
    pub fn field(
        path: impl AsRef<Path>,
        location: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Field {
            path: path.as_ref().to_path_buf(),
            location: location.into(),
            message: message.into(),
        }
    }

    /// A file of `path` that could not be parsed.
    pub fn parse(path: impl AsRef<Path>, message: impl std::fmt::Display) -> Self {
        Error::Parse {
            path: path.as_ref().to_path_buf(),
            message: message.to_string(),
        }
    }
}
