//! The frozen pose-aware front end of the dual-branch tactile encoder: the trained in-hand pose
//! estimator ([`PoseEstimator`], eqs. 1–2, saved by `poco train-pose --out DIR`) and the SSIM
//! contact gate `c` of eq. 4 ([`ContactGate`], calibrated on the same data and saved beside the
//! estimator) — in one place, used by the data set's cache and by inference alike.
//!
//! Both are fixed while the policy trains, so [`PoseFrontEnd::pose_inputs`] computes
//! `[T̂_obj; c]` once per observation (T̂ in the estimator's label units, as the dual-branch
//! encoder feeds its pose MLP) and the data set stores it: running the estimator inside every
//! training step would give the same numbers at many times the cost.

use std::path::{Path, PathBuf};

use poco_tensor::{ParamStore, Tensor, load_tensors, save_tensors};

use crate::contact::{ContactCalibration, ContactGate, FingerGate};
use crate::error::{Result, TactileError};
use crate::pose_estimator::PoseEstimator;
use poco_types::{Finger, TactileFrame, TactileImage};

fn checkpoint_error(path: &Path, reason: impl Into<String>) -> TactileError {
    TactileError::Checkpoint {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

fn input_error(what: &'static str, reason: impl Into<String>) -> TactileError {
    TactileError::InvalidParameter {
        what,
        reason: reason.into(),
    }
}

/// File of the calibrated contact gate inside a pose directory.
pub const GATE_FILE: &str = "contact_gate.safetensors";

/// Frames per estimator batch.
const CHUNK: usize = 64;

/// Values per observation of the pose input: `T̂` (6, label units, not yet masked) and `c`.
pub const POSE_INPUT_DIM: usize = 7;

/// The trained, frozen estimator and the contact gate.
pub struct PoseFrontEnd {
    estimator: PoseEstimator,
    gate: ContactGate,
    image_size: usize,
    dir: PathBuf,
    _store: ParamStore,
}

impl PoseFrontEnd {
    /// Loads the estimator and the gate written by `poco train-pose` into `dir`.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref();
        if !dir.is_dir() {
            return Err(checkpoint_error(
                dir,
                "pose directory not found (write one with `poco train-pose --out DIR`)",
            ));
        }
        let store = ParamStore::new(0);
        let estimator = PoseEstimator::load(dir, &store.root().pp("pose_estimator"))?;
        let [h, w] = estimator.config().image.image_size;
        if h != w {
            return Err(checkpoint_error(
                dir,
                format!("pose estimator images are {h}×{w}; poco's sensors are square"),
            ));
        }
        let gate = load_gate(&dir.join(GATE_FILE), h)?;
        Self::new(estimator, gate, store, dir)
    }

    /// The front end of an estimator built (or loaded) under `store` and a gate; freezes the
    /// estimator. `dir` is where it came from (for messages and copies).
    pub fn new(
        estimator: PoseEstimator,
        gate: ContactGate,
        store: ParamStore,
        dir: impl AsRef<Path>,
    ) -> Result<Self> {
        estimator.freeze()?;
        let [h, w] = estimator.config().image.image_size;
        if h != w {
            return Err(input_error(
                "pose front end",
                format!("estimator images are {h}×{w}; poco's sensors are square"),
            ));
        }
        Ok(Self {
            estimator,
            gate,
            image_size: h,
            dir: dir.as_ref().to_path_buf(),
            _store: store,
        })
    }

    /// The directory it was loaded from.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The estimator's image size.
    pub fn image_size(&self) -> usize {
        self.image_size
    }

    /// The estimator.
    pub fn estimator(&self) -> &PoseEstimator {
        &self.estimator
    }

    /// The contact gate.
    pub fn gate(&self) -> &ContactGate {
        &self.gate
    }

    /// Fails unless `len` (of `unit`) holds `frames` frames of two `s × s` RGB images.
    fn check_frames(&self, len: usize, frames: usize, unit: &str) -> Result<()> {
        let s = self.image_size;
        if len == frames * 2 * 3 * s * s {
            return Ok(());
        }
        Err(input_error(
            "tactile images",
            format!("{len} {unit} for {frames} frames of two {s}×{s} images"),
        ))
    }

    /// `[T̂; c]` for `frames` observations whose 8-bit tactile images `[2, 3, s, s]` (left,
    /// right) are concatenated in `tactile` (how the data set stores them): `frames · 7`
    /// values. The same numbers as [`PoseFrontEnd::pose_inputs`] on the images `q / 255`.
    /// Decodes one estimator batch (64 frames) at a time, so a whole episode is never
    /// held as floats.
    pub fn pose_inputs_u8(&self, tactile: &[u8], frames: usize) -> Result<Vec<f32>> {
        let per_frame = 2 * 3 * self.image_size * self.image_size;
        if tactile.len() != frames * per_frame {
            return self.pose_inputs(&[], frames); // the size error, named as for floats
        }
        let mut out = Vec::with_capacity(frames * POSE_INPUT_DIM);
        for chunk in tactile.chunks(CHUNK * per_frame) {
            let unit: Vec<f32> = chunk.iter().map(|&q| f32::from(q) / 255.0).collect();
            out.extend(self.pose_inputs(&unit, chunk.len() / per_frame)?);
        }
        Ok(out)
    }

    /// `[T̂; c]` for `frames` observations whose tactile images `[2, 3, s, s]` (left, right,
    /// values in `[0, 1]`) are concatenated in `tactile`: `frames · 7` values, `T̂` in the
    /// estimator's label units (not yet masked by `c`), `c = 1` when both fingers' SSIM gates
    /// report contact (eq. 4).
    pub fn pose_inputs(&self, tactile: &[f32], frames: usize) -> Result<Vec<f32>> {
        self.check_frames(tactile.len(), frames, "values")?;
        let s = self.image_size;
        let per_finger = 3 * s * s;
        let mut out = Vec::with_capacity(frames * POSE_INPUT_DIM);
        for first in (0..frames).step_by(CHUNK) {
            let n = CHUNK.min(frames - first);
            let mut left = Vec::with_capacity(n * per_finger);
            let mut right = Vec::with_capacity(n * per_finger);
            let mut contact = Vec::with_capacity(n);
            for f in first..first + n {
                let frame = &tactile[f * 2 * per_finger..(f + 1) * 2 * per_finger];
                let (l, r) = frame.split_at(per_finger);
                let (cl, _) = self.gate.left.test(&image(s, l))?;
                let (cr, _) = self.gate.right.test(&image(s, r))?;
                contact.push(if cl && cr { 1.0 } else { 0.0 });
                left.extend_from_slice(l);
                right.extend_from_slice(r);
            }
            let lt = Tensor::from_vec(left, &[n, 3, s, s])?;
            let rt = Tensor::from_vec(right, &[n, 3, s, s])?;
            let scaled = poco_tensor::no_grad(|| {
                self.estimator
                    .forward_scaled(&lt, &rt, poco_tensor::nn::Mode::Eval)
            })?;
            for (row, c) in scaled.data().chunks_exact(6).zip(contact) {
                out.extend_from_slice(row);
                out.push(c);
            }
        }
        Ok(out)
    }
}

fn image(size: usize, data: &[f32]) -> TactileImage {
    TactileImage {
        width: size,
        height: size,
        data: data.to_vec(),
    }
}

/// Calibrates the gate from no-contact frames: each finger's reference is the per-pixel mean of
/// its no-contact images (the sensor's resting image with the noise averaged out) and its
/// threshold `min SSIM − margin` over the same images ([`FingerGate::calibrate`]).
/// `frames` pairs each frame with its privileged per-finger contact flags.
pub fn calibrate_gate(frames: &[(&TactileFrame, [bool; 2])], margin: f64) -> Result<ContactGate> {
    let calibration = ContactCalibration { margin };
    let mut gates = Vec::with_capacity(2);
    for finger in 0..2 {
        let images: Vec<&TactileImage> = frames
            .iter()
            .filter(|(_, flags)| !flags[finger])
            .map(|(f, _)| {
                if finger == 0 {
                    &f.left.image
                } else {
                    &f.right.image
                }
            })
            .collect();
        let Some(first) = images.first() else {
            return Err(TactileError::NoCalibrationFrames {
                finger: if finger == 0 { "left" } else { "right" },
            });
        };
        let mut mean = vec![0.0f64; first.data.len()];
        for im in &images {
            if im.data.len() != mean.len() {
                return Err(input_error(
                    "contact-gate calibration",
                    "tactile images of different sizes",
                ));
            }
            for (m, &v) in mean.iter_mut().zip(&im.data) {
                *m += f64::from(v);
            }
        }
        let n = images.len() as f64;
        let reference = TactileImage {
            width: first.width,
            height: first.height,
            data: mean.iter().map(|m| (m / n) as f32).collect(),
        };
        let finger_id = if finger == 0 {
            Finger::Left
        } else {
            Finger::Right
        };
        gates.push(FingerGate::calibrate(
            &reference,
            images.iter().copied(),
            &calibration,
            finger_id,
        )?);
    }
    let right = gates.pop();
    let left = gates.pop();
    match (left, right) {
        (Some(left), Some(right)) => Ok(ContactGate { left, right }),
        _ => Err(input_error(
            "contact-gate calibration",
            "internal: two gates expected",
        )),
    }
}

/// Saves a gate (reference images as grey `[h, w]` and thresholds) into `path`, atomically.
pub fn save_gate(path: &Path, gate: &ContactGate) -> Result<()> {
    let mut tensors = Vec::new();
    for (name, g) in [("left", &gate.left), ("right", &gate.right)] {
        let grey = g.reference();
        tensors.push((
            format!("{name}.reference_grey"),
            Tensor::from_vec(grey.data.clone(), &[grey.height, grey.width])?,
        ));
        tensors.push((
            format!("{name}.threshold"),
            Tensor::from_vec(vec![g.threshold() as f32], &[1])?,
        ));
    }
    save_tensors(path, &tensors)?;
    Ok(())
}

/// Loads a gate saved by [`save_gate`]; the reference must be `size × size`.
pub fn load_gate(path: &Path, size: usize) -> Result<ContactGate> {
    if !path.is_file() {
        return Err(checkpoint_error(
            path,
            "contact gate missing (rerun `poco train-pose`, which calibrates it)",
        ));
    }
    let tensors = load_tensors(path)?;
    let get = |name: &str| {
        tensors
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t.clone())
            .ok_or_else(|| checkpoint_error(path, format!("tensor `{name}` is missing")))
    };
    let mut fingers = Vec::new();
    for name in ["left", "right"] {
        let grey = get(&format!("{name}.reference_grey"))?;
        let threshold = get(&format!("{name}.threshold"))?;
        if grey.dims() != [size, size] || threshold.dims() != [1] || !grey.all_finite() {
            return Err(checkpoint_error(
                path,
                format!(
                    "{name} gate: reference {:?} (needs [{size}, {size}]) or threshold {:?}",
                    grey.dims(),
                    threshold.dims()
                ),
            ));
        }
        // The gate compares grey images; a reference whose three channels all equal the grey
        // level has that grey level again (BT.601 weights sum to 1; equal within an f32 ulp).
        let g = grey.data();
        let mut data = Vec::with_capacity(3 * g.len());
        for _ in 0..3 {
            data.extend_from_slice(g);
        }
        fingers.push(FingerGate::new(
            &image(size, &data),
            f64::from(threshold.data()[0]),
        )?);
    }
    let right = fingers.pop();
    let left = fingers.pop();
    match (left, right) {
        (Some(left), Some(right)) => Ok(ContactGate { left, right }),
        _ => Err(checkpoint_error(path, "two finger gates expected")),
    }
}
