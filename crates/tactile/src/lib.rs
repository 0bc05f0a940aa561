//! # poco-tactile
//!
//! Visuotactile fingertip observations and what PoCoDP3 makes of them (paper Sec. III-A, eqs. 1–4):
//! the SSIM contact gate, rotation maps (the quaternion log map of eq. 3), the contact-aware marker
//! encoder, the in-hand pose estimator and the dual-branch tactile encoder behind the
//! `TactileEncoder` trait.
#![deny(missing_docs)]

mod frame;

pub use frame::{Finger, MarkerField, SensorSpec, TactileFrame, TactileImage, TactileReading};
