//! Normalisation layers: LayerNorm, GroupNorm, BatchNorm2d.

use crate::error::{Result, arg_err};
use crate::nn::{Mode, Module, ModuleT};
use crate::param::{Init, Param, ParamKind, VarBuilder};
use crate::tensor::Tensor;
use std::cell::Cell;

thread_local! {
    static RUNNING_STATS: Cell<bool> = const { Cell::new(true) };
}

/// Runs `f` with BatchNorm's running-statistics updates switched off on this thread: layers
/// in [`Mode::Train`] still normalise with batch statistics (and still record gradients), but
/// leave `running_mean`, `running_var` and `num_batches_tracked` as they are. Nests, and
/// restores the previous setting even if `f` panics.
///
/// Data-parallel training runs every shard but the first under it, so the buffers are updated
/// once per optimiser step, by one shard, in a fixed order: the result does not depend on how
/// the threads were scheduled.
pub fn without_running_stats<R>(f: impl FnOnce() -> R) -> R {
    crate::autograd::with_thread_flag(&RUNNING_STATS, false, f)
}

/// Whether BatchNorm layers in [`Mode::Train`] update their running statistics on this thread
/// (false inside [`without_running_stats`]).
pub fn running_stats_enabled() -> bool {
    RUNNING_STATS.with(|g| g.get())
}

/// Layer normalisation over the last dimension (PyTorch `nn.LayerNorm(d)`, eps 1e-5,
/// elementwise affine): parameters `weight` (ones) and `bias` (zeros), both `[d]`.
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, nn::{LayerNorm, Module}};
/// let store = ParamStore::new(0);
/// let ln = LayerNorm::new(&store.root().pp("ln"), 2).unwrap();
/// let y = ln.forward(&Tensor::from_vec(vec![1.0, 3.0], &[1, 2]).unwrap()).unwrap();
/// assert!((y.to_vec()[0] + 1.0).abs() < 1e-4 && (y.to_vec()[1] - 1.0).abs() < 1e-4);
/// ```
#[derive(Clone, Debug)]
pub struct LayerNorm {
    weight: Param,
    bias: Param,
    dim: usize,
    eps: f32,
}

impl LayerNorm {
    /// A LayerNorm over a last dimension of size `dim`.
    pub fn new(vb: &VarBuilder, dim: usize) -> Result<LayerNorm> {
        LayerNorm::with_eps(vb, dim, 1e-5)
    }

    /// A LayerNorm with a chosen ε.
    pub fn with_eps(vb: &VarBuilder, dim: usize, eps: f32) -> Result<LayerNorm> {
        if dim == 0 {
            return arg_err("LayerNorm", "the normalised dimension must be positive");
        }
        Ok(LayerNorm {
            weight: vb.param("weight", &[dim], Init::Ones)?,
            bias: vb.param("bias", &[dim], Init::Zeros)?,
            dim,
            eps,
        })
    }

    /// γ `[d]`.
    pub fn weight(&self) -> &Param {
        &self.weight
    }

    /// β `[d]`.
    pub fn bias(&self) -> &Param {
        &self.bias
    }

    /// ε, added to the variance.
    pub fn eps(&self) -> f32 {
        self.eps
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.layer_norm(
            &[self.dim],
            Some(&self.weight.value()),
            Some(&self.bias.value()),
            self.eps,
        )
    }
}

/// Group normalisation (PyTorch `nn.GroupNorm(groups, channels)`, eps 1e-5, affine):
/// parameters `weight` (ones) and `bias` (zeros), both `[C]`; input `[B, C, *]`.
#[derive(Clone, Debug)]
pub struct GroupNorm {
    weight: Param,
    bias: Param,
    groups: usize,
    eps: f32,
}

impl GroupNorm {
    /// A GroupNorm of `channels` channels in `groups` groups.
    pub fn new(vb: &VarBuilder, groups: usize, channels: usize) -> Result<GroupNorm> {
        if groups == 0 || channels == 0 || !channels.is_multiple_of(groups) {
            return arg_err(
                "GroupNorm",
                format!("{channels} channels do not split into {groups} groups"),
            );
        }
        Ok(GroupNorm {
            weight: vb.param("weight", &[channels], Init::Ones)?,
            bias: vb.param("bias", &[channels], Init::Zeros)?,
            groups,
            eps: 1e-5,
        })
    }

    /// γ `[C]`.
    pub fn weight(&self) -> &Param {
        &self.weight
    }

    /// β `[C]`.
    pub fn bias(&self) -> &Param {
        &self.bias
    }

    /// The number of groups.
    pub fn groups(&self) -> usize {
        self.groups
    }

    /// `mish(self.forward(x))` as one fused op ([`Tensor::group_norm_mish`]): equal to the
    /// two ops to rounding, one pass per group (the diffusion U-Net's conv block).
    pub fn forward_mish(&self, x: &Tensor) -> Result<Tensor> {
        x.group_norm_mish(
            self.groups,
            &self.weight.value(),
            &self.bias.value(),
            self.eps,
        )
    }

    /// [`GroupNorm::forward_mish`] followed by FiLM, `·scale + shift` per sample and channel
    /// (`[B, C]` or `[B, C, 1]`; no scale: shift only), as one fused op
    /// ([`Tensor::group_norm_mish_film`]).
    pub fn forward_mish_film(
        &self,
        x: &Tensor,
        scale: Option<&Tensor>,
        shift: &Tensor,
    ) -> Result<Tensor> {
        x.group_norm_mish_film(
            self.groups,
            &self.weight.value(),
            &self.bias.value(),
            self.eps,
            scale,
            shift,
        )
    }
}

impl Module for GroupNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.group_norm(
            self.groups,
            Some(&self.weight.value()),
            Some(&self.bias.value()),
            self.eps,
        )
    }
}

/// Batch normalisation over `[B, C, H, W]` (PyTorch `nn.BatchNorm2d(C)`, eps 1e-5,
/// momentum 0.1, affine, tracked running statistics).
///
/// State-dict names: `weight` (ones), `bias` (zeros), and the buffers `running_mean` (zeros),
/// `running_var` (ones) and `num_batches_tracked` (stored as `i64` in checkpoints).
///
/// In [`Mode::Train`] it normalises with the batch statistics (biased variance) and updates
/// `running_mean ← (1 − m)·running_mean + m·μ_B` and
/// `running_var ← (1 − m)·running_var + m·σ²_B·n/(n − 1)` (unbiased), exactly as PyTorch,
/// also under [`no_grad`](crate::no_grad). In [`Mode::Eval`] it uses the running statistics.
#[derive(Clone, Debug)]
pub struct BatchNorm2d {
    weight: Param,
    bias: Param,
    running_mean: Param,
    running_var: Param,
    num_batches_tracked: Param,
    momentum: f64,
    eps: f32,
}

impl BatchNorm2d {
    /// A BatchNorm2d over `channels` channels.
    pub fn new(vb: &VarBuilder, channels: usize) -> Result<BatchNorm2d> {
        if channels == 0 {
            return arg_err("BatchNorm2d", "the channel count must be positive");
        }
        let c = [channels];
        Ok(BatchNorm2d {
            weight: vb.batch_norm_tensor("weight", ParamKind::Trainable, &c, Init::Ones, false)?,
            bias: vb.batch_norm_tensor("bias", ParamKind::Trainable, &c, Init::Zeros, false)?,
            running_mean: vb.batch_norm_tensor(
                "running_mean",
                ParamKind::Buffer,
                &c,
                Init::Zeros,
                false,
            )?,
            running_var: vb.batch_norm_tensor(
                "running_var",
                ParamKind::Buffer,
                &c,
                Init::Ones,
                false,
            )?,
            num_batches_tracked: vb.batch_norm_tensor(
                "num_batches_tracked",
                ParamKind::Buffer,
                &[],
                Init::Zeros,
                true,
            )?,
            momentum: 0.1,
            eps: 1e-5,
        })
    }

    /// γ `[C]`.
    pub fn weight(&self) -> &Param {
        &self.weight
    }

    /// β `[C]`.
    pub fn bias(&self) -> &Param {
        &self.bias
    }

    /// The running mean buffer `[C]`.
    pub fn running_mean(&self) -> &Param {
        &self.running_mean
    }

    /// The running (unbiased) variance buffer `[C]`.
    pub fn running_var(&self) -> &Param {
        &self.running_var
    }

    /// The number of training batches seen.
    pub fn num_batches_tracked(&self) -> &Param {
        &self.num_batches_tracked
    }
}

impl BatchNorm2d {
    /// `relu(self.forward_t(x, mode))`, with the ReLU fused into the normalisation in training
    /// mode ([`Tensor::batch_norm_train_relu`]: the same values and gradients up to the sign of
    /// zeros, one pass less over the activation each way).
    pub fn forward_relu_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        match mode {
            Mode::Eval => self.forward_t(x, mode)?.relu(),
            Mode::Train => self.train_forward(x, true),
        }
    }

    /// Training mode: batch statistics, running statistics updated.
    fn train_forward(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        let (w, b) = (self.weight.value(), self.bias.value());
        let out = if relu {
            x.batch_norm_train_relu(Some(&w), Some(&b), self.eps)?
        } else {
            x.batch_norm_train(Some(&w), Some(&b), self.eps)?
        };
        if !running_stats_enabled() {
            return Ok(out.output);
        }
        let m = self.momentum;
        let blend = |buf: &Param, stat: &[f32]| -> Result<()> {
            let old = buf.detached();
            let new: Vec<f32> = old
                .data()
                .iter()
                .zip(stat)
                .map(|(&r, &s)| (m * s as f64 + (1.0 - m) * r as f64) as f32)
                .collect();
            buf.set_data(new)
        };
        blend(&self.running_mean, &out.mean)?;
        blend(&self.running_var, &out.var_unbiased)?;
        let n = self.num_batches_tracked.detached().item()? + 1.0;
        self.num_batches_tracked.set_data(vec![n])?;
        Ok(out.output)
    }
}

impl ModuleT for BatchNorm2d {
    fn forward_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        match mode {
            Mode::Eval => {
                let (w, b) = (self.weight.value(), self.bias.value());
                x.batch_norm_eval(
                    &self.running_mean.detached(),
                    &self.running_var.detached(),
                    Some(&w),
                    Some(&b),
                    self.eps,
                )
            }
            Mode::Train => self.train_forward(x, false),
        }
    }
}
