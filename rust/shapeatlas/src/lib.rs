//! # shapeatlas
//!
//! The numeric core of shapeatlas: statistical shape atlases and deformable registration of
//! anatomy, in pure Rust (no Python dependency).
//!
//! - [`appearance`]: piecewise-affine warps of images between triangulated shapes (AAMs),
//! - [`density`]: voxels of tetrahedral meshes and Bernstein polynomial densities over them,
//! - [`pca`]: PCA statistical shape models (thin SVD or the Gram eigenproblem),
//! - [`procrustes`]: similarity / rigid fits and generalized Procrustes analysis,
//! - [`rbf`]: radial-basis-function warps (thin-plate splines, scipy's kernels, compactly
//!   supported Wendland functions with a sparse solver, least squares on a subset of centres),
//! - [`mesh`]: triangle meshes with a BVH (closest points, rays, exact inside tests, winding
//!   numbers, signed distance, normals, topology, Loop subdivision),
//! - [`volume`]: image grids in world space, voxel values read in place (`f32`/`f64`, C or
//!   Fortran order), trilinear sampling, exact voxelization,
//! - [`registration`]: rigid / similarity ICP and optimal-step non-rigid ICP,
//! - [`fitting`]: a shape model fitted to a surface or to points on part of it (pose and
//!   coefficients alternating with closest points, MAP updates under the model's prior),
//! - [`xray`]: calibrated views, projected silhouettes, triangle masks, DRRs, image similarity,
//! - [`spatial`]: k-d tree, uniform grid and farthest-point sampling,
//! - [`random`]: a small seedable generator (reproducible sampling on every platform),
//! - [`error`]: the typed [`Error`] of every fallible function (messages name the argument).
//!
//! Matrices are [`faer`] matrices; point sets are `(n, D)` matrices (one point per row). A
//! row-major buffer, as numpy stores a C-contiguous array, is viewed without copying with
//! [`faer::MatRef::from_row_major_slice`].
//!
//! ```
//! use faer::MatRef;
//! use shapeatlas::rbf::{Rbf, RbfOptions};
//!
//! // four corners of a square pushed outwards at one corner
//! let src = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
//! let dst = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.2, 1.3];
//! let tps = Rbf::fit(
//!     MatRef::from_row_major_slice(&src, 4, 2),
//!     MatRef::from_row_major_slice(&dst, 4, 2),
//!     &RbfOptions::default(),
//! )
//! .unwrap();
//! let y = tps.evaluate(MatRef::from_row_major_slice(&[1.0, 1.0], 1, 2)).unwrap();
//! assert!((y[(0, 0)] - 1.2).abs() < 1e-9 && (y[(0, 1)] - 1.3).abs() < 1e-9);
//! ```

#![warn(missing_docs)]
// Numeric kernels index several arrays in lockstep; explicit index loops read best there.
#![allow(clippy::needless_range_loop)]
// `!(x > 0.0)` is the NaN-safe way to reject a value; keep it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod appearance;
pub mod body;
pub mod density;
pub mod error;
pub mod fitting;
pub mod mesh;
pub mod pca;
pub mod procrustes;
pub mod random;
pub mod rbf;
pub mod registration;
pub(crate) mod simd;
pub(crate) mod sparse_llt;
pub mod spatial;
pub(crate) mod vec3;
pub mod volume;
pub mod xray;

pub use error::{Error, Result};
pub use mesh::TriMesh;
pub use pca::{PcaMethod, PcaModel, PcaOptions};
pub use procrustes::{fit_similarity, generalized_procrustes, GpaOptions, GpaResult, Similarity};
pub use rbf::{Centers, Kernel, Rbf, RbfOptions};
pub use volume::Grid;

/// Re-export of the linear algebra crate used in the public API.
pub use faer;
/// Re-export of the small-matrix crate used in the public API.
pub use nalgebra;

/// The code blocks of the repository README, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;
