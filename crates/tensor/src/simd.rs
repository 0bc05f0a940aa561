//! Run-time SIMD dispatch and lane-wise building blocks shared by poco's kernels.
//!
//! Kernels are written once as plain Rust over fixed [`LANES`]-wide arrays (so LLVM keeps each
//! array in one AVX-512 or two AVX2 registers), generic over `const FMA: bool`, and compiled
//! three times by [`simd_dispatch!`](crate::simd_dispatch): for AVX-512F, for AVX2+FMA, and
//! portably. [`simd_level`] picks one per process at run time, so a given machine always runs
//! the same code path and results are reproducible on it; machines with different instruction
//! sets can differ by rounding (fused multiply-adds).
//!
//! Used by poco-tensor's fused training ops (GroupNorm → Mish) and by poco-diffusion's packed
//! inference U-Net, so both evaluate Mish with the same polynomial.

/// Lanes per accumulator: one AVX-512 register, two AVX2 registers.
pub const LANES: usize = 16;

/// The instruction set the kernels were dispatched to.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum SimdLevel {
    /// AVX-512F (with AVX2 and FMA).
    Avx512,
    /// AVX2 with FMA.
    Avx2Fma,
    /// Whatever the compilation target allows (no fused multiply-add).
    Portable,
}

/// The best level this CPU supports, detected once.
pub fn simd_level() -> SimdLevel {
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
/// the best instruction set of this CPU ([`simd_level`](crate::simd::simd_level)).
///
/// ```
/// #[inline(always)]
/// fn double<const FMA: bool>(v: &mut [f32]) {
///     for x in v {
///         *x = poco_tensor::simd::madd::<FMA>(*x, 2.0, 0.0);
///     }
/// }
/// poco_tensor::simd_dispatch!(fn double_all(v: &mut [f32]) => double);
/// let mut v = [1.0, 2.5];
/// double_all(&mut v);
/// assert_eq!(v, [2.0, 5.0]);
/// ```
#[macro_export]
macro_rules! simd_dispatch {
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
            match $crate::simd::simd_level() {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `simd_level` detected AVX-512F, AVX2 and FMA on this CPU at run time.
                $crate::simd::SimdLevel::Avx512 => unsafe { avx512($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `simd_level` detected AVX2 and FMA on this CPU at run time.
                $crate::simd::SimdLevel::Avx2Fma => unsafe { avx2($($arg),*) },
                _ => $kernel::<false>($($arg),*),
            }
        }
    };
}

/// The [`LANES`] accumulators summed pairwise in a fixed order (lane `i` with lane `i + 8`,
/// then `i + 4`, …), for f32 or f64 lanes.
#[inline(always)]
pub fn reduce_lanes<T: Copy + std::ops::Add<Output = T>>(lanes: &[T; LANES]) -> T {
    let mut v = *lanes;
    let mut width = LANES / 2;
    while width > 0 {
        for i in 0..width {
            v[i] = v[i] + v[i + width];
        }
        width /= 2;
    }
    v[0]
}

/// `a·b + c`, fused when the kernel was compiled with FMA.
#[inline(always)]
pub fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// `eˣ` for `x ∈ [−87, 20]` (the range Mish needs; `x` is clamped to it), branch-free so it
/// vectorises: Cody–Waite reduction `x = n ln 2 + r`, `|r| ≤ ln 2 / 2`, a degree-7 Taylor
/// polynomial (truncation error < 6e-9 relative) and `2ⁿ` assembled from its exponent bits.
#[inline(always)]
pub fn exp_mish_range<const FMA: bool>(x: f32) -> f32 {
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
pub fn mish_one<const FMA: bool>(x: f32) -> f32 {
    let e = exp_mish_range::<FMA>(x);
    let n = e * (e + 2.0);
    let y = x * n / (n + 2.0);
    if x > 20.0 { x } else { y }
}

/// `d mish / dx = t + x·dt/dx` with `t = n/(n + 2)`, `n = eˣ(eˣ + 2)`,
/// `dt/dx = 4eˣ(eˣ + 1)/(n + 2)²` (equal to `tanh(sp) + x·(1 − tanh²(sp))·σ(x)` with
/// `sp = softplus(x)`); 1 above the softplus threshold 20. Branch-free.
#[inline(always)]
pub fn mish_grad_one<const FMA: bool>(x: f32) -> f32 {
    let e = exp_mish_range::<FMA>(x);
    let n = e * (e + 2.0);
    let d = n + 2.0;
    let g = n / d + x * (4.0 * e * (e + 1.0)) / (d * d);
    if x > 20.0 { 1.0 } else { g }
}

/// `(mish(x), mish'(x))` from one exponential: the same values as [`mish_one`] and
/// [`mish_grad_one`], bit for bit.
#[inline(always)]
pub fn mish_with_grad_one<const FMA: bool>(x: f32) -> (f32, f32) {
    let e = exp_mish_range::<FMA>(x);
    let n = e * (e + 2.0);
    let d = n + 2.0;
    let y = x * n / d;
    let g = n / d + x * (4.0 * e * (e + 1.0)) / (d * d);
    if x > 20.0 { (x, 1.0) } else { (y, g) }
}

/// Executes `vzeroupper` when the CPU has AVX.
///
/// faer 0.24's AVX-512 matrix kernels return with the upper halves of the vector registers
/// dirty; until the next `vzeroupper`, every legacy-SSE instruction the rest of the program
/// runs on that thread (the default x86-64 target compiles scalar f32 code to SSE, glibc's
/// `expf` included) pays a state-transition penalty. Measured on a 2-core AVX-512 Xeon: a loop
/// of 32 768 `x/(1 + e⁻ˣ)` took 5.0 ms after a faer product and 0.10 ms after `vzeroupper`.
/// poco-tensor calls this after every product; code that calls faer itself should too.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polynomial_exp_is_accurate_to_a_few_ulp_over_the_mish_range() {
        for fma in [false, true] {
            let mut worst = 0.0f64;
            let mut x = -87.0f32;
            while x <= 20.0 {
                let got = if fma {
                    exp_mish_range::<true>(x)
                } else {
                    exp_mish_range::<false>(x)
                } as f64;
                let want = (x as f64).exp();
                worst = worst.max(((got - want) / want).abs());
                x += 0.0137;
            }
            assert!(
                worst < 4.0 * f32::EPSILON as f64,
                "fma {fma}: worst relative error {worst:e}"
            );
        }
    }

    #[test]
    fn mish_and_its_derivative_match_their_definitions_in_f64() {
        let mut xs = vec![
            -100.0f32, -87.5, -30.0, -5.0, -0.5, 0.0, 0.3, 2.0, 19.0, 19.99, 20.0, 20.5, 25.0,
        ];
        xs.extend((0..400).map(|i| i as f32 * 0.07 - 14.0));
        for &x in &xs {
            let xd = x as f64;
            let (sp, sig) = if xd > 20.0 {
                (xd, 1.0)
            } else {
                (xd.exp().ln_1p(), 1.0 / (1.0 + (-xd).exp()))
            };
            let t = sp.tanh();
            let want = xd * t;
            // Above the threshold softplus is the identity, so tanh(sp) ≈ 1 and d/dx = 1.
            let want_grad = if xd > 20.0 {
                1.0
            } else {
                t + xd * (1.0 - t * t) * sig
            };
            for (got, got_grad) in [
                (mish_one::<true>(x), mish_grad_one::<true>(x)),
                (mish_one::<false>(x), mish_grad_one::<false>(x)),
            ] {
                // Below x = −87 the exponential is clamped: ~1e-36 instead of ~0.
                let tol = (8.0 * f32::EPSILON as f64 * want.abs()).max(1e-34);
                assert!(
                    (got as f64 - want).abs() <= tol,
                    "mish({x}) = {got} vs {want}"
                );
                // The two terms are O(1) and cancel near the minimum at x ≈ −1.19: absolute there.
                let tol = 8.0 * f32::EPSILON as f64 * want_grad.abs().max(1.0);
                assert!(
                    (got_grad as f64 - want_grad).abs() <= tol,
                    "mish'({x}) = {got_grad} vs {want_grad}"
                );
            }
        }
    }

    #[test]
    fn mish_with_its_gradient_equals_the_two_separate_functions_bit_for_bit() {
        for i in 0..4000 {
            let x = i as f32 * 0.031 - 100.0;
            let (y, g) = mish_with_grad_one::<true>(x);
            assert_eq!(y.to_bits(), mish_one::<true>(x).to_bits(), "mish({x})");
            assert_eq!(
                g.to_bits(),
                mish_grad_one::<true>(x).to_bits(),
                "mish'({x})"
            );
            let (y, g) = mish_with_grad_one::<false>(x);
            assert_eq!(y.to_bits(), mish_one::<false>(x).to_bits(), "mish({x})");
            assert_eq!(
                g.to_bits(),
                mish_grad_one::<false>(x).to_bits(),
                "mish'({x})"
            );
        }
    }

    #[test]
    fn lanes_reduce_pairwise_in_a_fixed_order() {
        let lanes: [f32; LANES] = std::array::from_fn(|i| i as f32);
        assert_eq!(reduce_lanes(&lanes), 120.0);
        // 1e8 + 1 + … cancels differently in another order: check the documented one.
        let mut v = [0.0f32; LANES];
        v[0] = 1e8;
        v[8] = -1e8;
        v[1] = 1.0;
        assert_eq!(reduce_lanes(&v), 1.0);
    }

    #[test]
    fn dispatch_runs_the_kernel_on_this_cpu() {
        #[inline(always)]
        fn triple<const FMA: bool>(v: &mut [f32], add: f32) {
            for x in v {
                *x = madd::<FMA>(*x, 3.0, add);
            }
        }
        crate::simd_dispatch!(fn triple_all(v: &mut [f32], add: f32) => triple);
        let mut v = [1.0f32, -2.0, 0.5];
        triple_all(&mut v, 1.0);
        assert_eq!(v, [4.0, -5.0, 2.5]);
    }
}
