//! The library's error type.
//!
//! An [`Error`] is for input that cannot be used (a file that cannot be read, a cloud with no
//! points, a malformed header). A registration that did not find a reliable transform is *not* an
//! error: it is a [`crate::Registration`] with `verified = false`.

use std::path::PathBuf;

/// Everything that can go wrong in dfc-core.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The operating system refused to open, read or write a file.
    #[error("cannot access the file ({error}): {}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// What the operating system said (kept out of the error chain: the message has it).
        error: std::io::Error,
    },
    /// A file could be read but its content is not a valid point cloud in its format.
    #[error("{message}: {}", path.display())]
    Format {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong, in words (for example "PLY header ends before `end_header`").
        message: String,
    },
    /// The file's extension (and content) matches no supported format.
    #[error(
        "unknown point-cloud format (supported: .ply, .pcd, .xyz, .txt, .npy, .bin (KITTI), .las, .laz): {}",
        path.display()
    )]
    UnknownFormat {
        /// The file concerned.
        path: PathBuf,
    },
    /// A cloud is to be written to a file whose extension names no format dfc writes.
    #[error(
        "cannot write a point cloud as {} (written: .ply, .pcd): {}",
        if extension.is_empty() { "a file without an extension".to_owned() } else { format!("`.{extension}`") },
        path.display()
    )]
    UnknownOutputFormat {
        /// The file concerned.
        path: PathBuf,
        /// Its extension, lower case (empty if it has none).
        extension: String,
    },
    /// Input data that no stage can work with (empty cloud, NaN coordinates, too few points).
    #[error("{0}")]
    InvalidInput(String),
    /// A configuration value out of its allowed range, or a config file that does not parse.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A model that cannot be used: a shipped model found nowhere, a file that is not an ONNX
    /// model, or a model whose inputs or outputs are not the network's interface. (A model file
    /// the operating system cannot open is an [`Error::Io`].)
    #[error("{message}: {}", path.display())]
    Model {
        /// The model file (for a shipped model, its file name).
        path: PathBuf,
        /// What is wrong, in words (for example "cannot use the ONNX model (no output named
        /// `features`)").
        message: String,
    },
    /// The ONNX Runtime library cannot be found or loaded, or fails inside a run for a reason
    /// that is not the model's.
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
}

impl Error {
    /// Builds an [`Error::Format`] for `path`.
    pub fn format(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Format { path: path.into(), message: message.into() }
    }

    /// Builds an [`Error::Model`] for the model file `path`.
    pub fn model(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Model { path: path.into(), message: message.into() }
    }

    /// Builds an [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io { path: path.into(), error: source }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
