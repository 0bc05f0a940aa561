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

/// Sixteen images' data into lanes: `dst[e·16 + l] = src[l·stride + e]` for `l < nb` (at most
/// [`LANES`]) and `e < n`; lanes `nb..` of `dst`'s first `n·16` values are zeroed. A full block
/// goes through 16 × 16 register transposes where the CPU has AVX-512 (a scalar scatter wrote
/// one value per store); either way it only moves values.
pub fn to_lanes(src: &[f32], stride: usize, nb: usize, n: usize, dst: &mut [f32]) {
    assert!(nb <= LANES && dst.len() >= n * LANES);
    assert!(nb == 0 || src.len() >= (nb - 1) * stride + n);
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if nb == LANES && simd_level() == SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time; lengths asserted above.
        done = unsafe {
            transpose_blocks_avx512::<true>(src.as_ptr().cast_mut(), stride, n, dst.as_mut_ptr())
        };
    }
    if nb < LANES {
        dst[..n * LANES].fill(0.0);
    }
    for l in 0..nb {
        for e in done..n {
            dst[e * LANES + l] = src[l * stride + e];
        }
    }
}

/// The inverse of [`to_lanes`]: `dst[l·stride + e] = src[e·16 + l]` for `l < nb`, `e < n`.
pub fn from_lanes(src: &[f32], n: usize, nb: usize, dst: &mut [f32], stride: usize) {
    assert!(nb <= LANES && src.len() >= n * LANES);
    assert!(nb == 0 || dst.len() >= (nb - 1) * stride + n);
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if nb == LANES && simd_level() == SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time; lengths asserted above.
        done = unsafe {
            transpose_blocks_avx512::<false>(dst.as_mut_ptr(), stride, n, src.as_ptr().cast_mut())
        };
    }
    for l in 0..nb {
        for e in done..n {
            dst[l * stride + e] = src[e * LANES + l];
        }
    }
}

/// Whole 16-value blocks of [`to_lanes`] (`TO = true`: `rows` → `lanes`) or [`from_lanes`]
/// (`TO = false`: `lanes` → `rows`), sixteen images of `stride`-spaced rows; returns how many
/// values per image it moved (a multiple of 16).
///
/// # Safety
/// AVX-512F must be available; `rp` must point to `15·stride + n` values and `lp` to `16·n`,
/// the destination (`lp` when `TO`, else `rp`) writable and not aliased; the source is only
/// read.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn transpose_blocks_avx512<const TO: bool>(
    rp: *mut f32,
    stride: usize,
    n: usize,
    lp: *mut f32,
) -> usize {
    use std::arch::x86_64::*;
    let full = n / LANES * LANES;
    for e0 in (0..full).step_by(LANES) {
        let mut r = [_mm512_setzero_ps(); LANES];
        for (k, v) in r.iter_mut().enumerate() {
            // SAFETY: in bounds (the caller's lengths): row k's values e0..e0 + 16, or the
            // lanes of value e0 + k.
            *v = unsafe {
                if TO {
                    _mm512_loadu_ps(rp.add(k * stride + e0))
                } else {
                    _mm512_loadu_ps(lp.add((e0 + k) * LANES))
                }
            };
        }
        transpose16(&mut r);
        for (k, v) in r.iter().enumerate() {
            // SAFETY: as above; the destination is the caller's `&mut` slice.
            unsafe {
                if TO {
                    _mm512_storeu_ps(lp.add((e0 + k) * LANES), *v)
                } else {
                    _mm512_storeu_ps(rp.add(k * stride + e0), *v)
                }
            }
        }
    }
    full
}

/// Transposes a 16 × 16 block held as sixteen rows: swap the off-diagonal 8 × 8 blocks, then
/// within them the 4 × 4, 2 × 2 and 1 × 1 blocks.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn transpose16(r: &mut [std::arch::x86_64::__m512; LANES]) {
    use std::arch::x86_64::*;
    for i in 0..8 {
        let (a, b) = (r[i], r[i + 8]);
        r[i] = _mm512_shuffle_f32x4::<0x44>(a, b);
        r[i + 8] = _mm512_shuffle_f32x4::<0xee>(a, b);
    }
    let stage = |r: &mut [__m512; LANES], half: usize, lo: __m512i, hi: __m512i| {
        for i in (0..LANES).filter(|i| i & half == 0) {
            let (a, b) = (r[i], r[i + half]);
            r[i] = _mm512_permutex2var_ps(a, lo, b);
            r[i + half] = _mm512_permutex2var_ps(a, hi, b);
        }
    };
    stage(
        r,
        4,
        _mm512_setr_epi32(0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27),
        _mm512_setr_epi32(4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31),
    );
    stage(
        r,
        2,
        _mm512_setr_epi32(0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29),
        _mm512_setr_epi32(2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31),
    );
    stage(
        r,
        1,
        _mm512_setr_epi32(0, 16, 2, 18, 4, 20, 6, 22, 8, 24, 10, 26, 12, 28, 14, 30),
        _mm512_setr_epi32(1, 17, 3, 19, 5, 21, 7, 23, 9, 25, 11, 27, 13, 29, 15, 31),
    );
}

#[cfg(test)]
mod lane_tests {
    use super::*;

    #[test]
    fn to_and_from_lanes_move_every_value_to_its_place() {
        for &(nb, n, stride) in &[
            (16usize, 48usize, 50usize),
            (16, 37, 37),
            (5, 20, 20),
            (16, 7, 9),
        ] {
            let src: Vec<f32> = (0..(nb.max(1) - 1) * stride + n)
                .map(|i| i as f32)
                .collect();
            let mut lanes = vec![f32::NAN; n * LANES];
            to_lanes(&src, stride, nb, n, &mut lanes);
            for e in 0..n {
                for l in 0..LANES {
                    let want = if l < nb { src[l * stride + e] } else { 0.0 };
                    assert_eq!(
                        lanes[e * LANES + l],
                        want,
                        "nb {nb} n {n}: value {e} lane {l}"
                    );
                }
            }
            let mut back = vec![-1.0f32; src.len()];
            from_lanes(&lanes, n, nb, &mut back, stride);
            for l in 0..nb {
                for e in 0..n {
                    assert_eq!(back[l * stride + e], src[l * stride + e]);
                }
                // Values between rows are not written.
                if l + 1 < nb {
                    assert!(
                        back[l * stride + n..(l + 1) * stride]
                            .iter()
                            .all(|&v| v == -1.0)
                    );
                }
            }
        }
    }
}
