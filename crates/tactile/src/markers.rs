//! The contact-aware branch (PoCoDP3 Sec. III-A, Fig. 2b; docs/methods.md §4): marker motion →
//! `F_contact`.

use poco_pointcloud::{PointCloudEncoder, PointNetConfig, PointNetEncoder};
use poco_tensor::nn::{Linear, Module};
use poco_tensor::{Tensor, VarBuilder};

use crate::error::{Result, TactileError};
use poco_types::{MarkerField, SensorSpec};

/// Values per marker fed to the encoder: `(u_ref, v_ref, u_cur, v_cur)`.
pub const MARKER_CHANNELS: usize = 4;

/// The per-marker inputs of one finger, `[M, 4]` row-major: each marker's reference and current
/// position normalised by the gel size to `[−1, 1]` over the gel
/// (`2u/gel_width − 1`, `2v/gel_height − 1`).
pub fn marker_features(field: &MarkerField, spec: &SensorSpec) -> Result<Vec<f32>> {
    if !field.is_consistent() {
        return Err(TactileError::InvalidParameter {
            what: "marker field",
            reason: format!(
                "{}×{} markers need {} reference and current positions, got {} and {}",
                field.rows,
                field.cols,
                field.rows * field.cols,
                field.reference.len(),
                field.current.len()
            ),
        });
    }
    let positive = |v: f32| v.is_finite() && v > 0.0;
    if !(positive(spec.gel_width_mm) && positive(spec.gel_height_mm)) {
        return Err(TactileError::InvalidParameter {
            what: "sensor spec",
            reason: format!(
                "gel size must be positive and finite, got {} × {} mm",
                spec.gel_width_mm, spec.gel_height_mm
            ),
        });
    }
    let (sx, sy) = (2.0 / spec.gel_width_mm, 2.0 / spec.gel_height_mm);
    let mut out = Vec::with_capacity(MARKER_CHANNELS * field.reference.len());
    for (r, c) in field.reference.iter().zip(&field.current) {
        out.extend_from_slice(&[
            r[0] * sx - 1.0,
            r[1] * sy - 1.0,
            c[0] * sx - 1.0,
            c[1] * sy - 1.0,
        ]);
    }
    if let Some(index) = out.iter().position(|v| !v.is_finite()) {
        return Err(TactileError::NonFinite {
            what: "marker position",
            index: index / MARKER_CHANNELS,
        });
    }
    Ok(out)
}

/// Stacks the marker inputs of a batch of fields (all with the same marker count) into
/// `[B, M, 4]`.
pub fn markers_to_tensor(fields: &[&MarkerField], spec: &SensorSpec) -> Result<Tensor> {
    let Some(first) = fields.first() else {
        return Err(TactileError::InvalidParameter {
            what: "marker batch",
            reason: "no marker fields given".into(),
        });
    };
    let m = first.reference.len();
    let mut data = Vec::with_capacity(fields.len() * m * MARKER_CHANNELS);
    for field in fields {
        if field.reference.len() != m {
            return Err(TactileError::InvalidParameter {
                what: "marker batch",
                reason: format!("fields have {m} and {} markers", field.reference.len()),
            });
        }
        data.extend_from_slice(&marker_features(field, spec)?);
    }
    Ok(Tensor::from_vec(data, &[fields.len(), m, MARKER_CHANNELS])?)
}

/// The contact-aware branch: a PointNet-like encoder shared by both fingers (per-marker MLP
/// `4→64→128→256` with LayerNorm + ReLU, max-pool over markers, Linear 256→64 + LayerNorm:
/// DP3's PointNet with 4 inputs), one 64-vector per finger, concatenated (128) and projected by
/// one Linear to `F_contact` (64).
///
/// Parameters: `marker_encoder.mlp.*`, `marker_encoder.final_projection.*` (as DP3's PointNet)
/// and `projection.{weight,bias}`. Max-pooling makes it invariant to the order of markers.
pub struct ContactBranch {
    marker_encoder: PointNetEncoder,
    projection: Linear,
}

impl ContactBranch {
    /// The branch with finger features and `F_contact` of size `dim` (64 in the paper) and
    /// DP3's per-marker widths `[64, 128, 256]`.
    pub fn new(vb: &VarBuilder, dim: usize) -> Result<Self> {
        Self::with_widths(vb, dim, None)
    }

    /// The branch with other per-marker widths (`None` for DP3's), e.g. tiny ones for tests.
    pub fn with_widths(vb: &VarBuilder, dim: usize, widths: Option<Vec<usize>>) -> Result<Self> {
        let config = PointNetConfig {
            in_channels: MARKER_CHANNELS,
            out_dim: dim,
            widths,
            ..PointNetConfig::default()
        };
        Ok(Self {
            marker_encoder: PointNetEncoder::new(&vb.pp("marker_encoder"), config)?,
            projection: Linear::new(&vb.pp("projection"), 2 * dim, dim)?,
        })
    }

    /// One finger's feature: `[B, M, 4]` → `[B, dim]`.
    pub fn finger_feature(&self, markers: &Tensor) -> Result<Tensor> {
        Ok(self.marker_encoder.encode(markers)?)
    }

    /// `F_contact` from both fingers' marker inputs, `[B, M, 4]` each → `[B, dim]`. Both fingers
    /// go through the shared encoder in one batch.
    pub fn forward(&self, left: &Tensor, right: &Tensor) -> Result<Tensor> {
        let (dl, dr) = (left.dims(), right.dims());
        if dl != dr || dl.is_empty() {
            return Err(TactileError::InvalidParameter {
                what: "contact branch input",
                reason: format!("left {dl:?} and right {dr:?} marker tensors must match"),
            });
        }
        let b = dl[0];
        let both = self.finger_feature(&Tensor::concat(&[left, right], 0)?)?;
        let fl = both.narrow(0, 0, b)?;
        let fr = both.narrow(0, b, b)?;
        Ok(self.projection.forward(&Tensor::concat(&[&fl, &fr], 1)?)?)
    }

    /// Feature size.
    pub fn out_dim(&self) -> usize {
        self.marker_encoder.out_dim()
    }
}
