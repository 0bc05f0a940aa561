//! The conditional 1-D U-Net of Diffusion Policy and DP3 (docs/methods.md §1): configuration and
//! parameter names ([`UnetConfig`]), the trainable network ([`ConditionalUnet1D`]) and the packed
//! inference forward pass ([`PackedUnet`]), which compute the same function.
//!
//! Topology (docs/methods.md §1): a sinusoidal step embedding
//! d → Linear(d, 4d) → Mish → Linear(4d, d), concatenated with the observation condition and fed
//! to every residual block; Conv1dBlock = Conv1d(k, pad k/2) → GroupNorm(8) → Mish; residual
//! block = Conv1dBlock → FiLM → Conv1dBlock → + residual (1×1 conv when channels change); one down
//! level per entry of `down_dims` (2 blocks + Conv1d(k3, s2, p1), none on the last), 2 mid
//! blocks, `levels − 1` up levels (concat skip, 2 blocks, ConvTranspose1d(k4, s2, p1)), a final
//! Conv1dBlock and a 1×1 Conv1d.

mod config;
mod kernels;
mod linear;
mod model;
mod norm;
mod packed;
mod section;
mod simd;

pub use config::{FilmMode, ParamSpec, UnetConfig, UnetSummary};
pub use model::ConditionalUnet1D;
pub use packed::{NamedWeights, PackedUnet, WeightSource};
pub use section::{DenoiserConfig, HeadNetworks};
pub use simd::clear_upper_simd_state;

pub(crate) use kernels::sinusoidal_embedding;
