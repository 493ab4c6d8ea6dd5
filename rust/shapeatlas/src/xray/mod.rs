//! X-ray engines: calibrated views (`view.rs`), projected silhouettes with 2D–3D
//! correspondence (`silhouette.rs`), triangle-mask rasterization (`mask.rs`), digitally
//! reconstructed radiographs (`drr.rs`) and image similarity measures (`similarity.rs`).

mod drr;
mod mask;
mod silhouette;
mod similarity;
mod view;

pub use drr::{drr, Attenuation, DrrMethod, DrrOptions, MU_WATER};
pub use mask::project_mask;
pub use silhouette::{silhouette, Contour};
pub use similarity::{gradient_correlation, mutual_information, normalized_cross_correlation};
pub use view::View;
