//! ResNet-18 in torchvision's layout, with BatchNorm or GroupNorm.

use crate::error::{Result, arg_err};
use crate::nn::{BatchNorm2d, Conv2d, ConvConfig, GroupNorm, Linear, Mode, Module, ModuleT};
use crate::param::{Init, VarBuilder};
use crate::tensor::Tensor;

/// Which normalisation the ResNet uses after each convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResNetNorm {
    /// BatchNorm2d (torchvision).
    BatchNorm,
    /// GroupNorm with `channels / channels_per_group` groups. Diffusion Policy (via robomimic)
    /// replaces every BatchNorm of its image encoder by GroupNorm with C/16 groups:
    /// `channels_per_group = 16`.
    GroupNorm {
        /// Channels per group (16 in Diffusion Policy).
        channels_per_group: usize,
    },
}

/// ResNet-18 settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResNetConfig {
    /// Input channels (3 for RGB).
    pub in_channels: usize,
    /// Channels of the first stage; the four stages have w, 2w, 4w, 8w (64 in torchvision).
    pub base_width: usize,
    /// Normalisation layers.
    pub norm: ResNetNorm,
    /// Output classes of the final `fc` layer after global average pooling; `None` builds no
    /// `fc` (robomimic's `ResNet18Conv`).
    pub num_classes: Option<usize>,
}

impl Default for ResNetConfig {
    fn default() -> ResNetConfig {
        ResNetConfig {
            in_channels: 3,
            base_width: 64,
            norm: ResNetNorm::BatchNorm,
            num_classes: None,
        }
    }
}

enum Norm {
    Batch(BatchNorm2d),
    Group(GroupNorm),
}

impl Norm {
    fn new(vb: &VarBuilder, c: usize, kind: ResNetNorm) -> Result<Norm> {
        Ok(match kind {
            ResNetNorm::BatchNorm => Norm::Batch(BatchNorm2d::new(vb, c)?),
            ResNetNorm::GroupNorm { channels_per_group } => {
                if channels_per_group == 0 || !c.is_multiple_of(channels_per_group) {
                    return arg_err(
                        "ResNet18",
                        format!("{c} channels do not split into groups of {channels_per_group}"),
                    );
                }
                Norm::Group(GroupNorm::new(vb, c / channels_per_group, c)?)
            }
        })
    }

    fn forward_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        match self {
            Norm::Batch(b) => b.forward_t(x, mode),
            Norm::Group(g) => g.forward(x),
        }
    }

    /// `relu(self.forward_t(x, mode))`; BatchNorm in training fuses the two.
    fn forward_relu_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        match self {
            Norm::Batch(b) => b.forward_relu_t(x, mode),
            Norm::Group(g) => g.forward(x)?.relu(),
        }
    }
}

fn conv(
    vb: &VarBuilder,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    padding: usize,
) -> Result<Conv2d> {
    // torchvision: kaiming_normal_(mode="fan_out", nonlinearity="relu"), no bias.
    Conv2d::with_init(
        vb,
        cin,
        cout,
        k,
        ConvConfig {
            stride,
            padding,
            bias: false,
        },
        Init::KaimingNormalRelu { fan: cout * k * k },
    )
}

struct BasicBlock {
    conv1: Conv2d,
    bn1: Norm,
    conv2: Conv2d,
    bn2: Norm,
    downsample: Option<(Conv2d, Norm)>,
}

impl BasicBlock {
    fn new(
        vb: &VarBuilder,
        cin: usize,
        cout: usize,
        stride: usize,
        norm: ResNetNorm,
    ) -> Result<BasicBlock> {
        // Creation order = torchvision's state-dict order: conv1, bn1, conv2, bn2, downsample.
        let conv1 = conv(&vb.pp("conv1"), cin, cout, 3, stride, 1)?;
        let bn1 = Norm::new(&vb.pp("bn1"), cout, norm)?;
        let conv2 = conv(&vb.pp("conv2"), cout, cout, 3, 1, 1)?;
        let bn2 = Norm::new(&vb.pp("bn2"), cout, norm)?;
        let downsample = if stride != 1 || cin != cout {
            let d = vb.pp("downsample");
            Some((
                conv(&d.pp(0), cin, cout, 1, stride, 0)?,
                Norm::new(&d.pp(1), cout, norm)?,
            ))
        } else {
            None
        };
        Ok(BasicBlock {
            conv1,
            bn1,
            conv2,
            bn2,
            downsample,
        })
    }

    fn forward_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        let h = self.bn1.forward_relu_t(&self.conv1.forward(x)?, mode)?;
        let h = self.bn2.forward_t(&self.conv2.forward(&h)?, mode)?;
        let identity = match &self.downsample {
            Some((c, n)) => n.forward_t(&c.forward(x)?, mode)?,
            None => x.clone(),
        };
        h.add_relu(&identity)
    }
}

/// ResNet-18 (He et al. 2016) with torchvision's module layout, so parameter names match
/// `torchvision.models.resnet18().state_dict()`: `conv1`, `bn1`, `layer1.0.conv1`, …,
/// `layer2.0.downsample.0`, …, `layer4.1.bn2`, and `fc` when `num_classes` is set.
///
/// Stem: 7×7 conv stride 2 → norm → ReLU → 3×3 max-pool stride 2; four stages of two basic
/// blocks (w, 2w, 4w, 8w channels, stride 2 from the second stage on). Convolutions have no
/// bias and Kaiming-normal (fan-out) weights; norms start at γ = 1, β = 0.
///
/// [`ResNet18::features`] returns the last feature map `[B, 8w, h, w]` (for 84×84 inputs
/// 3×3, for 224×224 7×7); `forward_t` pools it globally and applies `fc` if present.
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, nn::{Mode, ResNet18, ResNetConfig, ResNetNorm}};
/// let store = ParamStore::new(0);
/// let cfg = ResNetConfig { base_width: 8, norm: ResNetNorm::GroupNorm { channels_per_group: 4 }, ..Default::default() };
/// let net = ResNet18::new(&store.root(), cfg).unwrap();
/// let f = net.features(&Tensor::zeros(&[1, 3, 84, 84]).unwrap(), Mode::Eval).unwrap();
/// assert_eq!(f.dims(), &[1, 64, 3, 3]);
/// assert_eq!(ResNet18::feature_map_size(84, 84), (3, 3));
/// assert!(store.get("layer4.1.bn2.weight").is_some());
/// ```
pub struct ResNet18 {
    conv1: Conv2d,
    bn1: Norm,
    layers: Vec<Vec<BasicBlock>>,
    fc: Option<Linear>,
    cfg: ResNetConfig,
}

impl std::fmt::Debug for ResNet18 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ResNet18({:?})", self.cfg)
    }
}

impl ResNet18 {
    /// Builds the network under `vb`'s prefix.
    pub fn new(vb: &VarBuilder, cfg: ResNetConfig) -> Result<ResNet18> {
        if cfg.in_channels == 0 || cfg.base_width == 0 {
            return arg_err("ResNet18", "in_channels and base_width must be positive");
        }
        let w = cfg.base_width;
        let conv1 = conv(&vb.pp("conv1"), cfg.in_channels, w, 7, 2, 3)?;
        let bn1 = Norm::new(&vb.pp("bn1"), w, cfg.norm)?;
        let mut layers = Vec::new();
        let mut cin = w;
        for (i, mult) in [1usize, 2, 4, 8].into_iter().enumerate() {
            let cout = w * mult;
            let stride = if i == 0 { 1 } else { 2 };
            let lv = vb.pp(format!("layer{}", i + 1));
            let blocks = vec![
                BasicBlock::new(&lv.pp(0), cin, cout, stride, cfg.norm)?,
                BasicBlock::new(&lv.pp(1), cout, cout, 1, cfg.norm)?,
            ];
            layers.push(blocks);
            cin = cout;
        }
        let fc = match cfg.num_classes {
            Some(n) => Some(Linear::new(&vb.pp("fc"), 8 * w, n)?),
            None => None,
        };
        Ok(ResNet18 {
            conv1,
            bn1,
            layers,
            fc,
            cfg,
        })
    }

    /// The settings.
    pub fn config(&self) -> &ResNetConfig {
        &self.cfg
    }

    /// Channels of the last feature map (8·base_width).
    pub fn out_channels(&self) -> usize {
        8 * self.cfg.base_width
    }

    /// The spatial size of the last feature map for an `h × w` input (five halvings:
    /// 224 → 7, 84 → 3).
    pub fn feature_map_size(h: usize, w: usize) -> (usize, usize) {
        let half = |n: usize| n.div_ceil(2);
        let f = |n: usize| half(half(half(half(half(n)))));
        (f(h), f(w))
    }

    /// The last feature map `[B, 8w, h', w']` before pooling.
    pub fn features(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        let mut h = self.bn1.forward_relu_t(&self.conv1.forward(x)?, mode)?;
        h = h.max_pool2d(3, 2, 1)?;
        for blocks in &self.layers {
            for b in blocks {
                h = b.forward_t(&h, mode)?;
            }
        }
        Ok(h)
    }
}

impl ModuleT for ResNet18 {
    /// Global average pooling of [`ResNet18::features`] (`[B, 8w]`), then `fc` if present.
    fn forward_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        let p = self.features(x, mode)?.global_avg_pool2d()?;
        match &self.fc {
            Some(fc) => fc.forward(&p),
            None => Ok(p),
        }
    }
}
