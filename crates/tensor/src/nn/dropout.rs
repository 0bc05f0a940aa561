//! Dropout layer.

use crate::error::{Result, arg_err};
use crate::nn::{Mode, ModuleT};
use crate::rng::Rng;
use crate::tensor::Tensor;
use std::sync::Mutex;

/// Inverted dropout (PyTorch `nn.Dropout(p)`): in [`Mode::Train`] zeroes each element with
/// probability p and scales the rest by 1/(1 − p); the identity in [`Mode::Eval`].
///
/// The mask comes from the layer's own [`Rng`] (seeded at construction, e.g. from
/// [`VarBuilder::fork_rng`](crate::VarBuilder::fork_rng)), so a training run is reproducible.
#[derive(Debug)]
pub struct Dropout {
    p: f32,
    rng: Mutex<Rng>,
}

impl Dropout {
    /// A dropout layer with drop probability `p` in [0, 1].
    pub fn new(p: f32, rng: Rng) -> Result<Dropout> {
        if !(0.0..=1.0).contains(&p) {
            return arg_err("Dropout", format!("p must be in [0, 1], got {p}"));
        }
        Ok(Dropout {
            p,
            rng: Mutex::new(rng),
        })
    }

    /// The drop probability.
    pub fn p(&self) -> f32 {
        self.p
    }
}

impl ModuleT for Dropout {
    fn forward_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        if mode == Mode::Eval || self.p == 0.0 {
            return Ok(x.clone());
        }
        let mut rng = match self.rng.lock() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        x.dropout(self.p, &mut rng)
    }
}
