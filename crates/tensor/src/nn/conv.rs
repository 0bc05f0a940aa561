//! Convolution layers: Conv1d, ConvTranspose1d, Conv2d.

use crate::error::{Result, arg_err};
use crate::nn::Module;
use crate::param::{Init, Param, VarBuilder};
use crate::tensor::Tensor;

/// Kernel, stride, padding and bias of a convolution layer (PyTorch's defaults: stride 1,
/// padding 0, bias on).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvConfig {
    /// Stride (both axes for Conv2d).
    pub stride: usize,
    /// Zero padding on each side (both axes for Conv2d).
    pub padding: usize,
    /// Whether the layer has a bias.
    pub bias: bool,
}

impl Default for ConvConfig {
    fn default() -> ConvConfig {
        ConvConfig {
            stride: 1,
            padding: 0,
            bias: true,
        }
    }
}

fn uniform_bias(vb: &VarBuilder, n: usize, fan_in: usize, bias: bool) -> Result<Option<Param>> {
    if !bias {
        return Ok(None);
    }
    let b = if fan_in == 0 {
        0.0
    } else {
        1.0 / (fan_in as f32).sqrt()
    };
    Ok(Some(vb.param(
        "bias",
        &[n],
        Init::Uniform { lo: -b, hi: b },
    )?))
}

fn check(op: &'static str, cin: usize, cout: usize, k: usize, cfg: &ConvConfig) -> Result<()> {
    if cin == 0 || cout == 0 || k == 0 || cfg.stride == 0 {
        return arg_err(
            op,
            format!(
                "channels ({cin} → {cout}), kernel ({k}) and stride ({}) must be positive",
                cfg.stride
            ),
        );
    }
    Ok(())
}

/// 1-D convolution (PyTorch `nn.Conv1d`, groups 1): `[B, Cin, L] → [B, Cout, L']`.
///
/// Parameters `weight` `[Cout, Cin, K]` and `bias` `[Cout]`, initialised as PyTorch does
/// (uniform ±1/√(Cin·K) for both).
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, nn::{Conv1d, ConvConfig, Module}};
/// let store = ParamStore::new(0);
/// let conv = Conv1d::new(&store.root().pp("c"), 4, 8, 5, ConvConfig { padding: 2, ..Default::default() }).unwrap();
/// assert_eq!(conv.forward(&Tensor::zeros(&[2, 4, 16]).unwrap()).unwrap().dims(), &[2, 8, 16]);
/// ```
#[derive(Clone, Debug)]
pub struct Conv1d {
    weight: Param,
    bias: Option<Param>,
    cfg: ConvConfig,
}

impl Conv1d {
    /// A Conv1d from `cin` to `cout` channels with kernel size `k`.
    pub fn new(
        vb: &VarBuilder,
        cin: usize,
        cout: usize,
        k: usize,
        cfg: ConvConfig,
    ) -> Result<Conv1d> {
        check("Conv1d", cin, cout, k, &cfg)?;
        let fan_in = cin * k;
        let weight = vb.param(
            "weight",
            &[cout, cin, k],
            Init::KaimingUniformDefault { fan_in },
        )?;
        let bias = uniform_bias(vb, cout, fan_in, cfg.bias)?;
        Ok(Conv1d { weight, bias, cfg })
    }

    /// The weight `[Cout, Cin, K]`.
    pub fn weight(&self) -> &Param {
        &self.weight
    }

    /// The bias `[Cout]`, if any.
    pub fn bias(&self) -> Option<&Param> {
        self.bias.as_ref()
    }

    /// Stride, padding and bias.
    pub fn config(&self) -> &ConvConfig {
        &self.cfg
    }
}

impl Module for Conv1d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let b = self.bias.as_ref().map(|b| b.value());
        x.conv1d(
            &self.weight.value(),
            b.as_ref(),
            self.cfg.stride,
            self.cfg.padding,
        )
    }
}

/// 1-D transposed convolution (PyTorch `nn.ConvTranspose1d`, groups 1, dilation 1):
/// `[B, Cin, L] → [B, Cout, (L − 1)·stride − 2·padding + K + output_padding]`.
///
/// Parameters `weight` `[Cin, Cout, K]` and `bias` `[Cout]`, initialised as PyTorch does:
/// its fan-in is computed from the weight's second dimension, so both are uniform
/// ±1/√(Cout·K).
#[derive(Clone, Debug)]
pub struct ConvTranspose1d {
    weight: Param,
    bias: Option<Param>,
    cfg: ConvConfig,
    output_padding: usize,
}

impl ConvTranspose1d {
    /// A ConvTranspose1d from `cin` to `cout` channels with kernel size `k` (the U-Net's
    /// upsampler is `k = 4, stride 2, padding 1`).
    pub fn new(
        vb: &VarBuilder,
        cin: usize,
        cout: usize,
        k: usize,
        cfg: ConvConfig,
        output_padding: usize,
    ) -> Result<ConvTranspose1d> {
        check("ConvTranspose1d", cin, cout, k, &cfg)?;
        if output_padding >= cfg.stride {
            return arg_err(
                "ConvTranspose1d",
                format!(
                    "output_padding {output_padding} must be smaller than the stride {}",
                    cfg.stride
                ),
            );
        }
        let fan_in = cout * k;
        let weight = vb.param(
            "weight",
            &[cin, cout, k],
            Init::KaimingUniformDefault { fan_in },
        )?;
        let bias = uniform_bias(vb, cout, fan_in, cfg.bias)?;
        Ok(ConvTranspose1d {
            weight,
            bias,
            cfg,
            output_padding,
        })
    }

    /// The weight `[Cin, Cout, K]`.
    pub fn weight(&self) -> &Param {
        &self.weight
    }

    /// The bias `[Cout]`, if any.
    pub fn bias(&self) -> Option<&Param> {
        self.bias.as_ref()
    }
}

impl Module for ConvTranspose1d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let b = self.bias.as_ref().map(|b| b.value());
        x.conv_transpose1d(
            &self.weight.value(),
            b.as_ref(),
            self.cfg.stride,
            self.cfg.padding,
            self.output_padding,
        )
    }
}

/// 2-D convolution (PyTorch `nn.Conv2d`, groups 1, dilation 1, square kernel, the same
/// stride and padding on both axes): `[B, Cin, H, W] → [B, Cout, H', W']`.
///
/// Parameters `weight` `[Cout, Cin, k, k]` and `bias` `[Cout]`, by default initialised as
/// PyTorch does (uniform ±1/√(Cin·k²)); [`Conv2d::with_init`] takes another weight init (the
/// ResNet uses Kaiming-normal with fan-out).
#[derive(Clone, Debug)]
pub struct Conv2d {
    weight: Param,
    bias: Option<Param>,
    cfg: ConvConfig,
}

impl Conv2d {
    /// A Conv2d from `cin` to `cout` channels with a `k × k` kernel.
    pub fn new(
        vb: &VarBuilder,
        cin: usize,
        cout: usize,
        k: usize,
        cfg: ConvConfig,
    ) -> Result<Conv2d> {
        Conv2d::with_init(
            vb,
            cin,
            cout,
            k,
            cfg,
            Init::KaimingUniformDefault {
                fan_in: cin * k * k,
            },
        )
    }

    /// A Conv2d with a chosen weight initialisation (the bias, if any, keeps PyTorch's).
    pub fn with_init(
        vb: &VarBuilder,
        cin: usize,
        cout: usize,
        k: usize,
        cfg: ConvConfig,
        init: Init,
    ) -> Result<Conv2d> {
        check("Conv2d", cin, cout, k, &cfg)?;
        let weight = vb.param("weight", &[cout, cin, k, k], init)?;
        let bias = uniform_bias(vb, cout, cin * k * k, cfg.bias)?;
        Ok(Conv2d { weight, bias, cfg })
    }

    /// The weight `[Cout, Cin, k, k]`.
    pub fn weight(&self) -> &Param {
        &self.weight
    }

    /// The bias `[Cout]`, if any.
    pub fn bias(&self) -> Option<&Param> {
        self.bias.as_ref()
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.weight.shape()[0]
    }
}

impl Module for Conv2d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let b = self.bias.as_ref().map(|b| b.value());
        x.conv2d(
            &self.weight.value(),
            b.as_ref(),
            self.cfg.stride,
            self.cfg.padding,
        )
    }
}
