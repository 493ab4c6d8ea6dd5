//! Bodies seen by depth cameras (seed 001): a pinhole depth camera that renders a mesh, the
//! surface of a depth image, and linear blend skinning (the weights and the blend) for the
//! skeleton-driven initialization of template fitting and for posing.
//!
//! The skeleton's definition and kinematics (a few joints) live in the Python package; what
//! runs over every vertex or pixel is here.

pub mod depth_camera;
pub mod depth_mesh;
pub mod skinning;

pub use depth_camera::{render_depth, DepthCamera, DepthImage};
pub use depth_mesh::depth_mesh;
pub use skinning::{blend, skinning_weights, Bone};
