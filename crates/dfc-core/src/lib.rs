//! # dfc-core
//!
//! Fast, robust global point-cloud registration: two scans of the same place in, the rigid
//! transform `target_from_source` that aligns them out, with no initial guess.
//!
//! The pipeline, in the order [`Registrar::register`] runs it:
//!
//! 1. [`io`]: read PLY / PCD / XYZ / NPY clouds.
//! 2. [`geometry::voxel_down`]: one point per occupied voxel.
//! 3. [`geometry::estimate_normals`]: PCA normals, oriented by a rigid-invariant rule.
//! 4. [`features::compute_fpfh`]: 33-bin FPFH descriptors (`Open3D`'s definition).
//! 5. [`matching::match_features`]: nearest neighbours in descriptor space -> correspondences.
//! 6. [`solver`]: a robust estimator on the correspondences: the second-order consistency solver
//!    (the default: seeds, local sets ranked by shared compatible correspondences, principal
//!    vectors, weighted SVD), its first-order form, the learned DFC path, or RANSAC; then
//!    [`solver::verify::verify`], which decides `verified`.
//! 7. [`refine::icp()`]: point-to-plane (or point-to-point) ICP from the solver's pose.
//! 8. [`metrics`]: rotation / translation errors and registration recall against ground truth.
//!
//! [`render`] draws a result as a picture (three orthographic views, before and after).
//! [`local`] is the other entry point: refining a pose you already have (ICP, generalized ICP)
//! and evaluating one (fitness, inlier RMSE, information matrix), as `Open3D` defines them.
//!
//! [`report`] is the output schema of the results (the CLI's `--json`, the Python `to_dict()`).
//!
//! # Examples
//! ```
//! use dfc_core::{Config, PointCloud, Preset, Registrar, geometry::Transform};
//!
//! // A synthetic "scan": points on three perpendicular wavy walls.
//! let mut pts = Vec::new();
//! for i in 0..40 {
//!     for j in 0..40 {
//!         let (a, b) = (i as f32 * 0.05, j as f32 * 0.05);
//!         let w = 0.05 * (5.0 * a).sin() * (4.0 * b).cos();
//!         pts.push([a, b, w]);
//!         pts.push([a, w, b]);
//!         pts.push([w, a, b]);
//!     }
//! }
//! let target = PointCloud::new(pts.clone());
//! let truth = Transform::from_axis_angle([0.2, 1.0, 0.1], 0.6, [0.3, -0.2, 0.1]);
//! let source = PointCloud::new(pts.iter().map(|p| truth.inverse().apply(*p)).collect());
//!
//! let mut config = Config::preset(Preset::Indoor);
//! config.preprocess.voxel_size_m = Some(0.05);
//! let result = Registrar::new(config).unwrap().register(&source, &target).unwrap();
//! assert!(result.verified);
//! let err = dfc_core::metrics::pose_error(&result.target_from_source, &truth);
//! assert!(err.rotation_deg < 2.0 && err.translation_m < 0.05);
//! ```

pub mod batch;
pub mod cloud;
pub mod config;
pub mod error;
pub mod features;
pub mod geometry;
pub mod io;
pub mod local;
pub mod matching;
pub mod metrics;
pub mod model;
pub mod multiway;
pub mod pipeline;
pub mod refine;
pub mod render;
pub mod report;
pub mod simd;
pub mod solver;

pub use cloud::{Correspondences, Point, PointCloud};
pub use config::{Config, Method, Preset};
pub use error::{Error, Result};
pub use geometry::Transform;
pub use pipeline::{Registrar, Registration};
