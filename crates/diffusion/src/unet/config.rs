//! The U-Net's configuration, its parameter names (Diffusion Policy's state-dict names) and
//! shapes, and the model summary.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::error::{DiffusionError, Result};

/// How the condition modulates a residual block (FiLM, Perez et al. 2018).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilmMode {
    /// `h · scale + bias`, scale and bias from one Linear with 2·C outputs (scale first).
    /// Diffusion Policy's `cond_predict_scale = True`, DP3's `condition_type = "film"`; every
    /// shipped config uses it.
    #[default]
    ScaleBias,
    /// `h + bias` (Diffusion Policy's class default, DP3's `"add"`).
    Bias,
}

/// Configuration of [`crate::unet::ConditionalUnet1D`] and [`crate::unet::PackedUnet`].
///
/// Defaults are DP3's (`config/dp3.yaml`): down_dims [512, 1024, 2048], kernel 5, step embedding
/// 128, GroupNorm(8), FiLM with scale and bias, one output per action number.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnetConfig {
    /// Da, the action size (input channels; DP's `input_dim`).
    pub action_dim: usize,
    /// Size of the observation condition (DP's `global_cond_dim`, To·Do; 256 for PoCoDP3 and
    /// DP3); may be 0 for an unconditional model.
    pub global_cond_dim: usize,
    /// Channels of each level (DP's `down_dims`).
    pub down_dims: Vec<usize>,
    /// Kernel size of the residual blocks' convolutions (odd, so padding k/2 keeps the length).
    pub kernel_size: usize,
    /// Size of the sinusoidal step embedding (DP's `diffusion_step_embed_dim`; even, ≥ 4).
    pub step_embed_dim: usize,
    /// GroupNorm groups (8 in DP/DP3); every channel count must be divisible by it.
    pub n_groups: usize,
    /// FiLM with scale and bias, or bias only.
    pub film: FilmMode,
    /// Output channels per action number: 1 for DP/DP3, 2 for the reference-guided generator's
    /// two heads (`[Â_ref, ε̂]`). Parameter names do not depend on it.
    pub output_multiplier: usize,
}

impl Default for UnetConfig {
    fn default() -> Self {
        Self {
            action_dim: 10,
            global_cond_dim: 256,
            down_dims: vec![512, 1024, 2048],
            kernel_size: 5,
            step_embed_dim: 128,
            n_groups: 8,
            film: FilmMode::ScaleBias,
            output_multiplier: 1,
        }
    }
}

/// One named parameter: its state-dict name and shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParamSpec {
    /// Diffusion Policy's state-dict name, e.g. `down_modules.0.0.blocks.0.block.0.weight`.
    pub name: String,
    /// Its shape, PyTorch layout (`[out, in, k]` for Conv1d, `[in, out, k]` for ConvTranspose1d).
    pub shape: Vec<usize>,
}

/// The channel layout of one residual block and the name prefix of its parameters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct BlockSpec {
    pub prefix: String,
    pub in_channels: usize,
    pub out_channels: usize,
}

impl UnetConfig {
    /// Checks every field, naming the offending one.
    pub fn validate(&self) -> Result<()> {
        let fail = |reason: String| {
            Err(DiffusionError::InvalidConfig {
                what: "UnetConfig",
                reason,
            })
        };
        if self.action_dim == 0 {
            return fail("action_dim must be at least 1".into());
        }
        if self.down_dims.is_empty() {
            return fail("down_dims must name at least one level".into());
        }
        if self.n_groups == 0 {
            return fail("n_groups must be at least 1".into());
        }
        if let Some(d) = self
            .down_dims
            .iter()
            .find(|&&d| d == 0 || !d.is_multiple_of(self.n_groups))
        {
            return fail(format!(
                "down_dims entry {d} must be a positive multiple of n_groups = {}",
                self.n_groups
            ));
        }
        if self.kernel_size == 0 || self.kernel_size.is_multiple_of(2) {
            return fail(format!(
                "kernel_size = {} must be odd (padding k/2 keeps the length)",
                self.kernel_size
            ));
        }
        if self.step_embed_dim < 4 || !self.step_embed_dim.is_multiple_of(2) {
            return fail(format!(
                "step_embed_dim = {} must be even and at least 4",
                self.step_embed_dim
            ));
        }
        if self.output_multiplier == 0 {
            return fail("output_multiplier must be at least 1".into());
        }
        Ok(())
    }

    /// The number of levels (entries of `down_dims`).
    pub fn levels(&self) -> usize {
        self.down_dims.len()
    }

    /// The width of the vector every block is conditioned on: step embedding + observation.
    pub fn cond_dim(&self) -> usize {
        self.step_embed_dim + self.global_cond_dim
    }

    /// Output channels: `action_dim · output_multiplier`.
    pub fn output_dim(&self) -> usize {
        self.action_dim * self.output_multiplier
    }

    /// Fails unless the horizon survives the `levels − 1` halvings and doublings exactly.
    pub fn check_horizon(&self, horizon: usize) -> Result<()> {
        let factor = 1usize << (self.levels().saturating_sub(1));
        if horizon == 0 || !horizon.is_multiple_of(factor) {
            return Err(DiffusionError::Shape {
                op: "ConditionalUnet1D",
                expected: format!(
                    "a horizon divisible by 2^(levels − 1) = {factor} ({} levels: the length is \
                     halved {} times and doubled back)",
                    self.levels(),
                    self.levels() - 1
                ),
                got: format!("horizon {horizon}"),
            });
        }
        Ok(())
    }

    /// `(dim_in, dim_out)` of each down level: `[Da] + down_dims` zipped with `down_dims`.
    pub(crate) fn level_dims(&self) -> Vec<(usize, usize)> {
        let mut all = vec![self.action_dim];
        all.extend(&self.down_dims);
        all.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// The residual blocks in forward order: down levels (2 each), mid (2), up levels (2 each).
    pub(crate) fn blocks(&self) -> Vec<BlockSpec> {
        let block = |prefix: String, in_channels, out_channels| BlockSpec {
            prefix,
            in_channels,
            out_channels,
        };
        let dims = self.level_dims();
        let mut blocks = Vec::new();
        for (i, &(dim_in, dim_out)) in dims.iter().enumerate() {
            blocks.push(block(format!("down_modules.{i}.0"), dim_in, dim_out));
            blocks.push(block(format!("down_modules.{i}.1"), dim_out, dim_out));
        }
        let mid = *self.down_dims.last().unwrap_or(&0);
        blocks.push(block("mid_modules.0".into(), mid, mid));
        blocks.push(block("mid_modules.1".into(), mid, mid));
        for (i, &(dim_in, dim_out)) in dims[1..].iter().rev().enumerate() {
            blocks.push(block(format!("up_modules.{i}.0"), 2 * dim_out, dim_in));
            blocks.push(block(format!("up_modules.{i}.1"), dim_in, dim_in));
        }
        blocks
    }

    /// FiLM outputs of a block with `channels` output channels.
    pub(crate) fn film_width(&self, channels: usize) -> usize {
        match self.film {
            FilmMode::ScaleBias => 2 * channels,
            FilmMode::Bias => channels,
        }
    }

    /// Every parameter with its Diffusion Policy state-dict name and PyTorch shape, in forward
    /// order.
    pub fn parameter_specs(&self) -> Vec<ParamSpec> {
        let mut specs = Vec::new();
        let mut push = |name: String, shape: Vec<usize>| specs.push(ParamSpec { name, shape });
        let d = self.step_embed_dim;
        push("diffusion_step_encoder.1.weight".into(), vec![4 * d, d]);
        push("diffusion_step_encoder.1.bias".into(), vec![4 * d]);
        push("diffusion_step_encoder.3.weight".into(), vec![d, 4 * d]);
        push("diffusion_step_encoder.3.bias".into(), vec![d]);
        let k = self.kernel_size;
        let conv_block = |push: &mut dyn FnMut(String, Vec<usize>), p: &str, i, o, k| {
            push(format!("{p}.block.0.weight"), vec![o, i, k]);
            push(format!("{p}.block.0.bias"), vec![o]);
            push(format!("{p}.block.1.weight"), vec![o]);
            push(format!("{p}.block.1.bias"), vec![o]);
        };
        let blocks = self.blocks();
        let levels = self.levels();
        let dims = self.level_dims();
        let emit_block = |push: &mut dyn FnMut(String, Vec<usize>), b: &BlockSpec| {
            let p = &b.prefix;
            conv_block(
                push,
                &format!("{p}.blocks.0"),
                b.in_channels,
                b.out_channels,
                k,
            );
            conv_block(
                push,
                &format!("{p}.blocks.1"),
                b.out_channels,
                b.out_channels,
                k,
            );
            let film = self.film_width(b.out_channels);
            push(
                format!("{p}.cond_encoder.1.weight"),
                vec![film, self.cond_dim()],
            );
            push(format!("{p}.cond_encoder.1.bias"), vec![film]);
            if b.in_channels != b.out_channels {
                push(
                    format!("{p}.residual_conv.weight"),
                    vec![b.out_channels, b.in_channels, 1],
                );
                push(format!("{p}.residual_conv.bias"), vec![b.out_channels]);
            }
        };
        for (level, &(_, dim_out)) in dims.iter().enumerate() {
            emit_block(&mut push, &blocks[2 * level]);
            emit_block(&mut push, &blocks[2 * level + 1]);
            if level + 1 < levels {
                push(
                    format!("down_modules.{level}.2.conv.weight"),
                    vec![dim_out, dim_out, 3],
                );
                push(format!("down_modules.{level}.2.conv.bias"), vec![dim_out]);
            }
        }
        emit_block(&mut push, &blocks[2 * levels]);
        emit_block(&mut push, &blocks[2 * levels + 1]);
        for (up, &(dim_in, _)) in dims[1..].iter().rev().enumerate() {
            emit_block(&mut push, &blocks[2 * levels + 2 + 2 * up]);
            emit_block(&mut push, &blocks[2 * levels + 3 + 2 * up]);
            push(
                format!("up_modules.{up}.2.conv.weight"),
                vec![dim_in, dim_in, 4],
            );
            push(format!("up_modules.{up}.2.conv.bias"), vec![dim_in]);
        }
        let c0 = self.down_dims[0];
        conv_block(&mut push, "final_conv.0", c0, c0, k);
        push("final_conv.1.weight".into(), vec![self.output_dim(), c0, 1]);
        push("final_conv.1.bias".into(), vec![self.output_dim()]);
        specs
    }

    /// The total number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.parameter_specs()
            .iter()
            .map(|s| s.shape.iter().product::<usize>())
            .sum()
    }

    /// A model summary: the configuration, parameters per part and the total.
    pub fn summary(&self) -> UnetSummary {
        let mut parts: Vec<(String, usize)> = Vec::new();
        for spec in self.parameter_specs() {
            let mut segments = spec.name.split('.');
            let head = segments.next().unwrap_or_default();
            let part = match head {
                "down_modules" | "up_modules" => {
                    format!("{head}.{}", segments.next().unwrap_or_default())
                }
                other => other.to_string(),
            };
            let n: usize = spec.shape.iter().product();
            match parts.last_mut() {
                Some((name, count)) if *name == part => *count += n,
                _ => parts.push((part, n)),
            }
        }
        UnetSummary {
            config: self.clone(),
            total: parts.iter().map(|(_, n)| n).sum(),
            parts,
        }
    }
}

/// Parameter counts of a U-Net, per part and in total; `Display` prints a table.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnetSummary {
    /// The configuration summarised.
    pub config: UnetConfig,
    /// `(part, parameters)`: the step encoder, each down/up level, the mid blocks, the final
    /// convolution.
    pub parts: Vec<(String, usize)>,
    /// All parameters.
    pub total: usize,
}

impl fmt::Display for UnetSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.config;
        writeln!(
            f,
            "ConditionalUnet1D: down_dims {:?}, kernel {}, step embedding {}, condition {} \
             (+{} step) , FiLM {:?}, Da {} × {} outputs",
            c.down_dims,
            c.kernel_size,
            c.step_embed_dim,
            c.global_cond_dim,
            c.step_embed_dim,
            c.film,
            c.action_dim,
            c.output_multiplier
        )?;
        for (part, n) in &self.parts {
            writeln!(f, "  {part:<24} {n:>13}")?;
        }
        write!(
            f,
            "  {:<24} {:>13} ({:.2} M)",
            "total",
            self.total,
            self.total as f64 / 1e6
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dp3(action_dim: usize) -> UnetConfig {
        UnetConfig {
            action_dim,
            ..UnetConfig::default()
        }
    }

    #[test]
    fn dp3_sized_unet_has_the_analytic_255_07_million_parameters() {
        // docs/design.md §6 (analytic) and bench/torch_unet.py count (PyTorch):
        // 255,074,436 at Da = 4 and 255,153,306 at Da = 26.
        assert_eq!(dp3(4).parameter_count(), 255_074_436);
        assert_eq!(dp3(26).parameter_count(), 255_153_306);
        let low_dim = UnetConfig {
            action_dim: 2,
            global_cond_dim: 40,
            down_dims: vec![256, 512, 1024],
            step_embed_dim: 256,
            ..UnetConfig::default()
        };
        // DP low-dim Push-T: 65.78 M (analytic, docs/design.md §6), 65,783,298 (PyTorch).
        assert_eq!(low_dim.parameter_count(), 65_783_298);
    }

    #[test]
    fn parameter_names_are_diffusion_policys_state_dict_names() {
        let names: Vec<String> = dp3(4)
            .parameter_specs()
            .into_iter()
            .map(|s| s.name)
            .collect();
        for expected in [
            "diffusion_step_encoder.1.weight",
            "down_modules.0.0.blocks.0.block.0.weight",
            "down_modules.0.0.blocks.1.block.1.bias",
            "down_modules.0.0.cond_encoder.1.weight",
            "down_modules.0.0.residual_conv.weight",
            "down_modules.0.2.conv.weight",
            "down_modules.1.2.conv.bias",
            "mid_modules.1.cond_encoder.1.bias",
            "up_modules.0.0.residual_conv.weight",
            "up_modules.1.2.conv.weight",
            "final_conv.0.block.0.weight",
            "final_conv.1.bias",
        ] {
            assert!(names.iter().any(|n| n == expected), "missing {expected}");
        }
        // The last level has no downsample, the first has no skip consumer, no up level 2.
        assert!(!names.iter().any(|n| n.starts_with("down_modules.2.2")));
        assert!(!names.iter().any(|n| n.starts_with("up_modules.2")));
        assert!(
            !names
                .iter()
                .any(|n| n.starts_with("down_modules.0.1.residual_conv"))
        );
        let unique: std::collections::BTreeSet<_> = names.iter().collect();
        assert_eq!(unique.len(), names.len());
    }

    #[test]
    fn summary_parts_add_up_to_the_total() {
        let summary = dp3(4).summary();
        assert_eq!(summary.total, 255_074_436);
        assert_eq!(
            summary.parts.iter().map(|p| p.1).sum::<usize>(),
            summary.total
        );
        let text = summary.to_string();
        assert!(text.contains("255.07 M"), "{text}");
        assert!(text.contains("mid_modules"));
    }

    #[test]
    fn horizon_must_survive_the_halvings() {
        let c = dp3(4);
        assert!(c.check_horizon(16).is_ok());
        let err = c.check_horizon(10).unwrap_err().to_string();
        assert!(err.contains("divisible by 2^(levels − 1) = 4"), "{err}");
        let one_level = UnetConfig {
            down_dims: vec![64],
            ..c
        };
        assert!(one_level.check_horizon(7).is_ok());
    }

    #[test]
    fn invalid_configs_name_the_field() {
        let cases = [
            (
                UnetConfig {
                    down_dims: vec![],
                    ..dp3(4)
                },
                "down_dims",
            ),
            (
                UnetConfig {
                    down_dims: vec![12],
                    ..dp3(4)
                },
                "n_groups",
            ),
            (
                UnetConfig {
                    kernel_size: 4,
                    ..dp3(4)
                },
                "kernel_size",
            ),
            (
                UnetConfig {
                    step_embed_dim: 3,
                    ..dp3(4)
                },
                "step_embed_dim",
            ),
            (
                UnetConfig {
                    action_dim: 0,
                    ..dp3(4)
                },
                "action_dim",
            ),
            (
                UnetConfig {
                    output_multiplier: 0,
                    ..dp3(4)
                },
                "output_multiplier",
            ),
        ];
        for (config, field) in cases {
            let err = config.validate().unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
        assert!(dp3(4).validate().is_ok());
    }
}
