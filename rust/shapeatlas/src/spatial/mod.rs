//! Spatial indexes and point sampling, one file each:
//!
//! - `grid.rs`: a uniform grid for fixed-radius neighbour queries (compact kernels);
//! - `kdtree.rs`: a static k-d tree for nearest-neighbour queries in 3D;
//! - `normals.rs`: normals of a point cloud;
//! - `sampling.rs`: farthest-point sampling.

mod grid;
mod kdtree;
mod normals;
mod sampling;

pub(crate) use grid::UniformGrid;
pub use kdtree::KdTree;
pub use normals::estimate_normals;
pub use sampling::farthest_point_sampling;
