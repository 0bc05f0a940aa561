//! Action chunks (`[B, H, Da]`) and what one sampler step produces.

use serde::{Deserialize, Serialize};

use crate::error::{DiffusionError, Result};

/// The shape of one generated action chunk: `horizon` (H) steps of `action_dim` (Da) numbers.
/// A batch of chunks is `[B, H, Da]`, row-major.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChunkShape {
    /// H, the prediction horizon (16 in the paper).
    pub horizon: usize,
    /// Da, the size of one action.
    pub action_dim: usize,
}

impl ChunkShape {
    /// A chunk of `horizon` steps of `action_dim` numbers; both must be at least 1.
    pub fn new(horizon: usize, action_dim: usize) -> Result<Self> {
        let shape = Self {
            horizon,
            action_dim,
        };
        shape.validate()?;
        Ok(shape)
    }

    /// Fails unless both sizes are at least 1.
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 || self.action_dim == 0 {
            return Err(DiffusionError::InvalidConfig {
                what: "ChunkShape",
                reason: format!(
                    "horizon = {} and action_dim = {} must both be at least 1",
                    self.horizon, self.action_dim
                ),
            });
        }
        Ok(())
    }

    /// H·Da, the numbers in one chunk.
    pub fn len(&self) -> usize {
        self.horizon * self.action_dim
    }

    /// True only for a degenerate (invalid) shape with no numbers.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `[batch, H, Da]`.
    pub fn dims(&self, batch: usize) -> [usize; 3] {
        [batch, self.horizon, self.action_dim]
    }
}

/// What one reverse step of a sampler produced: the next, less noisy state and the clean chunk it
/// implies at this step (the sampler's current estimate of A_0).
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutput {
    /// The next state (A_s for the next grid point s), flat `[B, H, Da]`.
    pub next: Vec<f32>,
    /// The clean estimate Â_0 at this step, flat `[B, H, Da]`.
    pub clean_estimate: Vec<f32>,
}
