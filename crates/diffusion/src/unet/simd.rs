//! The lane-wise building blocks of the inference kernels, on poco-tensor's run-time SIMD
//! dispatch ([`poco_tensor::simd`]).
//!
//! The kernels are written once as plain Rust over fixed 16-lane arrays (so LLVM keeps each
//! array in one AVX-512 or two AVX2 registers) and compiled three times: for AVX-512F, for
//! AVX2+FMA, and portably. [`poco_tensor::simd::simd_level`] picks one per process at run time.
//! A given machine always runs the same code path, so results are reproducible.

pub use poco_tensor::simd::clear_upper_simd_state;
pub(crate) use poco_tensor::simd::{LANES, madd, mish_one};
/// Defines `$name(args)` running a `const FMA: bool` kernel on this CPU's best instruction set
/// (poco-tensor's [`simd_dispatch!`](poco_tensor::simd_dispatch)).
pub(crate) use poco_tensor::simd_dispatch as dispatch;

/// Sums 16 lanes in a fixed pairwise order.
pub(crate) use poco_tensor::simd::reduce_lanes as reduce;

#[inline(always)]
fn mish_slice_kernel<const FMA: bool>(values: &mut [f32]) {
    let (chunks, tail) = values.as_chunks_mut::<LANES>();
    for chunk in chunks {
        for v in chunk.iter_mut() {
            *v = mish_one::<FMA>(*v);
        }
    }
    for v in tail {
        *v = mish_one::<FMA>(*v);
    }
}

dispatch!(pub(crate) fn mish_in_place(values: &mut [f32]) => mish_slice_kernel);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mish_matches_its_definition_including_the_softplus_threshold() {
        let mut values = vec![
            -100.0f32, -30.0, -5.0, -0.5, 0.0, 0.3, 2.0, 19.0, 20.5, 25.0,
        ];
        values.extend((0..40).map(|i| i as f32 * 0.37 - 7.0));
        let original = values.clone();
        mish_in_place(&mut values);
        for (&x, &y) in original.iter().zip(&values) {
            let xd = x as f64;
            let softplus = if xd > 20.0 { xd } else { xd.exp().ln_1p() };
            let expected = xd * softplus.tanh();
            // Below x = −87 the exponential is clamped: the output is ~1e-36 instead of ~0.
            let tol = (8.0 * f32::EPSILON as f64 * expected.abs()).max(1e-34);
            assert!((y as f64 - expected).abs() <= tol, "{x}: {y} vs {expected}");
        }
    }
}
