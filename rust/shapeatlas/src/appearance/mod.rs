//! Active appearance models (Cootes, Edwards & Taylor 2001): what runs over every pixel.
//!
//! The statistical models (shape, texture and combined PCA) and the search live in the Python
//! package; the piecewise-affine warp of an image onto a reference shape (the shape-free
//! patch) and its inverse (painting a patch onto a shape) are here.

pub mod piecewise_affine;

pub use piecewise_affine::PiecewiseAffine;
