//! The exception classes and the mapping from [`dfc_core::Error`] to them.
//!
//! | dfc-core error | Python exception |
//! |---|---|
//! | `Io` (a file cannot be opened, read or written) | `OSError` built from the errno, so `FileNotFoundError`, `PermissionError`, ...; `.filename` is the path |
//! | `Format`, `UnknownFormat`, `UnknownOutputFormat` (the file's content or extension) | `OSError` |
//! | `InvalidInput` while reading a file (an empty cloud, NaN in the file) | `OSError` |
//! | `InvalidInput` otherwise (arrays, too few points after downsampling) | `ValueError` |
//! | `Config` (a value out of range, an unknown preset or key) | `ValueError` |
//! | `Model` (a shipped model not found, a file that is not a usable ONNX model) | `dfc.ModelError` |
//! | `Runtime` (the ONNX Runtime library not found, not loadable, or failing) | `dfc.OnnxRuntimeError` |
//! | anything else | `dfc.DfcError` |
//!
//! `ModelError` and `OnnxRuntimeError` are subclasses of `DfcError`.

use dfc_core::Error;
use pyo3::exceptions::{PyException, PyOSError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    dfc,
    DfcError,
    PyException,
    "A dfc failure that is neither bad input (ValueError) nor a file problem (OSError)."
);

pyo3::create_exception!(
    dfc,
    ModelError,
    DfcError,
    "A model that cannot be used: a shipped model not found, or a file that is not the network's ONNX model."
);

pyo3::create_exception!(
    dfc,
    OnnxRuntimeError,
    DfcError,
    "The ONNX Runtime library cannot be found or loaded, or fails during a run."
);

/// What the caller was doing, which decides where `InvalidInput` goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Context {
    /// Reading a file: every problem is a problem with the file.
    File,
    /// Working on arrays given by the caller.
    Data,
}

/// Converts a dfc-core error into the Python exception documented in the module docs.
pub fn to_py(err: Error, context: Context) -> PyErr {
    match err {
        Error::Io { path, error } => {
            let message = format!("cannot access the file ({error})");
            let filename = path.display().to_string();
            // OSError(errno, strerror, filename) picks the subclass (FileNotFoundError, ...). An
            // error made from a kind alone (a missing model file) has no errno: ENOENT (2, on
            // every platform) for "not found".
            let errno =
                error.raw_os_error().or_else(|| (error.kind() == std::io::ErrorKind::NotFound).then_some(2));
            match errno {
                Some(errno) => PyOSError::new_err((errno, message, filename)),
                None => PyOSError::new_err(format!("{message}: {filename}")),
            }
        }
        e @ (Error::Format { .. } | Error::UnknownFormat { .. } | Error::UnknownOutputFormat { .. }) => {
            PyOSError::new_err(e.to_string())
        }
        Error::InvalidInput(message) => match context {
            Context::File => PyOSError::new_err(message),
            Context::Data => PyValueError::new_err(message),
        },
        e @ Error::Config(_) => PyValueError::new_err(e.to_string()),
        e @ Error::Model { .. } => ModelError::new_err(e.to_string()),
        e @ Error::Runtime(_) => OnnxRuntimeError::new_err(e.to_string()),
        other => DfcError::new_err(other.to_string()),
    }
}
