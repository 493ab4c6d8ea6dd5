//! Options of [`super::fit`].

use super::PosePrior;
use crate::error::{Error, Result};

/// Which pose the fit estimates with the shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pose {
    /// Rotation, translation and an isotropic scale.
    Similarity,
    /// Rotation and translation.
    Rigid,
    /// The initial pose is kept.
    Fixed,
}

/// Robust weighting of the matches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Robust {
    /// Every match counts fully (within `max_distance`).
    None,
    /// Keep this fraction of the matches of each direction, the closest, in `(0, 1]`.
    Trimmed(f64),
    /// Huber weights `min(1, δ / r)` with threshold `δ` (world units).
    Huber(f64),
}

/// Options of [`super::fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Use the first `n_modes` modes (`None`: all).
    pub n_modes: Option<usize>,
    /// Pose estimated with the shape.
    pub pose: Pose,
    /// A Gaussian prior on the pose about the initial one (`None`: the data alone set it;
    /// ignored for [`Pose::Fixed`]). With a prior the first iterations do not take the
    /// pose in closed form: the start is trusted.
    pub pose_prior: Option<PosePrior>,
    /// Observation noise variance `σ²` (squared world units) of the MAP update: larger
    /// values keep the shape closer to the mean.
    pub regularization: f64,
    /// Robust weighting of the matches.
    pub robust: Robust,
    /// Ignore matches farther than this (world units).
    pub max_distance: f64,
    /// Match the target's points to the model surface too (symmetric distance). Always on
    /// for a point target (it is the only direction there).
    pub symmetric: bool,
    /// Weight of each landmark pair, relative to one surface match.
    pub landmark_weight: f64,
    /// Use at most this many target points for the target → model matches (a spread-out
    /// subsample of a larger target).
    pub max_target_points: usize,
    /// Maximum number of iterations.
    pub max_iterations: usize,
    /// Stop when the objective changes by less than this fraction (the matches keep
    /// switching near the optimum, so the objective settles to ~1e-4 relative, not lower).
    pub tolerance: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            n_modes: None,
            pose: Pose::Similarity,
            pose_prior: None,
            regularization: 1.0,
            robust: Robust::None,
            max_distance: f64::INFINITY,
            symmetric: true,
            landmark_weight: 10.0,
            max_target_points: 5_000,
            max_iterations: 50,
            tolerance: 1e-3,
        }
    }
}

impl FitOptions {
    /// The options' domains.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the first option out of its domain.
    pub fn check(&self) -> Result<()> {
        let bad = |name: &'static str, expected: &str, got: String| Error::InvalidArgument {
            name,
            expected: expected.into(),
            got,
        };
        if self.n_modes == Some(0) {
            return Err(bad("n_modes", "a positive integer", "0".into()));
        }
        if !(self.regularization > 0.0 && self.regularization.is_finite()) {
            return Err(bad(
                "regularization",
                "a positive finite noise variance",
                format!("{}", self.regularization),
            ));
        }
        if let Some(p) = &self.pose_prior {
            p.check()?;
        }
        match self.robust {
            Robust::Trimmed(f) if !(f > 0.0 && f <= 1.0) => {
                return Err(bad("trim", "a fraction in (0, 1]", format!("{f}")));
            }
            Robust::Huber(d) if !(d > 0.0 && d.is_finite()) => {
                return Err(bad("huber", "a positive finite threshold", format!("{d}")));
            }
            _ => {}
        }
        if !(self.max_distance > 0.0) {
            return Err(bad(
                "max_distance",
                "a positive distance (or infinity)",
                format!("{}", self.max_distance),
            ));
        }
        if !(self.landmark_weight >= 0.0 && self.landmark_weight.is_finite()) {
            return Err(bad(
                "landmark_weight",
                "a finite non-negative weight",
                format!("{}", self.landmark_weight),
            ));
        }
        if self.max_target_points < 4 {
            return Err(bad(
                "max_target_points",
                "at least 4",
                self.max_target_points.to_string(),
            ));
        }
        if self.max_iterations == 0 {
            return Err(bad("max_iter", "a positive integer", "0".into()));
        }
        if !(self.tolerance >= 0.0 && self.tolerance.is_finite()) {
            return Err(bad(
                "tolerance",
                "a finite non-negative fraction",
                format!("{}", self.tolerance),
            ));
        }
        Ok(())
    }
}
