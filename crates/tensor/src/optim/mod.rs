//! Optimisation: AdamW, learning-rate schedules and the parameter EMA.
//!
//! Gradient clipping by global norm lives on [`Gradients::clip_global_norm`](crate::Gradients::clip_global_norm).

mod adamw;
mod ema;
mod schedule;

pub use adamw::{AdamW, AdamWConfig};
pub use ema::{Ema, EmaConfig};
pub use schedule::LrSchedule;
