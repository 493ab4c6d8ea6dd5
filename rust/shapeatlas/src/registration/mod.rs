//! Surface registration: rigid / similarity ICP (`icp.rs`) and non-rigid ICP with per-vertex
//! affine transforms (`nonrigid.rs`, Allen et al. 2003's energy solved the optimal-step way of
//! Amberg et al. 2007).

mod icp;
mod nonrigid;

pub use icp::{icp, IcpOptions, IcpResult, IcpTarget};
pub use nonrigid::{
    nonrigid_icp, nonrigid_icp_to, NonrigidOptions, NonrigidProgress, NonrigidResult,
    NonrigidTarget, StiffnessStep,
};
