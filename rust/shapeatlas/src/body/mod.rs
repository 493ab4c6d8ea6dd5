//! Bodies seen by depth cameras (seed 001): a pinhole depth camera that renders a mesh.
//!
//! The skeleton, skinning and template fitting of issue 12 are to come; this module holds
//! what they build on.

pub mod depth_camera;

pub use depth_camera::{render_depth, DepthCamera, DepthImage};
