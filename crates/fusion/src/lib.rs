//! # poco-fusion
//!
//! Fusion of the point-cloud feature `F_pc`, the pose-aware feature `F_pose` and the contact-aware
//! feature `F_contact` into one condition vector, behind the `Fusion` trait: contact-driven
//! attention (PoCoDP3 paper, Sec. III-B, eqs. 5–8) and concatenation baselines.
#![deny(missing_docs)]
