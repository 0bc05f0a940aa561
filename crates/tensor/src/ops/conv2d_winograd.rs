//! Winograd F(2×2, 3×3) convolution for the 3×3, stride-1, padding-1 layers of a training
//! batch (Lavin & Gray, "Fast Algorithms for Convolutional Neural Networks", 2016), forward,
//! input gradient and weight gradient, with sixteen images in the vector lanes.
//!
//! Each 2×2 block of outputs ("tile") of one image is computed from the 4×4 input patch `d`
//! around it as `Y = Aᵀ [Σ_c U_c ⊙ V_c] A`, with the input transform `V = Bᵀ d B` and the
//! weight transform `U = G g Gᵀ` of the 3×3 filter `g` (cross-correlation, as the direct
//! kernels compute):
//!
//! ```text
//!      ⎡1  0 −1  0⎤        ⎡1    0    0 ⎤        ⎡1  1  1  0⎤
//! Bᵀ = ⎢0  1  1  0⎥    G = ⎢½    ½    ½ ⎥   Aᵀ = ⎣0  1 −1 −1⎦
//!      ⎢0 −1  1  0⎥        ⎢½   −½    ½ ⎥
//!      ⎣0  1  0 −1⎦        ⎣0    0    1 ⎦
//! ```
//!
//! so the sixteen points ξ of the transformed tile each need one product over input channels,
//! `M[ξ, o] = Σ_c U[ξ, c, o]·V[ξ, c]`: 16·C·O multiply-adds per tile where the direct
//! convolution needs 4·9·C·O, 2.25× fewer. The transforms only add and halve.
//!
//! - forward: per block of sixteen images (transposed to `[c, h·w, 16]`) and tile, the input
//!   transform of every channel, then the sixteen products (sixteen output channels × sixteen
//!   images in registers, one broadcast weight per fused multiply-add, each `M` one chain over
//!   `c` in order), then the output transform;
//! - input gradient: the same kernel on `gy` with the weights flipped and transposed
//!   (`dx = gy ⋆ rot180(w)ᵀ`, again 3×3, stride 1, padding 1);
//! - weight gradient: the adjoint of the forward pass. `dM = A dY Aᵀ` per tile, then
//!   `dU[ξ] = Σ_tiles dM[ξ]·V[ξ]ᵀ` (one GEMM per ξ over every tile and image of a fixed range
//!   of lane blocks, the ranges added in order) and `dg = Gᵀ dU G`.
//!
//! The results are the convolution's up to rounding (not the bits of the direct kernels: the
//! transforms reassociate the sums; the tests bound the difference). Work is split over lane
//! blocks, each output written by one thread, so results are identical between runs at the same
//! thread count. [`set_conv2d_winograd`] (or `POCO_CONV2D_WINOGRAD=0`) turns them off.

use super::conv::{Geom, force_portable, sum_parts_in_order};
use crate::gemm::{Operand, gemm};
use crate::simd::{LANES, madd};

/// Output channels per register block.
const OB: usize = 16;
/// Points of a transformed tile (4 × 4).
const XI: usize = 16;

/// 0 = not read yet, 1 = off, 2 = on.
static STATE: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// Whether conv2d uses the Winograd kernels where they apply: on unless the environment sets
/// `POCO_CONV2D_WINOGRAD=0` (read at the first call) or [`set_conv2d_winograd`] turned them off.
pub fn conv2d_winograd() -> bool {
    use std::sync::atomic::Ordering;
    match STATE.load(Ordering::Relaxed) {
        1 => false,
        2 => true,
        _ => {
            let on = !std::env::var("POCO_CONV2D_WINOGRAD").is_ok_and(|v| v == "0");
            STATE.store(if on { 2 } else { 1 }, Ordering::Relaxed);
            on
        }
    }
}

/// Turns the Winograd conv2d kernels on or off for the whole process (for A/B measurements
/// such as `examples/resnet_probe.rs`; off, the direct and lane kernels compute those layers).
/// Results differ between the two in rounding only.
pub fn set_conv2d_winograd(on: bool) {
    STATE.store(if on { 2 } else { 1 }, std::sync::atomic::Ordering::Relaxed);
}

/// Whether these kernels compute this convolution: 3×3, stride 1, padding 1, even map sides
/// of at least 4, at least 32 input channels, at least one lane block of images, input and
/// output channels in register blocks.
///
/// Measured on the width-16 ResNet-18 at 64 px (`examples/resnet_probe.rs`, one thread, 128
/// images): on 2×2 maps a tile's sixteen products are as many as the lane kernel's taps that
/// skip the padding (4 per output), so Winograd gains nothing there and was slower; at 16×16
/// with 16 channels the transforms cost more than the products they save, and the padded-grid
/// direct kernel's backward pass was faster. On 8×8 (32 channels) and 4×4 (64) maps forward +
/// backward took 20–35 % less time.
pub(crate) fn applies(g: &Geom, o: usize) -> bool {
    conv2d_winograd() && g.h.min(g.w) >= 4 && g.c >= 32 && supports(g, o)
}

/// Whether the kernels can compute this convolution at all (what the tests cover): 3×3, stride
/// 1, padding 1, even map sides, a lane block of images, channels in register blocks.
fn supports(g: &Geom, o: usize) -> bool {
    g.kh == 3
        && g.kw == 3
        && g.sh == 1
        && g.sw == 1
        && g.ph == 1
        && g.pw == 1
        && g.h.is_multiple_of(2)
        && g.w.is_multiple_of(2)
        && g.b >= LANES
        && g.c.is_multiple_of(OB)
        && o.is_multiple_of(OB)
}

/// `U[ξ, c, o] = (G g Gᵀ)[ξ]` of the filter `w[o, c, 3, 3]` (`cin = c`, `cout = o`).
fn transform_weights(w: &[f32], cout: usize, cin: usize) -> Vec<f32> {
    let mut u = vec![0.0f32; XI * cin * cout];
    // Output channels innermost: each of the sixteen ξ rows of `u` is then written front to
    // back (with input channels innermost every store went to another cache line).
    for ic in 0..cin {
        for oc in 0..cout {
            let g = &w[(oc * cin + ic) * 9..(oc * cin + ic + 1) * 9];
            // t = G g (4 × 3), then t Gᵀ (4 × 4).
            let mut t = [[0.0f32; 3]; 4];
            for j in 0..3 {
                let (g0, g1, g2) = (g[j], g[3 + j], g[6 + j]);
                t[0][j] = g0;
                t[1][j] = 0.5 * (g0 + g1 + g2);
                t[2][j] = 0.5 * (g0 - g1 + g2);
                t[3][j] = g2;
            }
            for (r, tr) in t.iter().enumerate() {
                let row = [
                    tr[0],
                    0.5 * (tr[0] + tr[1] + tr[2]),
                    0.5 * (tr[0] - tr[1] + tr[2]),
                    tr[2],
                ];
                for (s, &v) in row.iter().enumerate() {
                    u[((r * 4 + s) * cin + ic) * cout + oc] = v;
                }
            }
        }
    }
    u
}

type Vec16 = [f32; LANES];

#[inline(always)]
fn add(a: &Vec16, b: &Vec16) -> Vec16 {
    std::array::from_fn(|l| a[l] + b[l])
}

#[inline(always)]
fn sub(a: &Vec16, b: &Vec16) -> Vec16 {
    std::array::from_fn(|l| a[l] - b[l])
}

/// `V = Bᵀ d B` of one channel's 4×4 patch `d` (row-major), into `v[ξ]`.
#[inline(always)]
fn input_transform(d: &[Vec16; 16], v: &mut [Vec16]) {
    let mut t = [[0.0f32; LANES]; 16];
    for j in 0..4 {
        t[j] = sub(&d[j], &d[8 + j]);
        t[4 + j] = add(&d[4 + j], &d[8 + j]);
        t[8 + j] = sub(&d[8 + j], &d[4 + j]);
        t[12 + j] = sub(&d[4 + j], &d[12 + j]);
    }
    for i in 0..4 {
        let r = &t[4 * i..4 * i + 4];
        v[4 * i] = sub(&r[0], &r[2]);
        v[4 * i + 1] = add(&r[1], &r[2]);
        v[4 * i + 2] = sub(&r[2], &r[1]);
        v[4 * i + 3] = sub(&r[1], &r[3]);
    }
}

/// The 4×4 input patch of tile `(ty, tx)` of channel plane `x` (`[h·w, 16]`), zero outside.
#[inline(always)]
fn load_patch(x: &[f32], h: usize, w: usize, ty: usize, tx: usize, d: &mut [Vec16; 16]) {
    for r in 0..4 {
        let y = (2 * ty + r) as isize - 1;
        for s in 0..4 {
            let xx = (2 * tx + s) as isize - 1;
            d[4 * r + s] = if y >= 0 && (y as usize) < h && xx >= 0 && (xx as usize) < w {
                let i = (y as usize * w + xx as usize) * LANES;
                x[i..i + LANES].try_into().unwrap()
            } else {
                [0.0; LANES]
            };
        }
    }
}

/// `mbuf[ξ, o, ·] = Σ_c u[ξ, c, o]·vbuf[c, ξ, ·]` (one chain over `c` per output).
#[inline(always)]
fn product_kernel<const FMA: bool>(
    vbuf: &[f32],
    cin: usize,
    u: &[f32],
    cout: usize,
    mbuf: &mut [f32],
) {
    for xi in 0..XI {
        for ob in (0..cout).step_by(OB) {
            let mut acc = [[0.0f32; LANES]; OB];
            for ic in 0..cin {
                let vi = (ic * XI + xi) * LANES;
                let xv: &Vec16 = vbuf[vi..vi + LANES].try_into().unwrap();
                let wi = (xi * cin + ic) * cout + ob;
                let wr: &[f32; OB] = u[wi..wi + OB].try_into().unwrap();
                for q in 0..OB {
                    for l in 0..LANES {
                        acc[q][l] = madd::<FMA>(wr[q], xv[l], acc[q][l]);
                    }
                }
            }
            for (q, a) in acc.iter().enumerate() {
                let mi = (xi * cout + ob + q) * LANES;
                mbuf[mi..mi + LANES].copy_from_slice(a);
            }
        }
    }
}

crate::simd_dispatch!(fn product_portable(vbuf: &[f32], cin: usize, u: &[f32], cout: usize, mbuf: &mut [f32]) => product_kernel);

/// [`product_kernel`] with explicit AVX-512 registers where the CPU has them: the same fused
/// multiply-adds in the same order.
fn product(vbuf: &[f32], cin: usize, u: &[f32], cout: usize, mbuf: &mut [f32]) {
    assert!(vbuf.len() >= cin * XI * LANES && u.len() >= XI * cin * cout);
    assert!(mbuf.len() >= XI * cout * LANES && cout.is_multiple_of(OB));
    #[cfg(target_arch = "x86_64")]
    if !force_portable() && crate::simd::simd_level() == crate::simd::SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time; the lengths checked above.
        unsafe { product_avx512(vbuf, cin, u, cout, mbuf) };
        return;
    }
    product_portable(vbuf, cin, u, cout, mbuf)
}

/// See [`product_kernel`].
///
/// # Safety
/// AVX-512F must be available and the slices as long as [`product`] checks.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn product_avx512(vbuf: &[f32], cin: usize, u: &[f32], cout: usize, mbuf: &mut [f32]) {
    use std::arch::x86_64::*;
    let (vp, up, mp) = (vbuf.as_ptr(), u.as_ptr(), mbuf.as_mut_ptr());
    for xi in 0..XI {
        for ob in (0..cout).step_by(OB) {
            let mut acc = [_mm512_setzero_ps(); OB];
            for ic in 0..cin {
                // SAFETY: in bounds (checked by the caller).
                unsafe {
                    let xv = _mm512_loadu_ps(vp.add((ic * XI + xi) * LANES));
                    let wr = up.add((xi * cin + ic) * cout + ob);
                    for (q, a) in acc.iter_mut().enumerate() {
                        *a = _mm512_fmadd_ps(_mm512_set1_ps(*wr.add(q)), xv, *a);
                    }
                }
            }
            for (q, a) in acc.iter().enumerate() {
                // SAFETY: in bounds (checked by the caller).
                unsafe { _mm512_storeu_ps(mp.add((xi * cout + ob + q) * LANES), *a) };
            }
        }
    }
}

/// The transforms of one lane block (sixteen images, `xt` `[cin, h·w, 16]` → `yt` `[cout,
/// h·w, 16]`), tile by tile; `vbuf` and `mbuf` are scratch.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block_kernel<const FMA: bool>(
    xt: &[f32],
    cin: usize,
    h: usize,
    w: usize,
    u: &[f32],
    cout: usize,
    vbuf: &mut [f32],
    mbuf: &mut [f32],
    yt: &mut [f32],
) {
    let hw = h * w;
    let mut d = [[0.0f32; LANES]; 16];
    let mut v = [[0.0f32; LANES]; XI];
    for ty in 0..h / 2 {
        for tx in 0..w / 2 {
            for ic in 0..cin {
                load_patch(
                    &xt[ic * hw * LANES..(ic + 1) * hw * LANES],
                    h,
                    w,
                    ty,
                    tx,
                    &mut d,
                );
                input_transform(&d, &mut v);
                for (xi, vv) in v.iter().enumerate() {
                    let i = (ic * XI + xi) * LANES;
                    vbuf[i..i + LANES].copy_from_slice(vv);
                }
            }
            product(vbuf, cin, u, cout, mbuf);
            for oc in 0..cout {
                let m = |xi: usize| -> &Vec16 {
                    let i = (xi * cout + oc) * LANES;
                    mbuf[i..i + LANES].try_into().unwrap()
                };
                // s = Aᵀ m (2 × 4), then s A (2 × 2).
                let mut s = [[0.0f32; LANES]; 8];
                for j in 0..4 {
                    s[j] = add(&add(m(j), m(4 + j)), m(8 + j));
                    s[4 + j] = sub(&sub(m(4 + j), m(8 + j)), m(12 + j));
                }
                for i in 0..2 {
                    let r = &s[4 * i..4 * i + 4];
                    let y0 = add(&add(&r[0], &r[1]), &r[2]);
                    let y1 = sub(&sub(&r[1], &r[2]), &r[3]);
                    let o0 = (oc * hw + (2 * ty + i) * w + 2 * tx) * LANES;
                    yt[o0..o0 + LANES].copy_from_slice(&y0);
                    yt[o0 + LANES..o0 + 2 * LANES].copy_from_slice(&y1);
                }
            }
        }
    }
}

crate::simd_dispatch!(fn block(xt: &[f32], cin: usize, h: usize, w: usize, u: &[f32], cout: usize, vbuf: &mut [f32], mbuf: &mut [f32], yt: &mut [f32]) => block_kernel);

/// The convolution of `x` `[b, cin, h, w]` with the transformed weights `u`, `[b, cout, h, w]`
/// out, plus `bias` per output channel: [`block`] on every lane block.
#[allow(clippy::too_many_arguments)]
fn run(
    x: &[f32],
    b: usize,
    cin: usize,
    h: usize,
    w: usize,
    u: &[f32],
    cout: usize,
    bias: Option<&[f32]>,
) -> Vec<f32> {
    super::conv2d_lanes::run_lane_blocks(x, b, cin * h * w, cout, h * w, bias, |xt, yt| {
        let mut vbuf = vec![0.0f32; cin * XI * LANES];
        let mut mbuf = vec![0.0f32; XI * cout * LANES];
        block(xt, cin, h, w, u, cout, &mut vbuf, &mut mbuf, yt)
    })
}

/// Forward: `y [b, o, h, w]` (needs [`applies`]).
pub(crate) fn forward(x: &[f32], w: &[f32], bias: Option<&[f32]>, g: &Geom, o: usize) -> Vec<f32> {
    let u = transform_weights(w, o, g.c);
    run(x, g.b, g.c, g.h, g.w, &u, o, bias)
}

/// Input gradient `[b, c, h, w]` (needs [`applies`]): the forward kernel on `gy` with the
/// filter `w′[c, o, i, j] = w[o, c, 2 − i, 2 − j]`.
pub(crate) fn input_grad(gy: &[f32], w: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let mut wf = vec![0.0f32; g.c * o * 9];
    for oc in 0..o {
        for ic in 0..g.c {
            for t in 0..9 {
                wf[(ic * o + oc) * 9 + 8 - t] = w[(oc * g.c + ic) * 9 + t];
            }
        }
    }
    let u = transform_weights(&wf, g.c, o);
    run(gy, g.b, o, g.h, g.w, &u, g.c, None)
}

/// The transformed input `V[ξ, c, n]` and output gradient `dM[ξ, o, n]` of lane blocks
/// `blk0..blk1`, `n = ((blk − blk0)·tiles + tile)·16 + lane`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dw_transforms_kernel<const FMA: bool>(
    x: &[f32],
    gy: &[f32],
    b: usize,
    c: usize,
    o: usize,
    h: usize,
    w: usize,
    blocks: (usize, usize),
    vall: &mut [f32],
    mall: &mut [f32],
) {
    let hw = h * w;
    let tiles = (h / 2) * (w / 2);
    let n = (blocks.1 - blocks.0) * tiles * LANES;
    let mut xt = vec![0.0f32; c * hw * LANES];
    let mut gt = vec![0.0f32; o * hw * LANES];
    let mut d = [[0.0f32; LANES]; 16];
    let mut v = [[0.0f32; LANES]; XI];
    let tw = w / 2;
    // Channel by channel, tiles inner: each channel's sixteen ξ rows are written front to back.
    for blk in blocks.0..blocks.1 {
        let b0 = blk * LANES;
        let nb = LANES.min(b - b0);
        let col0 = (blk - blocks.0) * tiles * LANES;
        crate::simd::to_lanes(&x[b0 * c * hw..], c * hw, nb, c * hw, &mut xt);
        for ic in 0..c {
            let plane = &xt[ic * hw * LANES..(ic + 1) * hw * LANES];
            for ty in 0..h / 2 {
                for tx in 0..tw {
                    let col = col0 + (ty * tw + tx) * LANES;
                    load_patch(plane, h, w, ty, tx, &mut d);
                    input_transform(&d, &mut v);
                    for (xi, vv) in v.iter().enumerate() {
                        let i = (xi * c + ic) * n + col;
                        vall[i..i + LANES].copy_from_slice(vv);
                    }
                }
            }
        }
        crate::simd::to_lanes(&gy[b0 * o * hw..], o * hw, nb, o * hw, &mut gt);
        let zero = [0.0f32; LANES];
        for oc in 0..o {
            let plane = &gt[oc * hw * LANES..(oc + 1) * hw * LANES];
            for ty in 0..h / 2 {
                for tx in 0..tw {
                    let col = col0 + (ty * tw + tx) * LANES;
                    // dM = A dY Aᵀ of the tile's 2×2 output gradient.
                    let at = |i: usize, j: usize| -> &Vec16 {
                        let e = ((2 * ty + i) * w + 2 * tx + j) * LANES;
                        plane[e..e + LANES].try_into().unwrap()
                    };
                    // p = A dY (4 × 2): rows dY₀, dY₀ + dY₁, dY₀ − dY₁, −dY₁.
                    let mut p = [[0.0f32; LANES]; 8];
                    for j in 0..2 {
                        p[j] = *at(0, j);
                        p[2 + j] = add(at(0, j), at(1, j));
                        p[4 + j] = sub(at(0, j), at(1, j));
                        p[6 + j] = sub(&zero, at(1, j));
                    }
                    for r in 0..4 {
                        let (p0, p1) = (&p[2 * r], &p[2 * r + 1]);
                        let row = [*p0, add(p0, p1), sub(p0, p1), sub(&zero, p1)];
                        for (s, vv) in row.iter().enumerate() {
                            let i = ((4 * r + s) * o + oc) * n + col;
                            mall[i..i + LANES].copy_from_slice(vv);
                        }
                    }
                }
            }
        }
    }
}

crate::simd_dispatch!(fn dw_transforms(x: &[f32], gy: &[f32], b: usize, c: usize, o: usize, h: usize, w: usize, blocks: (usize, usize), vall: &mut [f32], mall: &mut [f32]) => dw_transforms_kernel);

/// Weight gradient `[o, c·3·3]` (needs [`applies`]): the lane blocks split into one fixed
/// range per thread, each range's `dU` from sixteen GEMMs, the ranges added in order, then
/// `dg = Gᵀ dU G`.
#[allow(clippy::needless_range_loop)]
pub(crate) fn weight_grad(x: &[f32], gy: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let c = g.c;
    let tiles = (g.h / 2) * (g.w / 2);
    let nblk = g.b.div_ceil(LANES);
    let threads = rayon::current_num_threads();
    let parts = if threads > 1 && g.b * o * c * tiles >= 1 << 18 {
        threads.min(nblk)
    } else {
        1
    };
    let partial = |part: usize| -> Vec<f32> {
        let blocks = (part * nblk / parts, (part + 1) * nblk / parts);
        let n = (blocks.1 - blocks.0) * tiles * LANES;
        let mut vall = vec![0.0f32; XI * c * n];
        let mut mall = vec![0.0f32; XI * o * n];
        dw_transforms(x, gy, g.b, c, o, g.h, g.w, blocks, &mut vall, &mut mall);
        let gp = (parts > 1).then_some(faer::Par::Seq);
        let mut du = vec![0.0f32; XI * o * c];
        for xi in 0..XI {
            gemm(
                &mut du[xi * o * c..(xi + 1) * o * c],
                c,
                Operand::new(&mall[xi * o * n..(xi + 1) * o * n], o, n),
                Operand::new(&vall[xi * c * n..(xi + 1) * c * n], c, n).t(),
                false,
                gp,
            );
        }
        du
    };
    let du = sum_parts_in_order(parts, partial);
    // dg = Gᵀ dU G per (o, c).
    let mut dw = vec![0.0f32; o * c * 9];
    for oc in 0..o {
        for ic in 0..c {
            let at = |xi: usize| du[(xi * o + oc) * c + ic];
            // e = Gᵀ dU (3 × 4), then e G (3 × 3).
            let mut e = [[0.0f32; 4]; 3];
            for s in 0..4 {
                let (u0, u1, u2, u3) = (at(s), at(4 + s), at(8 + s), at(12 + s));
                e[0][s] = u0 + 0.5 * (u1 + u2);
                e[1][s] = 0.5 * (u1 - u2);
                e[2][s] = 0.5 * (u1 + u2) + u3;
            }
            let out = &mut dw[(oc * c + ic) * 9..(oc * c + ic + 1) * 9];
            for (i, er) in e.iter().enumerate() {
                out[3 * i] = er[0] + 0.5 * (er[1] + er[2]);
                out[3 * i + 1] = 0.5 * (er[1] - er[2]);
                out[3 * i + 2] = 0.5 * (er[1] + er[2]) + er[3];
            }
        }
    }
    dw
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::ops::conv::{conv_dw, conv_dx, conv_fwd};

    fn rand(n: usize, seed: u64) -> Vec<f32> {
        crate::tests::randn(&[n], seed, 1.0).to_vec()
    }

    /// (b, c, o, h, w): the stride-1 3×3 layers of a width-16 ResNet-18 at 64 px (16×16 …
    /// 2×2 maps), a non-square map, unequal channels and a short last lane block.
    const CASES: [(usize, usize, usize, usize, usize); 6] = [
        (16, 16, 16, 16, 16),
        (20, 32, 32, 8, 8),
        (16, 64, 64, 4, 4),
        (33, 128, 128, 2, 2),
        (17, 16, 48, 6, 10),
        (16, 32, 16, 4, 2),
    ];

    fn geom(case: usize) -> (Geom, usize) {
        let (b, c, o, h, w) = CASES[case];
        (geom_of(b, c, h, w), o)
    }

    /// A 3×3, stride-1, padding-1 convolution over `[b, c, h, w]`.
    pub(crate) fn geom_of(b: usize, c: usize, h: usize, w: usize) -> Geom {
        Geom {
            b,
            c,
            h,
            w,
            kh: 3,
            kw: 3,
            sh: 1,
            sw: 1,
            ph: 1,
            pw: 1,
            ho: h,
            wo: w,
        }
    }

    struct Case {
        g: Geom,
        o: usize,
        x: Vec<f32>,
        w: Vec<f32>,
        bias: Vec<f32>,
        gy: Vec<f32>,
    }

    fn data(case: usize) -> Case {
        let (g, o) = geom(case);
        let sd = 100 + 10 * case as u64;
        Case {
            x: rand(g.b * g.c * g.h * g.w, sd + 1),
            w: rand(o * g.c * 9, sd + 2),
            bias: rand(o, sd + 3),
            gy: rand(g.b * o * g.h * g.w, sd + 4),
            g,
            o,
        }
    }

    fn all(d: &Case) -> [Vec<f32>; 3] {
        [
            forward(&d.x, &d.w, Some(&d.bias), &d.g, d.o),
            input_grad(&d.gy, &d.w, &d.g, d.o),
            weight_grad(&d.x, &d.gy, &d.g, d.o),
        ]
    }

    #[test]
    fn winograd_matches_im2col_to_rounding() {
        for case in 0..CASES.len() {
            let d = data(case);
            assert!(supports(&d.g, d.o), "case {case}");
            let [y, dx, dw] = all(&d);
            // Each output sums 9·C products of unit-variance values (dw: 9-fold more terms);
            // the transforms reassociate those sums, so the bound scales with their size.
            let what = |t: &str| format!("case {case} {t} (Winograd vs im2col)");
            crate::tests::assert_close_to_scale(
                &y,
                &conv_fwd(&d.x, &d.w, Some(&d.bias), &d.g, d.o),
                2e-6,
                &what("y"),
            );
            crate::tests::assert_close_to_scale(
                &dx,
                &conv_dx(&d.gy, &d.w, &d.g, d.o),
                2e-6,
                &what("dx"),
            );
            crate::tests::assert_close_to_scale(
                &dw,
                &conv_dw(&d.x, &d.gy, &d.g, d.o),
                2e-6,
                &what("dw"),
            );
        }
    }

    #[test]
    fn winograd_of_a_hand_worked_case() {
        // One image per lane (sixteen copies), one channel, a 2×2 map: the padded patch is
        // the map in its centre, so y[0, 0] = Σ of the filter's lower-right 2×2 block times
        // the map, and so on.
        let g = geom_of(16, 16, 2, 2);
        let o = 16;
        // Only channel 0 of the input and filter (0, 0) are non-zero.
        let mut x = vec![0.0f32; 16 * 16 * 4];
        let mut w = vec![0.0f32; o * 16 * 9];
        for b in 0..16 {
            x[b * 64..b * 64 + 4].copy_from_slice(&[1.0, 2.0, 3.0, 4.0]);
        }
        w[..9].copy_from_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        let y = forward(&x, &w, None, &g, o);
        // y[0,0] = 5·1 + 6·2 + 8·3 + 9·4 = 77; y[0,1] = 4·1 + 5·2 + 7·3 + 8·4 = 67;
        // y[1,0] = 2·1 + 3·2 + 5·3 + 6·4 = 47; y[1,1] = 1·1 + 2·2 + 4·3 + 5·4 = 37.
        for b in 0..16 {
            assert_eq!(
                &y[b * 64..b * 64 + 4],
                &[77.0, 67.0, 47.0, 37.0],
                "image {b}"
            );
            assert!(y[b * 64 + 4..(b + 1) * 64].iter().all(|&v| v == 0.0));
        }
    }

    #[test]
    fn winograd_gives_the_portable_bits_on_any_thread_count() {
        use crate::tests::with_threads;
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for case in 0..CASES.len() {
            let d = data(case);
            let two = with_threads(2, || all(&d));
            let again = with_threads(2, || all(&d));
            let one = with_threads(1, || all(&d));
            let portable = crate::ops::conv::with_portable_kernels(|| with_threads(1, || all(&d)));
            for k in 0..3 {
                assert_eq!(
                    bits(&two[k]),
                    bits(&again[k]),
                    "case {case} output {k} rerun"
                );
            }
            // Forward and input gradient: each output one chain, whatever the split.
            for k in 0..2 {
                assert_eq!(
                    bits(&two[k]),
                    bits(&one[k]),
                    "case {case} output {k} threads"
                );
                assert_eq!(
                    bits(&one[k]),
                    bits(&portable[k]),
                    "case {case} output {k} portable"
                );
            }
        }
    }
}
