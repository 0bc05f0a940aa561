//! Run-time SIMD dispatch and the lane-wise building blocks of the inference kernels.
//!
//! The kernels are written once as plain Rust over fixed 16-lane arrays (so LLVM keeps each
//! array in one AVX-512 or two AVX2 registers) and compiled three times: for AVX-512F, for
//! AVX2+FMA, and portably. [`simd_level`] picks one per process at run time. A given machine
//! always runs the same code path, so results are reproducible.

/// Lanes per accumulator: one AVX-512 register, two AVX2 registers.
pub(crate) const LANES: usize = 16;

/// The instruction set the kernels were dispatched to.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum SimdLevel {
    /// AVX-512F (with AVX2 and FMA).
    Avx512,
    /// AVX2 with FMA.
    Avx2Fma,
    /// Whatever the compilation target allows (no fused multiply-add).
    Portable,
}

/// The best level this CPU supports, detected once.
pub(crate) fn simd_level() -> SimdLevel {
    static LEVEL: std::sync::OnceLock<SimdLevel> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return SimdLevel::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return SimdLevel::Avx2Fma;
            }
        }
        SimdLevel::Portable
    })
}

/// Defines `$name(args)`, which runs the `#[inline(always)]` generic kernel `$kernel::<FMA>` on
/// the best instruction set of this CPU.
macro_rules! dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) => $kernel:ident) => {
        $(#[$meta])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            fn avx512($($arg: $ty),*) {
                $kernel::<true>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            fn avx2($($arg: $ty),*) {
                $kernel::<true>($($arg),*)
            }
            match $crate::unet::simd::simd_level() {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `simd_level` detected AVX-512F, AVX2 and FMA on this CPU at run time.
                $crate::unet::simd::SimdLevel::Avx512 => unsafe { avx512($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `simd_level` detected AVX2 and FMA on this CPU at run time.
                $crate::unet::simd::SimdLevel::Avx2Fma => unsafe { avx2($($arg),*) },
                _ => $kernel::<false>($($arg),*),
            }
        }
    };
}
pub(crate) use dispatch;

/// Executes `vzeroupper` when the CPU has AVX.
///
/// faer 0.24's AVX-512 matrix kernels return with the upper halves of the vector registers
/// still dirty; until the next `vzeroupper`, every legacy-SSE instruction the rest of the
/// program runs (the default x86-64 target compiles all scalar f32 code to SSE, libm's `expf`
/// included) pays a state-transition penalty. Measured on this crate's 2-core Xeon: a loop of
/// 32 768 `x/(1 + e⁻ˣ)` took 5.0 ms after a faer product and 0.10 ms after `vzeroupper`.
/// Call this after every faer product.
pub fn clear_upper_simd_state() {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx")]
        fn zero_upper() {
            std::arch::x86_64::_mm256_zeroupper();
        }
        if simd_level() != SimdLevel::Portable {
            // SAFETY: every non-portable level includes AVX, detected at run time.
            unsafe { zero_upper() }
        }
    }
}

/// `a·b + c`, fused when the kernel was compiled with FMA.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Sums 16 lanes in a fixed pairwise order.
#[inline(always)]
pub(crate) fn reduce(lanes: &[f32; LANES]) -> f32 {
    let mut v = *lanes;
    let mut width = LANES / 2;
    while width > 0 {
        for i in 0..width {
            v[i] += v[i + width];
        }
        width /= 2;
    }
    v[0]
}

/// `eˣ` for `x ∈ [−87, 20]` (the range Mish needs), branch-free so it vectorises: Cody–Waite
/// reduction `x = n ln 2 + r`, `|r| ≤ ln 2 / 2`, a degree-7 Taylor polynomial (truncation
/// error < 6e-9 relative) and `2ⁿ` assembled from its exponent bits.
#[inline(always)]
fn exp_mish_range<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5·2²³: adding it rounds to an integer held in the low mantissa bits.
    const ROUNDER: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 20.0);
    let shifted = madd::<FMA>(x, LOG2E, ROUNDER);
    let n = shifted - ROUNDER;
    let r = madd::<FMA>(-n, LN2_LO, madd::<FMA>(-n, LN2_HI, x));
    let mut p = 1.0 / 5040.0;
    p = madd::<FMA>(p, r, 1.0 / 720.0);
    p = madd::<FMA>(p, r, 1.0 / 120.0);
    p = madd::<FMA>(p, r, 1.0 / 24.0);
    p = madd::<FMA>(p, r, 1.0 / 6.0);
    p = madd::<FMA>(p, r, 0.5);
    p = madd::<FMA>(p, r, 1.0);
    p = madd::<FMA>(p, r, 1.0);
    let exponent = (shifted.to_bits() as i32).wrapping_sub(ROUNDER.to_bits() as i32);
    p * f32::from_bits(((exponent + 127) << 23) as u32)
}

/// Mish, `x · tanh(softplus(x))`, with PyTorch's softplus threshold (x > 20 passes through),
/// via `tanh(ln(1 + eˣ)) = n/(n + 2)` with `n = eˣ(eˣ + 2)`. Branch-free.
#[inline(always)]
pub(crate) fn mish_one<const FMA: bool>(x: f32) -> f32 {
    let e = exp_mish_range::<FMA>(x);
    let n = e * (e + 2.0);
    let y = x * n / (n + 2.0);
    if x > 20.0 { x } else { y }
}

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
    fn polynomial_exp_is_accurate_to_a_few_ulp_over_the_mish_range() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 20.0 {
            let got = exp_mish_range::<true>(x) as f64;
            let want = (x as f64).exp();
            worst = worst.max(((got - want) / want).abs());
            x += 0.0137;
        }
        assert!(
            worst < 4.0 * f32::EPSILON as f64,
            "worst relative error {worst:e}"
        );
    }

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
