//! Estimation: from identified markers to the link's bending curve, tip and contact.
//!
//! The paper's methods (the empirical bending rule, its three networks trained as MATLAB's
//! `trainlm` trains them, its contact rule) and inflink's own estimators, all on the
//! [`crate::vision::EyeMarkers`] of each eye. Conventions are the link frame's
//! (shared/design.md section 5): metres, radians, deflection `(x, y)` at each ring's station.

pub mod contact;
pub mod curve;
pub mod dataset;
pub mod eval;
pub mod lm;
pub mod mlp;
pub mod model;
pub mod paper;
pub mod whole;

pub use lm::{
    Samples, Stop, TrainParams, TrainReport, divide_rand, nguyen_widrow, train, train_best,
};
pub use mlp::{MinMax, Mlp};
