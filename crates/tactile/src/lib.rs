//! # poco-tactile
//!
//! Visuotactile fingertip observations and what PoCoDP3 makes of them (paper Sec. III-A,
//! eqs. 1–4; docs/methods.md §4):
//!
//! - the observation types ([`TactileFrame`]: per finger a [`TactileImage`] `[3, h, w]` and a
//!   [`MarkerField`] of reference and current marker positions);
//! - [`Ssim`], Wang et al.'s structural similarity on BT.601 grey, and the contact gate
//!   [`ContactGate`] of eq. 4 (`c = contact_left ∧ contact_right`, a finger in contact when its
//!   SSIM against the no-contact reference falls below a calibrated threshold);
//! - rotation maps: the quaternion log map of eq. 3 ([`quat_log`], half angle), rotation
//!   vectors, the continuous 6-D rotation representation, the 6-D pose vector
//!   `[t; log q]`, and swing–twist removal of unobservable rotations;
//! - the contact-aware branch ([`ContactBranch`]: markers → `F_contact`), the in-hand pose
//!   estimator ([`PoseEstimator`], eqs. 1–2, trained by [`PoseTrainer`], evaluated in mm and
//!   degrees by [`evaluate_pose`], saved as its own checkpoint), the pose-aware MLP
//!   ([`PoseBranch`]: `[T̂; c]` → `F_pose`), and the [`TactileEncoder`] trait with the
//!   dual-branch encoder, the "w/o PoseEst" ablation, contact only and none;
//! - the frozen pose front end [`PoseFrontEnd`] (estimator + contact gate, saved and loaded
//!   together), which turns tactile images into the dual-branch encoder's `[T̂; c]` for the
//!   data set's cache and for inference alike;
//! - the `[tactile]` config section [`TactileConfig`], which names an encoder in the registry
//!   [`tactile_encoders`] (extended from outside with [`register_tactile_encoder`]) and derives
//!   what it reads from its [`TactileCapabilities`].
//!
//! ```
//! use nalgebra::{UnitQuaternion, Vector3};
//! use poco_tactile::*;
//!
//! // Contact: an image equal to the reference is not in contact.
//! let reference = TactileImage::filled(16, 16, 0.5);
//! let gate = FingerGate::new(&reference, 0.95)?;
//! let (in_contact, similarity) = gate.test(&reference)?;
//! assert!(!in_contact && (similarity - 1.0).abs() < 1e-12);
//!
//! // The log map of eq. 3 is half the rotation vector.
//! let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.4_f64);
//! assert!((quat_log(&q).x - 0.2).abs() < 1e-15);
//! # Ok::<(), TactileError>(())
//! ```
#![deny(missing_docs)]

mod config;
mod contact;
mod encoder;
mod error;
mod front_end;
mod gated;
mod image_encoder;
mod markers;
mod pose_branch;
mod pose_estimator;
mod pose_training;
mod ssim;

pub use config::{
    NormKind, TactileCapabilities, TactileConfig, TactileEncoderFactory, check_resnet,
    check_widths, register_tactile_encoder, tactile_encoders,
};
pub use contact::{ContactCalibration, ContactGate, ContactState, FingerGate};
pub use encoder::{
    ContactOnlyEncoder, DualBranchEncoder, ImageFeatureEncoder, NoTactileEncoder, TactileEncoder,
    TactileFeatures, TactileInput,
};
pub use error::{Result, TactileError};
// The observation types and the rotation maps live in poco-types (the simulator and the data
// files use them without the learning code); re-exported so either path names the same item.
pub use front_end::{
    GATE_FILE, POSE_INPUT_DIM, PoseFrontEnd, calibrate_gate, load_gate, save_gate,
};
pub use gated::GatedFusion;
pub use image_encoder::{
    BackboneNorm, TactileImageEncoder, TactileImageEncoderConfig, images_to_tensor,
};
pub use markers::{ContactBranch, MARKER_CHANNELS, marker_features, markers_to_tensor};
pub use poco_types::rotation::{
    SwingTwist, from_rotation_vector, pose_from_vector, pose_to_vector, pose_to_vector_f32,
    pose_without_twist, quat_exp, quat_from_6d, quat_log, quat_to_6d, rotation_angle,
    rotation_from_6d, rotation_to_6d, rotation_vector, swing_twist,
};
pub use poco_types::{
    Finger, MarkerField, RotationError, SensorSpec, TactileFrame, TactileImage, TactileReading,
};
pub use pose_branch::PoseBranch;
pub use pose_estimator::{
    CONFIG_FILE, PoseBatch, PoseEstimator, PoseEstimatorConfig, PoseLabelScale, WEIGHTS_FILE,
};
pub use pose_training::{PoseErrors, PoseTrainer, evaluate_pose, pose_error};
pub use ssim::{GreyImage, LUMA_BT601, Ssim, SsimConfig, ssim};
