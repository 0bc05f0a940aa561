//! Learning-rate schedules.

use crate::error::{Result, arg_err};

/// A learning-rate schedule: the rate to use for optimiser step `step` (0-based).
///
/// [`LrSchedule::CosineWithWarmup`] is diffusers' `get_cosine_schedule_with_warmup`
/// (Diffusion Policy's `lr_scheduler: cosine`), a multiplier on the base rate:
///
/// ```text
/// step < warmup:  f = step / max(1, warmup)
/// otherwise:      p = (step − warmup) / max(1, total − warmup)
///                 f = max(0, ½(1 + cos(π · 2·cycles · p)))      (cycles = 0.5 by default)
/// ```
///
/// As in PyTorch's `LambdaLR`, the first optimiser step (step 0) uses f(0) = 0 during
/// warm-up; call [`LrSchedule::lr`] with the number of steps already taken.
///
/// ```
/// use poco_tensor::optim::LrSchedule;
/// let s = LrSchedule::cosine_with_warmup(1e-4, 500, 10_000).unwrap();
/// assert_eq!(s.lr(0), 0.0);
/// assert!((s.lr(250) - 0.5e-4).abs() < 1e-12);
/// assert!((s.lr(500) - 1e-4).abs() < 1e-12);
/// assert!(s.lr(10_000).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LrSchedule {
    /// The same rate at every step.
    Constant {
        /// The rate.
        lr: f64,
    },
    /// Linear warm-up from 0, then constant (diffusers `constant_with_warmup`).
    ConstantWithWarmup {
        /// The rate after warm-up.
        lr: f64,
        /// Warm-up steps.
        warmup: u64,
    },
    /// Linear warm-up, then cosine decay to 0 at `total` steps.
    CosineWithWarmup {
        /// The peak (base) rate.
        lr: f64,
        /// Warm-up steps.
        warmup: u64,
        /// Total training steps.
        total: u64,
        /// Number of cosine cycles (0.5: one half-wave down to zero).
        cycles: f64,
    },
}

impl LrSchedule {
    /// The cosine schedule with warm-up and diffusers' default half cycle.
    pub fn cosine_with_warmup(lr: f64, warmup: u64, total: u64) -> Result<LrSchedule> {
        if !lr.is_finite() || lr < 0.0 {
            return arg_err("LrSchedule", format!("lr must be finite and ≥ 0, got {lr}"));
        }
        if warmup > total {
            return arg_err(
                "LrSchedule",
                format!("warm-up ({warmup} steps) exceeds the total ({total} steps)"),
            );
        }
        Ok(LrSchedule::CosineWithWarmup {
            lr,
            warmup,
            total,
            cycles: 0.5,
        })
    }

    /// The multiplier f(step) on the base rate.
    pub fn factor(&self, step: u64) -> f64 {
        let warm = |warmup: u64| step as f64 / (warmup.max(1)) as f64;
        match *self {
            LrSchedule::Constant { .. } => 1.0,
            LrSchedule::ConstantWithWarmup { warmup, .. } => {
                if step < warmup {
                    warm(warmup)
                } else {
                    1.0
                }
            }
            LrSchedule::CosineWithWarmup {
                warmup,
                total,
                cycles,
                ..
            } => {
                if step < warmup {
                    return warm(warmup);
                }
                let p = (step - warmup) as f64 / (total.saturating_sub(warmup).max(1)) as f64;
                (0.5 * (1.0 + (std::f64::consts::PI * cycles * 2.0 * p).cos())).max(0.0)
            }
        }
    }

    /// The base rate.
    pub fn base_lr(&self) -> f64 {
        match *self {
            LrSchedule::Constant { lr }
            | LrSchedule::ConstantWithWarmup { lr, .. }
            | LrSchedule::CosineWithWarmup { lr, .. } => lr,
        }
    }

    /// The rate for step `step`: base rate × [`LrSchedule::factor`].
    pub fn lr(&self, step: u64) -> f64 {
        self.base_lr() * self.factor(step)
    }
}
