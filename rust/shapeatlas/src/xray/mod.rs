//! X-ray engines: calibrated views (`view.rs`), projected silhouettes with 2D–3D
//! correspondence (`silhouette.rs`), triangle-mask rasterization (`mask.rs`), digitally
//! reconstructed radiographs of a volume (`drr.rs`) and of a solid bounded by a mesh
//! (`mesh_drr.rs`), image similarity measures (`similarity.rs`), contour extraction
//! (`contour_extraction.rs`), the edge agreement of primitives' limbs (`limb_agreement.rs`),
//! the limb lines of tubes (`tube_limbs.rs`) and which points lie inside tubes
//! (`inside_tubes.rs`), triangulation (`triangulate.rs`), the shift of a projected mask onto
//! the bone (`centre_search.rs`) and contour-based 2D/3D reconstruction (`reconstruct.rs`).

mod centre_search;
mod contour_extraction;
mod drr;
mod inside_tubes;
mod limb_agreement;
mod mask;
mod mesh_drr;
mod reconstruct;
mod silhouette;
mod similarity;
mod triangulate;
mod tube_limbs;
mod view;

pub use centre_search::{best_mask_shift, move_to_pixels};
pub use contour_extraction::{
    extract_contour, extract_contour_oriented, ExtractOptions, ExtractedContour, ImageGradient,
    Polarity,
};
pub use drr::{drr, Attenuation, DrrMethod, DrrOptions, MU_WATER};
pub use inside_tubes::inside_tubes;
pub use limb_agreement::{limb_agreement, GradientField, LimbScores};
pub use mask::project_mask;
pub use mesh_drr::mesh_drr;
pub use reconstruct::{reconstruct_from_contours, ReconstructOptions, XrayFit, XrayImage};
pub use silhouette::{silhouette, silhouette_packed, Contour, PackedSilhouette};
pub use similarity::{gradient_correlation, mutual_information, normalized_cross_correlation};
pub use triangulate::triangulate;
pub use tube_limbs::{tube_limbs, TubeLimbs};
pub use view::{Orientation, View};
