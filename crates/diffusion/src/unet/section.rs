//! The `[denoiser]` section of a policy config: the architecture keys of the conditional 1-D
//! U-Net (docs/methods.md §1). The sizes that follow from the rest of the policy — the action
//! size, the condition size and the output channels the generator needs — are filled in by
//! [`DenoiserConfig::unet`].

use serde::{Deserialize, Serialize};

use super::config::{FilmMode, UnetConfig};

/// How many networks the reference-guided generator's two heads use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadNetworks {
    /// One U-Net with 2·Da outputs (`[Â_ref, ε̂]`): half the cost.
    One,
    /// Two U-Nets, `A_ref^θ` and `ε_θ`, as the paper names them.
    Two,
}

/// The `[denoiser]` section (defaults: DP3's U-Net).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DenoiserConfig {
    /// Channels per level (default DP3's `[512, 1024, 2048]`); H must be divisible by
    /// 2^(levels−1).
    pub down_dims: Vec<usize>,
    /// Convolution kernel size, odd (default 5).
    pub kernel_size: usize,
    /// Sinusoidal step-embedding size, even (default 128).
    pub step_embed_dim: usize,
    /// GroupNorm groups; every entry of `down_dims` must be divisible by it (default 8).
    pub n_groups: usize,
    /// FiLM: `scale_bias` (h·scale + bias) or `bias` (default `scale_bias`).
    pub film: FilmMode,
    /// Reference-guided only: `one` U-Net with 2·Da outputs or `two` networks (default `one`).
    pub networks: HeadNetworks,
}

impl Default for DenoiserConfig {
    fn default() -> Self {
        Self {
            down_dims: vec![512, 1024, 2048],
            kernel_size: 5,
            step_embed_dim: 128,
            n_groups: 8,
            film: FilmMode::ScaleBias,
            networks: HeadNetworks::One,
        }
    }
}

impl DenoiserConfig {
    /// The U-Net these keys describe, for actions of `action_dim` values, a condition of
    /// `condition_dim` values and `output_multiplier` outputs per action value.
    pub fn unet(
        &self,
        action_dim: usize,
        condition_dim: usize,
        output_multiplier: usize,
    ) -> UnetConfig {
        UnetConfig {
            action_dim,
            global_cond_dim: condition_dim,
            down_dims: self.down_dims.clone(),
            kernel_size: self.kernel_size,
            step_embed_dim: self.step_embed_dim,
            n_groups: self.n_groups,
            film: self.film,
            output_multiplier,
        }
    }

    /// The smallest factor the chunk length must be divisible by: `2^(levels − 1)` (each level
    /// but the last halves the length).
    pub fn horizon_factor(&self) -> usize {
        1usize << self.down_dims.len().saturating_sub(1).min(16)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_section_fills_in_the_sizes_the_policy_fixes() {
        let d = DenoiserConfig::default();
        let u = d.unet(10, 256, 2);
        assert_eq!(
            u,
            UnetConfig {
                output_multiplier: 2,
                ..UnetConfig::default()
            }
        );
        assert_eq!(d.horizon_factor(), 4);
        let text = toml::to_string(&d).unwrap();
        assert_eq!(
            text,
            "down_dims = [512, 1024, 2048]\nkernel_size = 5\nstep_embed_dim = 128\nn_groups = 8\n\
             film = \"scale_bias\"\nnetworks = \"one\"\n"
        );
    }
}
