//! Densities on tetrahedral meshes (Yao 2002, Sadowsky 2008): which voxels of a grid lie in
//! which tetrahedron, and the Bernstein polynomial basis over a tetrahedron's barycentric
//! coordinates — what a shape + density atlas evaluates at every voxel.

pub mod bernstein;
pub mod tetrahedra;

pub use bernstein::{bernstein_basis, multi_indices};
pub use tetrahedra::{rasterize_tetrahedra, TetRaster};
