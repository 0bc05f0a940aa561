//! The binary contact indicator `c` of PoCoDP3's eq. 4.
//!
//! Each finger is compared with its sensor's no-contact reference image by SSIM
//! ([`crate::Ssim`]); the finger is **in contact when the SSIM falls below** its threshold, and
//! `c = contact_left ∧ contact_right`. The paper's text says `SSIM_b` "returns 1 if the
//! similarity exceeds a predefined threshold", which read literally flags contact when nothing
//! touches the gel; docs/methods.md §4 records why poco reads it as "differs from the reference".
//!
//! The paper gives no threshold. [`FingerGate::calibrate`] sets it from no-contact frames:
//! `threshold = min SSIM over those frames − margin` ([`ContactCalibration`]), so every
//! calibration frame reads "no contact" and sensor noise alone stays above the threshold.

use crate::error::{Result, TactileError};
use crate::ssim::{GreyImage, Ssim};
use poco_types::{Finger, TactileFrame, TactileImage};

/// How thresholds are calibrated from no-contact frames.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactCalibration {
    /// Subtracted from the lowest no-contact SSIM (default 0.01, a choice: SSIM units, i.e. a
    /// frame must be 1 % less similar than the least similar no-contact frame to count as
    /// contact). Must be finite and ≥ 0.
    pub margin: f64,
}

impl Default for ContactCalibration {
    fn default() -> Self {
        Self { margin: 0.01 }
    }
}

/// One finger's contact test: its reference image (as grey) and its SSIM threshold.
#[derive(Clone, Debug, PartialEq)]
pub struct FingerGate {
    reference: GreyImage,
    threshold: f64,
    ssim: Ssim,
}

impl FingerGate {
    /// A gate with an explicit threshold (contact when `SSIM < threshold`); the threshold must
    /// be finite.
    pub fn new(reference: &TactileImage, threshold: f64) -> Result<Self> {
        if !threshold.is_finite() {
            return Err(TactileError::InvalidParameter {
                what: "contact threshold",
                reason: format!("must be finite, got {threshold}"),
            });
        }
        Ok(Self {
            reference: GreyImage::from_tactile(reference)?,
            threshold,
            ssim: Ssim::wang(),
        })
    }

    /// A gate whose threshold is `min_k SSIM(no_contact_k, reference) − margin`.
    pub fn calibrate<'a, I>(
        reference: &TactileImage,
        no_contact: I,
        calibration: &ContactCalibration,
        finger: Finger,
    ) -> Result<Self>
    where
        I: IntoIterator<Item = &'a TactileImage>,
    {
        if !(calibration.margin.is_finite() && calibration.margin >= 0.0) {
            return Err(TactileError::InvalidParameter {
                what: "contact calibration margin",
                reason: format!("must be finite and ≥ 0, got {}", calibration.margin),
            });
        }
        let mut gate = Self::new(reference, 0.0)?;
        let mut lowest = f64::INFINITY;
        for image in no_contact {
            lowest = lowest.min(gate.similarity(image)?);
        }
        if lowest == f64::INFINITY {
            return Err(TactileError::NoCalibrationFrames {
                finger: finger_name(finger),
            });
        }
        gate.threshold = lowest - calibration.margin;
        Ok(gate)
    }

    /// The SSIM threshold: contact when the SSIM is below it.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The reference image as grey.
    pub fn reference(&self) -> &GreyImage {
        &self.reference
    }

    /// SSIM of `image` against the reference.
    pub fn similarity(&self, image: &TactileImage) -> Result<f64> {
        self.ssim
            .compare(&self.reference, &GreyImage::from_tactile(image)?)
    }

    /// Whether `image` shows contact (`SSIM < threshold`), with the SSIM.
    pub fn test(&self, image: &TactileImage) -> Result<(bool, f64)> {
        let s = self.similarity(image)?;
        Ok((s < self.threshold, s))
    }
}

/// Both fingers' gates: evaluates `c` of eq. 4 on a [`TactileFrame`].
///
/// ```
/// use poco_tactile::{ContactGate, FingerGate, TactileFrame, TactileImage, TactileReading, MarkerField};
/// let reference = TactileImage::filled(16, 16, 0.5);
/// let gate = ContactGate {
///     left: FingerGate::new(&reference, 0.9).unwrap(),
///     right: FingerGate::new(&reference, 0.9).unwrap(),
/// };
/// let markers = MarkerField { rows: 0, cols: 0, reference: vec![], current: vec![] };
/// let reading = TactileReading { image: reference.clone(), markers };
/// let frame = TactileFrame { left: reading.clone(), right: reading };
/// let state = gate.evaluate(&frame).unwrap();
/// assert!(!state.c()); // identical to the reference: no contact
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct ContactGate {
    /// The left finger's gate.
    pub left: FingerGate,
    /// The right finger's gate.
    pub right: FingerGate,
}

impl ContactGate {
    /// Calibrates both fingers from the same no-contact frames.
    pub fn calibrate(
        left_reference: &TactileImage,
        right_reference: &TactileImage,
        no_contact: &[TactileFrame],
        calibration: &ContactCalibration,
    ) -> Result<Self> {
        Ok(Self {
            left: FingerGate::calibrate(
                left_reference,
                no_contact.iter().map(|f| &f.left.image),
                calibration,
                Finger::Left,
            )?,
            right: FingerGate::calibrate(
                right_reference,
                no_contact.iter().map(|f| &f.right.image),
                calibration,
                Finger::Right,
            )?,
        })
    }

    /// The gate of one finger.
    pub fn finger(&self, finger: Finger) -> &FingerGate {
        match finger {
            Finger::Left => &self.left,
            Finger::Right => &self.right,
        }
    }

    /// Both fingers' SSIM and contact flags for one frame.
    pub fn evaluate(&self, frame: &TactileFrame) -> Result<ContactState> {
        let (left, left_ssim) = self.left.test(&frame.left.image)?;
        let (right, right_ssim) = self.right.test(&frame.right.image)?;
        Ok(ContactState {
            left,
            right,
            left_ssim,
            right_ssim,
        })
    }
}

/// The outcome of the contact test on one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactState {
    /// Left finger in contact (`SSIM_l < threshold_l`).
    pub left: bool,
    /// Right finger in contact.
    pub right: bool,
    /// Left SSIM against its reference.
    pub left_ssim: f64,
    /// Right SSIM against its reference.
    pub right_ssim: f64,
}

impl ContactState {
    /// `c = left ∧ right` (eq. 4).
    pub fn c(&self) -> bool {
        self.left && self.right
    }

    /// `c` as the number fed to the pose branch: 1.0 or 0.0.
    pub fn indicator(&self) -> f32 {
        if self.c() { 1.0 } else { 0.0 }
    }
}

fn finger_name(finger: Finger) -> &'static str {
    match finger {
        Finger::Left => "left",
        Finger::Right => "right",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use poco_types::{MarkerField, TactileReading};

    /// Deterministic uniform noise in [−0.5, 0.5).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32) / (1u64 << 24) as f32 - 0.5
        }
    }

    /// A synthetic gel: a smooth background plus per-pixel noise, and optionally a pressed
    /// spherical indenter shading a disc brighter on one side and darker on the other.
    fn gel(size: usize, noise: f32, press: Option<(f32, f32, f32)>, rng: &mut Lcg) -> TactileImage {
        let mut img = TactileImage::filled(size, size, 0.0);
        let n = size * size;
        for v in 0..size {
            for u in 0..size {
                let mut base = 0.45 + 0.1 * (u as f32 / size as f32);
                if let Some((cu, cv, r)) = press {
                    let (du, dv) = (u as f32 - cu, v as f32 - cv);
                    let d2 = du * du + dv * dv;
                    if d2 < r * r {
                        // Shading by the surface normal's u component.
                        base += 0.35 * du / r;
                    }
                }
                for ch in 0..3 {
                    img.data[ch * n + v * size + u] = base + noise * rng.next();
                }
            }
        }
        img
    }

    fn frame(left: TactileImage, right: TactileImage) -> TactileFrame {
        let markers = MarkerField {
            rows: 0,
            cols: 0,
            reference: vec![],
            current: vec![],
        };
        TactileFrame {
            left: TactileReading {
                image: left,
                markers: markers.clone(),
            },
            right: TactileReading {
                image: right,
                markers,
            },
        }
    }

    #[test]
    fn contact_gate_flags_pressed_images_and_passes_unpressed_ones() {
        let mut rng = Lcg(11);
        let size = 32;
        let reference_l = gel(size, 0.0, None, &mut rng);
        let reference_r = gel(size, 0.0, None, &mut rng);
        let calib: Vec<TactileFrame> = (0..8)
            .map(|_| {
                frame(
                    gel(size, 0.04, None, &mut rng),
                    gel(size, 0.04, None, &mut rng),
                )
            })
            .collect();
        let gate = ContactGate::calibrate(
            &reference_l,
            &reference_r,
            &calib,
            &ContactCalibration::default(),
        )
        .unwrap();
        assert!(gate.left.threshold() < 1.0 && gate.left.threshold() > 0.5);
        // Fresh no-contact frames: no contact on either finger, so c = 0.
        for _ in 0..5 {
            let s = gate
                .evaluate(&frame(
                    gel(size, 0.04, None, &mut rng),
                    gel(size, 0.04, None, &mut rng),
                ))
                .unwrap();
            assert!(!s.left && !s.right && !s.c(), "{s:?}");
            assert_eq!(s.indicator(), 0.0);
        }
        let press = Some((15.0, 17.0, 7.0));
        // One finger pressed: that finger in contact, c = 0 still (c = left ∧ right).
        let s = gate
            .evaluate(&frame(
                gel(size, 0.04, press, &mut rng),
                gel(size, 0.04, None, &mut rng),
            ))
            .unwrap();
        assert!(s.left && !s.right && !s.c(), "{s:?}");
        // Both pressed: c = 1.
        let s = gate
            .evaluate(&frame(
                gel(size, 0.04, press, &mut rng),
                gel(size, 0.04, press, &mut rng),
            ))
            .unwrap();
        assert!(s.left && s.right && s.c(), "{s:?}");
        assert_eq!(s.indicator(), 1.0);
        assert!(s.left_ssim < gate.left.threshold());
    }

    #[test]
    fn calibrated_threshold_is_min_no_contact_ssim_minus_margin() {
        let mut rng = Lcg(5);
        let reference = gel(16, 0.0, None, &mut rng);
        let frames: Vec<TactileImage> = (0..4).map(|_| gel(16, 0.05, None, &mut rng)).collect();
        let calibration = ContactCalibration { margin: 0.03 };
        let gate = FingerGate::calibrate(&reference, &frames, &calibration, Finger::Left).unwrap();
        let ssim = Ssim::wang();
        let min = frames
            .iter()
            .map(|f| ssim.compare_images(&reference, f).unwrap())
            .fold(f64::INFINITY, f64::min);
        assert!((gate.threshold() - (min - 0.03)).abs() < 1e-15);
        for f in &frames {
            assert!(!gate.test(f).unwrap().0);
        }
    }

    #[test]
    fn calibration_errors_name_the_problem() {
        let reference = TactileImage::filled(16, 16, 0.5);
        let none: Vec<TactileImage> = vec![];
        assert!(matches!(
            FingerGate::calibrate(
                &reference,
                &none,
                &ContactCalibration::default(),
                Finger::Right
            ),
            Err(TactileError::NoCalibrationFrames { finger: "right" })
        ));
        let bad = ContactCalibration { margin: f64::NAN };
        assert!(FingerGate::calibrate(&reference, [&reference], &bad, Finger::Left).is_err());
        assert!(FingerGate::new(&reference, f64::INFINITY).is_err());
        let wrong = TactileImage {
            width: 16,
            height: 16,
            data: vec![0.0; 10],
        };
        assert!(matches!(
            FingerGate::new(&wrong, 0.9),
            Err(TactileError::ImageShape { .. })
        ));
    }

    #[test]
    fn calibration_config_parses_with_defaults_and_rejects_unknown_fields() {
        let c: ContactCalibration = serde_json::from_str("{}").unwrap();
        assert_eq!(c, ContactCalibration::default());
        assert!(serde_json::from_str::<ContactCalibration>("{\"margn\": 0.1}").is_err());
    }
}
