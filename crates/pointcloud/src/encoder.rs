//! The [`PointCloudEncoder`] trait and DP3's PointNet encoders (DP3 `pointnet_extractor.py`;
//! PoCoDP3 Fig. 2a; docs/configs.md `[point_cloud]`).

use poco_tensor::nn::{LayerNorm, Linear, Module};
use poco_tensor::{Tensor, VarBuilder};

use crate::error::{PointCloudError, Result};
use poco_types::{CloudError, PointCloud};

/// Encodes a batch of point clouds into one feature vector each (`F_pc` of the paper).
pub trait PointCloudEncoder: Send + Sync {
    /// `[B, N, C]` points (`C = self.in_channels()`) → `[B, self.out_dim()]` features.
    fn encode(&self, points: &Tensor) -> Result<Tensor>;
    /// Channels per point: 3 (XYZ) or 6 (XYZRGB).
    fn in_channels(&self) -> usize;
    /// Feature size.
    fn out_dim(&self) -> usize;
}

/// Which of DP3's two PointNets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointNetVariant {
    /// `PointNetEncoderXYZ`: per point `C→64→128→256`, each Linear → LayerNorm → ReLU;
    /// max-pool; `final_projection` Linear 256→out → LayerNorm.
    #[default]
    Xyz,
    /// `PointNetEncoderXYZRGB`: `C→64→128→256` (LayerNorm + ReLU) then Linear 256→512 with no
    /// norm or activation; max-pool; Linear 512→out → LayerNorm.
    XyzRgb,
}

/// Configuration of a [`PointNetEncoder`] (defaults: DP3's XYZ encoder, 64 outputs).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointNetConfig {
    /// The layer layout (default `xyz`).
    pub variant: PointNetVariant,
    /// Channels per point (default 3; 6 for XYZRGB; 4 for the tactile marker encoder).
    pub in_channels: usize,
    /// Output feature size (default 64, DP3's `encoder_output_dim`).
    pub out_dim: usize,
    /// Widths of the per-point Linear layers; `None` (default) for DP3's: `[64, 128, 256]`
    /// (XYZ) or `[64, 128, 256, 512]` (XYZRGB, the last one without norm or activation).
    pub widths: Option<Vec<usize>>,
    /// LayerNorm after each hidden Linear (default true, DP3's `use_layernorm`).
    pub use_layernorm: bool,
    /// LayerNorm after the final projection (default true, DP3's `final_norm: layernorm`).
    pub final_norm: bool,
}

impl Default for PointNetConfig {
    fn default() -> Self {
        Self {
            variant: PointNetVariant::Xyz,
            in_channels: 3,
            out_dim: 64,
            widths: None,
            use_layernorm: true,
            final_norm: true,
        }
    }
}

impl PointNetConfig {
    /// DP3's XYZRGB encoder (6 channels per point).
    pub fn xyzrgb() -> Self {
        Self {
            variant: PointNetVariant::XyzRgb,
            in_channels: 6,
            ..Self::default()
        }
    }

    /// The per-point widths in effect.
    pub fn layer_widths(&self) -> Vec<usize> {
        match (&self.widths, self.variant) {
            (Some(w), _) => w.clone(),
            (None, PointNetVariant::Xyz) => vec![64, 128, 256],
            (None, PointNetVariant::XyzRgb) => vec![64, 128, 256, 512],
        }
    }
}

struct PointLayer {
    linear: Linear,
    norm: Option<LayerNorm>,
    relu: bool,
}

/// DP3's PointNet: a shared per-point MLP, a max-pool over points, and a projection.
///
/// Parameter names follow DP3's state dict (`nn.Sequential` indices, the ReLU and the
/// optional LayerNorm each taking an index): `mlp.0.weight` (Linear), `mlp.1.weight`
/// (LayerNorm), `mlp.3.weight`, `mlp.4.weight`, `mlp.6.weight`, `mlp.7.weight` (and
/// `mlp.9.weight` for XYZRGB), `final_projection.0.weight`, `final_projection.1.weight`, each
/// with its `bias`. Build it at DP3's prefix (`obs_encoder.extractor`) to load a DP3 checkpoint.
pub struct PointNetEncoder {
    layers: Vec<PointLayer>,
    projection: Linear,
    final_norm: Option<LayerNorm>,
    config: PointNetConfig,
}

impl PointNetEncoder {
    /// Builds the encoder's parameters under `vb`.
    pub fn new(vb: &VarBuilder, config: PointNetConfig) -> Result<Self> {
        let widths = config.layer_widths();
        if config.in_channels == 0
            || config.out_dim == 0
            || widths.is_empty()
            || widths.contains(&0)
            || (config.variant == PointNetVariant::XyzRgb && widths.len() < 2)
        {
            return Err(PointCloudError::InvalidParameter {
                what: "PointNet config",
                reason: format!(
                    "in_channels {}, out_dim {} and widths {widths:?} must be positive \
                     (XYZRGB needs at least two widths)",
                    config.in_channels, config.out_dim
                ),
            });
        }
        let mlp = vb.pp("mlp");
        let mut layers = Vec::new();
        let mut c = config.in_channels;
        for (i, &w) in widths.iter().enumerate() {
            let last_plain = config.variant == PointNetVariant::XyzRgb && i == widths.len() - 1;
            let linear = Linear::new(&mlp.pp(3 * i), c, w)?;
            let norm = if config.use_layernorm && !last_plain {
                Some(LayerNorm::new(&mlp.pp(3 * i + 1), w)?)
            } else {
                None
            };
            layers.push(PointLayer {
                linear,
                norm,
                relu: !last_plain,
            });
            c = w;
        }
        let fp = vb.pp("final_projection");
        let projection = Linear::new(&fp.pp(0), c, config.out_dim)?;
        let final_norm = if config.final_norm {
            Some(LayerNorm::new(&fp.pp(1), config.out_dim)?)
        } else {
            None
        };
        Ok(Self {
            layers,
            projection,
            final_norm,
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PointNetConfig {
        &self.config
    }

    /// Per-point features before the max-pool: `[B, N, C]` → `[B, N, hidden]`.
    pub fn point_features(&self, points: &Tensor) -> Result<Tensor> {
        let dims = points.dims();
        if dims.len() != 3 || dims[2] != self.config.in_channels || dims[1] == 0 {
            return Err(PointCloudError::InvalidParameter {
                what: "PointNet input",
                reason: format!(
                    "expected [B, N ≥ 1, {}] points, got {:?}",
                    self.config.in_channels, dims
                ),
            });
        }
        let mut h = points.clone();
        for layer in &self.layers {
            if let (Some(norm), true, Some(bias)) = (&layer.norm, layer.relu, layer.linear.bias()) {
                // Linear → LayerNorm → ReLU as one op, tile by tile in cache: the same forward
                // values as the three ops, and a backward pass without the intermediate arrays
                // (docs/benchmarks.md, "Training throughput").
                h = h.linear_layer_norm_relu(
                    &layer.linear.weight().value(),
                    &bias.value(),
                    &norm.weight().value(),
                    &norm.bias().value(),
                    norm.eps(),
                )?;
                continue;
            }
            h = layer.linear.forward(&h)?;
            if let Some(norm) = &layer.norm {
                h = norm.forward(&h)?;
            }
            if layer.relu {
                h = h.relu()?;
            }
        }
        Ok(h)
    }
}

impl PointCloudEncoder for PointNetEncoder {
    fn encode(&self, points: &Tensor) -> Result<Tensor> {
        let pooled = self.point_features(points)?.max(1, false)?;
        let mut out = self.projection.forward(&pooled)?;
        if let Some(norm) = &self.final_norm {
            out = norm.forward(&out)?;
        }
        Ok(out)
    }

    fn in_channels(&self) -> usize {
        self.config.in_channels
    }

    fn out_dim(&self) -> usize {
        self.config.out_dim
    }
}

/// DP3's state MLP: `Linear(state, 64) → ReLU → Linear(64, 64)`, no final activation.
///
/// Parameters `0.weight`, `0.bias`, `2.weight`, `2.bias` under the builder's prefix (DP3:
/// `obs_encoder.state_mlp`).
pub struct StateMlp {
    first: Linear,
    second: Linear,
}

impl StateMlp {
    /// A state MLP `state_dim → hidden → out` (DP3: hidden = out = 64).
    pub fn new(vb: &VarBuilder, state_dim: usize, hidden: usize, out: usize) -> Result<Self> {
        if state_dim == 0 || hidden == 0 || out == 0 {
            return Err(PointCloudError::InvalidParameter {
                what: "state MLP",
                reason: format!("sizes must be positive, got {state_dim}→{hidden}→{out}"),
            });
        }
        Ok(Self {
            first: Linear::new(&vb.pp(0), state_dim, hidden)?,
            second: Linear::new(&vb.pp(2), hidden, out)?,
        })
    }

    /// `[B, state_dim]` → `[B, out]`.
    pub fn forward(&self, state: &Tensor) -> Result<Tensor> {
        Ok(self.second.forward(&self.first.forward(state)?.relu()?)?)
    }
}

/// Stacks clouds of equal size into one `[B, N, 3]` (or `[B, N, 6]` with `colors`) tensor.
pub fn clouds_to_tensor(clouds: &[&PointCloud], colors: bool) -> Result<Tensor> {
    let Some(first) = clouds.first() else {
        return Err(PointCloudError::InvalidParameter {
            what: "point-cloud batch",
            reason: "no clouds given".into(),
        });
    };
    let n = first.len();
    let c = if colors { 6 } else { 3 };
    let mut data = Vec::with_capacity(clouds.len() * n * c);
    for (i, cloud) in clouds.iter().enumerate() {
        if cloud.len() != n {
            return Err(CloudError::LengthMismatch {
                what: if i == 0 {
                    "cloud 0"
                } else {
                    "a cloud of the batch"
                },
                expected: n,
                got: cloud.len(),
            }
            .into());
        }
        cloud.validate()?;
        if colors {
            let flat = cloud
                .xyzrgb_flat()
                .ok_or(PointCloudError::InvalidParameter {
                    what: "point-cloud batch",
                    reason: format!("cloud {i} has no colours but an XYZRGB tensor was asked for"),
                })?;
            data.extend_from_slice(&flat);
        } else {
            data.extend_from_slice(&cloud.xyz_flat());
        }
    }
    Ok(Tensor::from_vec(data, &[clouds.len(), n, c])?)
}
