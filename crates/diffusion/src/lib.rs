//! # poco-diffusion
//!
//! Turns an observation condition into an action chunk `[H, Da]`: the conditional 1-D U-Net of
//! Diffusion Policy behind the `Denoiser` trait, and interchangeable action generators behind the
//! `ActionGenerator` trait — DDPM, DDIM, reference-guided diffusion (PoCoDP3 paper, Sec. III-C,
//! eqs. 9–14) and flow matching.
#![deny(missing_docs)]
