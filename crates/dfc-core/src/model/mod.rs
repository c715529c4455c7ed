//! The DFC network through ONNX Runtime: finding the runtime library and the shipped models,
//! loading a model, running it.
//!
//! dfc does not bundle ONNX Runtime; it loads the shared library at run time (`ort` with
//! `load-dynamic`), found by [`discovery::find_onnxruntime`]. Nothing is downloaded at build or
//! run time.

pub mod discovery;
pub mod graph;
pub mod onnx;
pub mod registry;

pub use discovery::find_onnxruntime;
pub use onnx::{ModelOutput, OnnxModel};
pub use registry::{Network, dfc_available, find_model};
