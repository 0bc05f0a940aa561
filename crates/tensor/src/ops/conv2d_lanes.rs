//! Direct 2-D convolution with sixteen *images* in the vector lanes, for training batches of
//! layers whose maps are too small (or strided) for the padded-grid kernels of
//! `conv2d_direct`: the 4×4 and 2×2 maps and the stride-2 layers of a ResNet-18 at 64 px.
//!
//! A block of sixteen images is transposed to `[c, h·w, 16]`; for one output pixel the window's
//! taps are the same in every lane, so the input gradient and the forward pass are the same
//! gather kernel: `out[oc, P] = Σ_ic Σ_((t, s) ∈ taps(P)) w[(ic, t), oc] · in[ic, s]`, sixteen
//! output channels of one pixel in registers, one broadcast weight per fused multiply-add. No
//! column matrix, no zero taps. Each output is one chain over `ic`, then the pixel's taps in
//! order; a block's images are written by one thread, so results do not depend on the thread
//! count. The weight gradient of small maps accumulates `(o, c, tap)` blocks over a thread's
//! range of lane blocks in registers (then reduces each weight's lanes in a fixed order).

use super::conv::{Geom, force_portable, sum_parts_in_order, weight_r_major};
use crate::simd::{LANES, madd};
use rayon::prelude::*;

/// Output channels per register block.
const OB: usize = 16;

/// Whether the lane kernels compute this convolution's forward pass (a batch of at least one
/// lane block, output channels in register blocks, the same stride and padding on both axes).
pub(crate) fn applies(g: &Geom, o: usize) -> bool {
    g.b >= LANES
        && o.is_multiple_of(OB)
        && g.sh == g.sw
        && g.ph == g.pw
        && g.kh == g.kw
        && g.c * g.kh * g.kw * o <= MAX_WEIGHTS
}

/// The largest weight (in floats) the lane kernels take: every output pixel streams the whole
/// weight, so it must stay in cache (measured at ResNet-18 width 64, 84 px, batch 32: the
/// 512 → 512 layers, 2.4 M weights, ran 1.8× slower than im2col + GEMM; 256 → 512, 1.2 M,
/// still 15 % faster).
const MAX_WEIGHTS: usize = 1_250_000;

/// Whether the input gradient can also run here (its output channels are the input's).
pub(crate) fn dx_applies(g: &Geom) -> bool {
    g.c.is_multiple_of(OB)
}

/// Taps of every output pixel in one list: `start[P]..start[P + 1]` index `taps`, each
/// `(t, s)` a weight tap and the source pixel it reads.
struct Taps {
    start: Vec<usize>,
    taps: Vec<(u32, u32)>,
}

/// The forward pass's taps: output pixel `(oh, ow)` reads `(oh·s + i − p, ow·s + j − p)`.
fn forward_taps(g: &Geom) -> Taps {
    let (k, s, p) = (g.kh, g.sh, g.ph);
    let mut start = vec![0];
    let mut taps = Vec::new();
    for oh in 0..g.ho {
        for ow in 0..g.wo {
            for i in 0..k {
                let y = (oh * s + i) as isize - p as isize;
                if y < 0 || y >= g.h as isize {
                    continue;
                }
                for j in 0..k {
                    let x = (ow * s + j) as isize - p as isize;
                    if x >= 0 && x < g.w as isize {
                        taps.push(((i * k + j) as u32, (y as usize * g.w + x as usize) as u32));
                    }
                }
            }
            start.push(taps.len());
        }
    }
    Taps { start, taps }
}

/// The input gradient's taps: input pixel `(y, x)` receives from output `(oh, ow)` through tap
/// `(i, j)` where `oh·s = y + p − i` and `ow·s = x + p − j`.
fn input_taps(g: &Geom) -> Taps {
    let (k, s, p) = (g.kh, g.sh, g.ph);
    let back = |v: usize, i: usize, n: usize| -> Option<usize> {
        let t = (v + p).checked_sub(i)?;
        (t % s == 0 && t / s < n).then_some(t / s)
    };
    let mut start = vec![0];
    let mut taps = Vec::new();
    for y in 0..g.h {
        for x in 0..g.w {
            for i in 0..k {
                let Some(oh) = back(y, i, g.ho) else { continue };
                for j in 0..k {
                    if let Some(ow) = back(x, j, g.wo) {
                        taps.push(((i * k + j) as u32, (oh * g.wo + ow) as u32));
                    }
                }
            }
            start.push(taps.len());
        }
    }
    Taps { start, taps }
}

/// `out[oc, P, ·] = Σ_ic Σ_((t, s) ∈ taps(P)) wk[(ic·kk + t)·cout + oc] · inp[ic, s, ·]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather_kernel<const FMA: bool>(
    inp: &[f32],
    cin: usize,
    npin: usize,
    wk: &[f32],
    kk: usize,
    cout: usize,
    start: &[usize],
    taps: &[(u32, u32)],
    out: &mut [f32],
) {
    let npout = start.len() - 1;
    for pix in 0..npout {
        let tp = &taps[start[pix]..start[pix + 1]];
        for ob in (0..cout).step_by(OB) {
            let mut acc = [[0.0f32; LANES]; OB];
            for ic in 0..cin {
                for &(t, s) in tp {
                    let xi = (ic * npin + s as usize) * LANES;
                    let xv: &[f32; LANES] = inp[xi..xi + LANES].try_into().unwrap();
                    let wi = (ic * kk + t as usize) * cout + ob;
                    let wr: &[f32; OB] = wk[wi..wi + OB].try_into().unwrap();
                    for q in 0..OB {
                        for l in 0..LANES {
                            acc[q][l] = madd::<FMA>(wr[q], xv[l], acc[q][l]);
                        }
                    }
                }
            }
            for (q, a) in acc.iter().enumerate() {
                let oi = ((ob + q) * npout + pix) * LANES;
                out[oi..oi + LANES].copy_from_slice(a);
            }
        }
    }
}

crate::simd_dispatch!(fn gather_portable(inp: &[f32], cin: usize, npin: usize, wk: &[f32], kk: usize, cout: usize, start: &[usize], taps: &[(u32, u32)], out: &mut [f32]) => gather_kernel);

/// [`gather_kernel`] with explicit AVX-512 registers where the CPU has them, else the portable
/// kernel: the same fused multiply-adds in the same order.
#[allow(clippy::too_many_arguments)]
fn gather(
    inp: &[f32],
    cin: usize,
    npin: usize,
    wk: &[f32],
    kk: usize,
    cout: usize,
    t: &Taps,
    out: &mut [f32],
) {
    let npout = t.start.len() - 1;
    assert!(inp.len() >= cin * npin * LANES && wk.len() >= cin * kk * cout);
    assert!(out.len() >= cout * npout * LANES && cout.is_multiple_of(OB));
    assert!(
        t.taps
            .iter()
            .all(|&(tap, s)| (tap as usize) < kk && (s as usize) < npin)
    );
    let portable = force_portable();
    #[cfg(target_arch = "x86_64")]
    if !portable && crate::simd::simd_level() == crate::simd::SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time; every index checked above.
        unsafe { gather_avx512(inp, cin, npin, wk, kk, cout, &t.start, &t.taps, out) };
        return;
    }
    gather_portable(inp, cin, npin, wk, kk, cout, &t.start, &t.taps, out)
}

/// See [`gather_kernel`].
///
/// # Safety
/// AVX-512F must be available and the indices in bounds (checked by [`gather`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn gather_avx512(
    inp: &[f32],
    cin: usize,
    npin: usize,
    wk: &[f32],
    kk: usize,
    cout: usize,
    start: &[usize],
    taps: &[(u32, u32)],
    out: &mut [f32],
) {
    use std::arch::x86_64::*;
    let npout = start.len() - 1;
    let (ip, wp, op) = (inp.as_ptr(), wk.as_ptr(), out.as_mut_ptr());
    for pix in 0..npout {
        let tp = &taps[start[pix]..start[pix + 1]];
        for ob in (0..cout).step_by(OB) {
            let mut acc = [_mm512_setzero_ps(); OB];
            for ic in 0..cin {
                for &(t, s) in tp {
                    // SAFETY: in bounds (checked by the caller).
                    unsafe {
                        let xv = _mm512_loadu_ps(ip.add((ic * npin + s as usize) * LANES));
                        let wr = wp.add((ic * kk + t as usize) * cout + ob);
                        for (q, a) in acc.iter_mut().enumerate() {
                            *a = _mm512_fmadd_ps(_mm512_set1_ps(*wr.add(q)), xv, *a);
                        }
                    }
                }
            }
            for (q, a) in acc.iter().enumerate() {
                // SAFETY: in bounds (checked by the caller).
                unsafe { _mm512_storeu_ps(op.add(((ob + q) * npout + pix) * LANES), *a) };
            }
        }
    }
}

/// Runs the gather kernel over blocks of sixteen images: `x` `[b, cin, npin]` in, `[b, cout,
/// npout]` out (see [`run_lane_blocks`]).
#[allow(clippy::too_many_arguments)]
fn run_blocks(
    x: &[f32],
    b: usize,
    cin: usize,
    npin: usize,
    wk: &[f32],
    kk: usize,
    cout: usize,
    t: &Taps,
    bias: Option<&[f32]>,
) -> Vec<f32> {
    let npout = t.start.len() - 1;
    run_lane_blocks(x, b, cin * npin, cout, npout, bias, |xt, yt| {
        gather(xt, cin, npin, wk, kk, cout, t, yt)
    })
}

/// `kernel(xt, yt)` on every block of sixteen images of `x` (`img_in` values per image): each
/// block transposed to lanes (`xt` `[img_in, 16]`, a short last block's unused lanes zero),
/// the kernel writing all of `yt` (`[cout·npout, 16]`), transposed back into `[b, cout, npout]`
/// plus `bias` per output channel. Blocks run on threads when there is more than one; each
/// output is written by one block, so results do not depend on the thread count.
pub(crate) fn run_lane_blocks(
    x: &[f32],
    b: usize,
    img_in: usize,
    cout: usize,
    npout: usize,
    bias: Option<&[f32]>,
    kernel: impl Fn(&[f32], &mut [f32]) + Sync,
) -> Vec<f32> {
    let img_out = cout * npout;
    let mut y = vec![0.0f32; b * img_out];
    let block = |blk: usize, yb: &mut [f32]| {
        let b0 = blk * LANES;
        let nb = yb.len() / img_out.max(1);
        let mut xt = vec![0.0f32; img_in * LANES];
        crate::simd::to_lanes(&x[b0 * img_in..], img_in, nb, img_in, &mut xt);
        let mut yt = vec![0.0f32; img_out * LANES];
        kernel(&xt, &mut yt);
        crate::simd::from_lanes(&yt, img_out, nb, yb, img_out);
        if let Some(bs) = bias {
            for (row, &v) in yb.chunks_mut(npout.max(1)).zip(bs.iter().cycle()) {
                for e in row {
                    *e += v;
                }
            }
        }
    };
    let par = rayon::current_num_threads() > 1 && b > LANES;
    if par {
        y.par_chunks_mut(LANES * img_out)
            .enumerate()
            .for_each(|(blk, yb)| block(blk, yb));
    } else {
        y.chunks_mut(LANES * img_out)
            .enumerate()
            .for_each(|(blk, yb)| block(blk, yb));
    }
    y
}

/// Forward: `y [b, o, ho, wo]`.
pub(crate) fn forward(x: &[f32], w: &[f32], bias: Option<&[f32]>, g: &Geom, o: usize) -> Vec<f32> {
    let kk = g.kh * g.kw;
    let wk = weight_r_major(w, o, g.c * kk);
    let t = forward_taps(g);
    run_blocks(x, g.b, g.c, g.h * g.w, &wk, kk, o, &t, bias)
}

/// Input gradient `[b, c, h, w]` (needs [`dx_applies`]).
pub(crate) fn input_grad(gy: &[f32], w: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let kk = g.kh * g.kw;
    // dx[c, y, x] = Σ_o Σ_(t, s) w[o, c, t] · gy[o, s]: packed [(o, t), c].
    let mut wk = vec![0.0f32; o * kk * g.c];
    for oc in 0..o {
        for ci in 0..g.c {
            for t in 0..kk {
                wk[(oc * kk + t) * g.c + ci] = w[(oc * g.c + ci) * kk + t];
            }
        }
    }
    let t = input_taps(g);
    run_blocks(gy, g.b, o, g.ho * g.wo, &wk, kk, g.c, &t, None)
}

/// `data` `[b, ch, n]` as lane blocks `[⌈b/16⌉, ch, n, 16]` (a short last block zero-filled).
fn to_lanes(data: &[f32], b: usize, per_image: usize) -> Vec<f32> {
    let blocks = b.div_ceil(LANES);
    let mut out = vec![0.0f32; blocks * per_image * LANES];
    for (blk, dst) in out.chunks_mut(per_image * LANES).enumerate() {
        let b0 = blk * LANES;
        let nb = LANES.min(b - b0);
        crate::simd::to_lanes(&data[b0 * per_image..], per_image, nb, per_image, dst);
    }
    out
}

/// Output channels and input channels per register block of the weight gradient.
const DW_O: usize = 4;
const DW_C: usize = 4;

/// Whether the lane kernel computes the weight gradient: small maps only, where a thread's
/// share of both operands (in lanes) stays in the 1 MiB L2 cache while every `(o, c, tap)`
/// block streams over it (the padded-grid kernels take the larger maps).
pub(crate) fn dw_applies(g: &Geom, o: usize) -> bool {
    let threads = rayon::current_num_threads().max(1);
    let blocks = g.b.div_ceil(LANES).div_ceil(threads);
    let bytes = blocks * LANES * 4 * (o * g.ho * g.wo + g.c * g.h * g.w);
    bytes <= 768 << 10
}

/// `(pixel, source)` pairs of every tap: the forward taps regrouped by tap.
fn taps_by_tap(g: &Geom) -> Vec<Vec<(u32, u32)>> {
    let t = forward_taps(g);
    let mut by = vec![Vec::new(); g.kh * g.kw];
    for pix in 0..t.start.len() - 1 {
        for &(tap, src) in &t.taps[t.start[pix]..t.start[pix + 1]] {
            by[tap as usize].push((pix as u32, src));
        }
    }
    by
}

/// One `(o0.., c0.., tap)` block of the weight gradient over lane blocks `blocks`:
/// `Σ_blk Σ_((P, s) ∈ pairs) gt[blk, o, P, ·] · xt[blk, c, s, ·]`, each weight's sixteen lanes
/// then reduced pairwise ([`reduce_lanes`](crate::simd::reduce_lanes)).
#[inline(always)]
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
fn dw_block<const FMA: bool, const R: usize>(
    gt: &[f32],
    xt: &[f32],
    dims: [usize; 4],
    blocks: (usize, usize),
    o0: usize,
    c0: usize,
    pairs: &[(u32, u32)],
    out: &mut [[f32; R]; DW_O],
) {
    let [o, c, npout, npin] = dims;
    let mut a = [[[0.0f32; LANES]; R]; DW_O];
    for blk in blocks.0..blocks.1 {
        let gb = &gt[blk * o * npout * LANES..];
        let xb = &xt[blk * c * npin * LANES..];
        for &(pix, src) in pairs {
            let mut gv = [[0.0f32; LANES]; DW_O];
            for (q, v) in gv.iter_mut().enumerate() {
                let i = ((o0 + q) * npout + pix as usize) * LANES;
                v.copy_from_slice(&gb[i..i + LANES]);
            }
            for r in 0..R {
                let i = ((c0 + r) * npin + src as usize) * LANES;
                let xv: &[f32; LANES] = xb[i..i + LANES].try_into().unwrap();
                for q in 0..DW_O {
                    for l in 0..LANES {
                        a[q][r][l] = madd::<FMA>(gv[q][l], xv[l], a[q][r][l]);
                    }
                }
            }
        }
    }
    for q in 0..DW_O {
        for r in 0..R {
            out[q][r] = crate::simd::reduce_lanes(&a[q][r]);
        }
    }
}

/// The weight gradient `[o, c·kk]` of one fixed range of lane blocks.
#[inline(always)]
fn dw_range<const FMA: bool>(
    gt: &[f32],
    xt: &[f32],
    dims: [usize; 4],
    blocks: (usize, usize),
    by_tap: &[Vec<(u32, u32)>],
    dw: &mut [f32],
) {
    let [o, c, _, _] = dims;
    let kk = by_tap.len();
    for o0 in (0..o).step_by(DW_O) {
        for (t, pairs) in by_tap.iter().enumerate() {
            let mut c0 = 0;
            while c0 < c {
                if c0 + DW_C <= c {
                    let mut out = [[0.0f32; DW_C]; DW_O];
                    dw_block::<FMA, DW_C>(gt, xt, dims, blocks, o0, c0, pairs, &mut out);
                    for (q, row) in out.iter().enumerate() {
                        for (r, &v) in row.iter().enumerate() {
                            dw[((o0 + q) * c + c0 + r) * kk + t] = v;
                        }
                    }
                    c0 += DW_C;
                } else {
                    let mut out = [[0.0f32; 1]; DW_O];
                    dw_block::<FMA, 1>(gt, xt, dims, blocks, o0, c0, pairs, &mut out);
                    for (q, row) in out.iter().enumerate() {
                        dw[((o0 + q) * c + c0) * kk + t] = row[0];
                    }
                    c0 += 1;
                }
            }
        }
    }
}

crate::simd_dispatch!(fn dw_range_portable(gt: &[f32], xt: &[f32], dims: [usize; 4], blocks: (usize, usize), by_tap: &[Vec<(u32, u32)>], dw: &mut [f32]) => dw_range);

/// [`dw_range`] with explicit AVX-512 registers for the full 4 × 4 blocks where the CPU has
/// them (the portable kernel's accumulators did not stay in registers), else the portable
/// kernel; the same operations in the same order either way.
fn dw_range_dispatch(
    gt: &[f32],
    xt: &[f32],
    dims: [usize; 4],
    blocks: (usize, usize),
    by_tap: &[Vec<(u32, u32)>],
    dw: &mut [f32],
) {
    let portable = force_portable();
    let [o, c, _, _] = dims;
    #[cfg(target_arch = "x86_64")]
    if !portable
        && c.is_multiple_of(DW_C)
        && crate::simd::simd_level() == crate::simd::SimdLevel::Avx512
    {
        let kk = by_tap.len();
        for o0 in (0..o).step_by(DW_O) {
            for (t, pairs) in by_tap.iter().enumerate() {
                for c0 in (0..c).step_by(DW_C) {
                    // SAFETY: AVX-512F detected at run time; indices checked by the caller.
                    let out = unsafe { dw_block_avx512(gt, xt, dims, blocks, o0, c0, pairs) };
                    for (q, row) in out.iter().enumerate() {
                        for (r, &v) in row.iter().enumerate() {
                            dw[((o0 + q) * c + c0 + r) * kk + t] = v;
                        }
                    }
                }
            }
        }
        return;
    }
    dw_range_portable(gt, xt, dims, blocks, by_tap, dw)
}

/// See [`dw_block`] (full 4 × 4 blocks).
///
/// # Safety
/// AVX-512F must be available; `gt`, `xt` must hold the lane blocks of `blocks` and `pairs`
/// index inside them (checked by [`weight_grad`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::needless_range_loop)]
unsafe fn dw_block_avx512(
    gt: &[f32],
    xt: &[f32],
    dims: [usize; 4],
    blocks: (usize, usize),
    o0: usize,
    c0: usize,
    pairs: &[(u32, u32)],
) -> [[f32; DW_C]; DW_O] {
    use std::arch::x86_64::*;
    let [o, c, npout, npin] = dims;
    let mut a = [[_mm512_setzero_ps(); DW_C]; DW_O];
    for blk in blocks.0..blocks.1 {
        // SAFETY: in bounds (checked by the caller).
        let (gb, xb) = unsafe {
            (
                gt.as_ptr().add(blk * o * npout * LANES),
                xt.as_ptr().add(blk * c * npin * LANES),
            )
        };
        for &(pix, src) in pairs {
            let mut gv = [_mm512_setzero_ps(); DW_O];
            for (q, v) in gv.iter_mut().enumerate() {
                // SAFETY: in bounds (checked by the caller).
                *v = unsafe { _mm512_loadu_ps(gb.add(((o0 + q) * npout + pix as usize) * LANES)) };
            }
            for r in 0..DW_C {
                // SAFETY: in bounds (checked by the caller).
                let xv =
                    unsafe { _mm512_loadu_ps(xb.add(((c0 + r) * npin + src as usize) * LANES)) };
                for q in 0..DW_O {
                    a[q][r] = _mm512_fmadd_ps(gv[q], xv, a[q][r]);
                }
            }
        }
    }
    let mut out = [[0.0f32; DW_C]; DW_O];
    for q in 0..DW_O {
        for r in 0..DW_C {
            let mut lanes = [0.0f32; LANES];
            // SAFETY: `lanes` holds sixteen floats.
            unsafe { _mm512_storeu_ps(lanes.as_mut_ptr(), a[q][r]) };
            out[q][r] = crate::simd::reduce_lanes(&lanes);
        }
    }
    out
}

/// Weight gradient `[o, c·kh·kw]` (needs [`dw_applies`]): the lane blocks split into one
/// fixed range per thread, the ranges' results added in order.
pub(crate) fn weight_grad(x: &[f32], gy: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let (npin, npout) = (g.h * g.w, g.ho * g.wo);
    let xt = to_lanes(x, g.b, g.c * npin);
    let gt = to_lanes(gy, g.b, o * npout);
    let by_tap = taps_by_tap(g);
    let kk = by_tap.len();
    let dims = [o, g.c, npout, npin];
    let nblk = g.b.div_ceil(LANES);
    assert!(xt.len() >= nblk * g.c * npin * LANES && gt.len() >= nblk * o * npout * LANES);
    assert!(
        by_tap
            .iter()
            .flatten()
            .all(|&(p, s)| (p as usize) < npout && (s as usize) < npin)
    );
    assert!(o.is_multiple_of(DW_O));
    let parts = if rayon::current_num_threads() > 1 && g.b * o * g.c * kk * npout >= 1 << 21 {
        rayon::current_num_threads().min(nblk)
    } else {
        1
    };
    let partial = |part: usize| -> Vec<f32> {
        let range = (part * nblk / parts, (part + 1) * nblk / parts);
        let mut dw = vec![0.0f32; o * g.c * kk];
        dw_range_dispatch(&gt, &xt, dims, range, &by_tap, &mut dw);
        dw
    };
    sum_parts_in_order(parts, partial)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::conv::{conv_dw, conv_dx, conv_fwd};

    fn rand(n: usize, seed: u64) -> Vec<f32> {
        crate::tests::randn(&[n], seed, 1.0).to_vec()
    }

    /// (b, c, o, h, k, s, p): the ResNet-18 layers at 64 px that the padded-grid kernels do not
    /// take (4×4 and 2×2 maps, stride 2, 1×1 downsampling), odd sizes and a short last block.
    const CASES: [(usize, usize, usize, usize, usize, usize, usize); 7] = [
        (16, 64, 64, 4, 3, 1, 1),
        (32, 128, 128, 2, 3, 1, 1),
        (17, 16, 32, 16, 3, 2, 1),
        (20, 32, 64, 8, 1, 2, 0),
        (16, 3, 16, 13, 7, 2, 3),
        (18, 16, 16, 5, 3, 1, 0),
        (16, 32, 16, 7, 5, 3, 2),
    ];

    struct Out {
        y: Vec<f32>,
        dx: Option<Vec<f32>>,
        dw: Vec<f32>,
    }

    fn case_data(case: usize) -> (Geom, usize, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let (b, c, o, h, k, s, p) = CASES[case];
        let ho = (h + 2 * p - k) / s + 1;
        let g = Geom {
            b,
            c,
            h,
            w: h,
            kh: k,
            kw: k,
            sh: s,
            sw: s,
            ph: p,
            pw: p,
            ho,
            wo: ho,
        };
        let sd = 10 * case as u64;
        (
            g,
            o,
            rand(b * c * h * h, sd + 1),
            rand(o * c * k * k, sd + 2),
            rand(o, sd + 3),
            rand(b * o * ho * ho, sd + 4),
        )
    }

    fn run(case: usize) -> Out {
        let (g, o, x, w, bias, gy) = case_data(case);
        Out {
            y: forward(&x, &w, Some(&bias), &g, o),
            dx: dx_applies(&g).then(|| input_grad(&gy, &w, &g, o)),
            dw: weight_grad(&x, &gy, &g, o),
        }
    }

    fn assert_close(a: &[f32], b: &[f32], what: &str) {
        crate::tests::assert_close_to_scale(a, b, 2e-6, &format!("{what} (lanes vs im2col)"));
    }

    #[test]
    fn lane_kernels_match_im2col() {
        for case in 0..CASES.len() {
            let (g, o, x, w, bias, gy) = case_data(case);
            assert!(applies(&g, o), "case {case}");
            let out = run(case);
            assert_close(
                &out.y,
                &conv_fwd(&x, &w, Some(&bias), &g, o),
                &format!("case {case} y"),
            );
            assert_eq!(out.dx.is_some(), g.c % OB == 0);
            if let Some(dx) = &out.dx {
                assert_close(dx, &conv_dx(&gy, &w, &g, o), &format!("case {case} dx"));
            }
            assert_close(
                &out.dw,
                &conv_dw(&x, &gy, &g, o),
                &format!("case {case} dw"),
            );
        }
    }

    #[test]
    fn lane_kernels_give_the_portable_bits_on_any_thread_count() {
        let pool = |n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
        };
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for case in 0..CASES.len() {
            let fast = pool(2).install(|| run(case));
            let one = pool(1).install(|| run(case));
            let portable = crate::ops::conv::with_portable_kernels(|| run(case));
            for (what, other) in [("portable", &portable), ("one thread", &one)] {
                assert_eq!(bits(&fast.y), bits(&other.y), "case {case} y vs {what}");
                assert_eq!(
                    fast.dx.as_deref().map(bits),
                    other.dx.as_deref().map(bits),
                    "case {case} dx vs {what}"
                );
            }
            assert_eq!(
                bits(&fast.dw),
                bits(&portable.dw),
                "case {case} dw vs portable"
            );
        }
    }
}
