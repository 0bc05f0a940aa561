//! Helpers shared by this crate's unit tests.

use crate::ddpm_objective::Prediction;
use crate::noise_schedule::NoiseSchedule;

/// SplitMix64: a tiny deterministic source of bits for tests that must not depend on any RNG
/// implementation's stream.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `n` standard-normal numbers (Box–Muller) from the SplitMix64 stream `state`.
pub(crate) fn standard_normal(state: &mut u64, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u1 = ((splitmix(state) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
            let u2 = (splitmix(state) >> 11) as f64 / (1u64 << 53) as f64;
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect()
}

/// What an oracle denoiser that knows the clean chunk outputs at `state`, DDPM step `t`: for
/// [`Prediction::Epsilon`] the noise that explains the state,
/// `ε = (A_t − √ᾱ_t A_0)/√(1 − ᾱ_t)` (computed in f64), for [`Prediction::Sample`] A_0 itself.
pub(crate) fn oracle_output(
    schedule: &NoiseSchedule,
    prediction: Prediction,
    t: usize,
    state: &[f32],
    clean: &[f32],
) -> Vec<f32> {
    if prediction == Prediction::Sample {
        return clean.to_vec();
    }
    let a = schedule.alpha_cumprod(t);
    state
        .iter()
        .zip(clean)
        .map(|(&x, &x0)| ((x as f64 - a.sqrt() * x0 as f64) / (1.0 - a).sqrt()) as f32)
        .collect()
}

/// The largest absolute element-wise difference.
pub(crate) fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}
