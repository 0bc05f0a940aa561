//! Batches as tensors for the policy: observation steps ([`ObsBatch`]) and training samples
//! ([`Batch`]).

use poco_tensor::Tensor;

use super::normalizer::Normalizer;
use super::spec::InputSpec;
use crate::error::{EvalError, Result};
use poco_tactile::POSE_INPUT_DIM;

/// One observation step's streams, borrowed (from the data set's columns or from freshly
/// extracted [`super::StepInputs`]).
#[derive(Clone, Copy, Debug)]
pub struct StepView<'a> {
    /// Points `[Np, C]` (raw).
    pub points: &'a [f32],
    /// Robot state (raw).
    pub state: &'a [f32],
    /// Marker inputs `[2, M, 4]`.
    pub markers: &'a [f32],
    /// `[T̂ (label units); c]` (dual-branch only).
    pub pose_input: &'a [f32],
    /// Tactile images `[2, 3, s, s]`, 8-bit.
    pub tactile: &'a [u8],
    /// Camera images `[cameras, 3, s, s]`, 8-bit.
    pub rgb: &'a [u8],
}

/// `B · To` observation steps as tensors, ordered batch-major (`b · To + t`).
#[derive(Clone, Debug)]
pub struct ObsBatch {
    /// B.
    pub batch: usize,
    /// To.
    pub steps: usize,
    /// Normalised points `[B·To, Np, C]`.
    pub points: Option<Tensor>,
    /// Normalised robot state `[B·To, InputSpec::state_dim()]`.
    pub state: Tensor,
    /// Marker inputs, left and right, `[B·To, M, 4]` each.
    pub markers: Option<(Tensor, Tensor)>,
    /// Estimated pose `T̂` (label units) `[B·To, 6]` and contact indicator `c` `[B·To, 1]`.
    pub pose: Option<(Tensor, Tensor)>,
    /// Tactile images in [0, 1], left and right, `[B·To, 3, s, s]` each.
    pub tactile_images: Option<(Tensor, Tensor)>,
    /// Camera images in [−1, 1] (DP's image range normaliser), `[B·To, 3, s, s]` per camera.
    pub cameras: Vec<Tensor>,
}

/// Training samples: observations and the normalised action chunks.
#[derive(Clone, Debug)]
pub struct Batch {
    /// The conditioning observations.
    pub obs: ObsBatch,
    /// Normalised actions `[B, H, ACTION_DIM]`.
    pub actions: Tensor,
}

impl ObsBatch {
    /// Stacks `views` (`batch · steps` of them, batch-major) into tensors, normalising points and
    /// state with `normalizer`. With `dual_branch` the pose inputs `[T̂; c]` are read and the
    /// tactile images are not (the frozen estimator has already seen them).
    pub fn build(
        views: &[StepView<'_>],
        batch: usize,
        steps: usize,
        spec: &InputSpec,
        normalizer: &Normalizer,
        dual_branch: bool,
    ) -> Result<Self> {
        let n = batch * steps;
        if views.len() != n || n == 0 {
            return Err(EvalError::Input {
                what: "observation batch",
                message: format!("{} steps given for {batch} × {steps}", views.len()),
            });
        }
        let check = |what: &'static str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(EvalError::Input {
                    what,
                    message: format!("{got} values per step, expected {want}"),
                })
            }
        };
        let state_dim = spec.state_dim();
        let mut state = Vec::with_capacity(n * state_dim);
        for v in views {
            check("robot state", v.state.len(), state_dim)?;
            state.extend_from_slice(v.state);
        }
        normalizer.state.normalize_in_place(&mut state);
        let state = Tensor::from_vec(state, &[n, state_dim])?;

        let points = match (spec.points, &normalizer.points) {
            (Some(np), Some(pn)) => {
                let len = spec.point_len();
                let mut data = Vec::with_capacity(n * len);
                for v in views {
                    check("point cloud", v.points.len(), len)?;
                    data.extend_from_slice(v.points);
                }
                pn.normalize_in_place(&mut data);
                Some(Tensor::from_vec(data, &[n, np, spec.point_channels])?)
            }
            (None, _) => None,
            (Some(_), None) => {
                return Err(EvalError::Input {
                    what: "observation batch",
                    message: "the normaliser has no point-cloud map".into(),
                });
            }
        };

        let markers = if spec.markers {
            let half = spec.marker_len() / 2;
            let m = spec.sensor.markers();
            let (mut left, mut right) =
                (Vec::with_capacity(n * half), Vec::with_capacity(n * half));
            for v in views {
                check("marker inputs", v.markers.len(), 2 * half)?;
                left.extend_from_slice(&v.markers[..half]);
                right.extend_from_slice(&v.markers[half..]);
            }
            let dims = [n, m, poco_tactile::MARKER_CHANNELS];
            Some((
                Tensor::from_vec(left, &dims)?,
                Tensor::from_vec(right, &dims)?,
            ))
        } else {
            None
        };

        let pose = if dual_branch {
            let (mut t, mut c) = (Vec::with_capacity(n * 6), Vec::with_capacity(n));
            for v in views {
                check("pose input", v.pose_input.len(), POSE_INPUT_DIM)?;
                t.extend_from_slice(&v.pose_input[..6]);
                c.push(v.pose_input[6]);
            }
            Some((Tensor::from_vec(t, &[n, 6])?, Tensor::from_vec(c, &[n, 1])?))
        } else {
            None
        };

        let tactile_images = match spec.tactile_image {
            Some(s) if !dual_branch => {
                let half = 3 * s * s;
                let (mut left, mut right) =
                    (Vec::with_capacity(n * half), Vec::with_capacity(n * half));
                for v in views {
                    check("tactile images", v.tactile.len(), 2 * half)?;
                    left.extend(v.tactile[..half].iter().map(|&q| f32::from(q) / 255.0));
                    right.extend(v.tactile[half..].iter().map(|&q| f32::from(q) / 255.0));
                }
                let dims = [n, 3, s, s];
                Some((
                    Tensor::from_vec(left, &dims)?,
                    Tensor::from_vec(right, &dims)?,
                ))
            }
            _ => None,
        };

        let s = spec.camera_size;
        let per_camera = 3 * s * s;
        let mut cameras = Vec::with_capacity(spec.cameras.len());
        for (ci, _) in spec.cameras.iter().enumerate() {
            let mut data = Vec::with_capacity(n * per_camera);
            for v in views {
                check("camera images", v.rgb.len(), spec.rgb_len())?;
                let image = &v.rgb[ci * per_camera..(ci + 1) * per_camera];
                data.extend(image.iter().map(|&q| f32::from(q) * (2.0 / 255.0) - 1.0));
            }
            cameras.push(Tensor::from_vec(data, &[n, 3, s, s])?);
        }

        Ok(Self {
            batch,
            steps,
            points,
            state,
            markers,
            pose,
            tactile_images,
            cameras,
        })
    }
}
