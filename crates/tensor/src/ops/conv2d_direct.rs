//! Direct 2-D convolution with stride 1 for narrow layers (16–64 channels on 8×8 maps or
//! larger), forward, input gradient and weight gradient, without a column matrix.
//!
//! With `O` output channels, im2col writes and reads `C·kh·kw` floats for every `O·C·kh·kw`
//! multiply-adds: at the 16-channel first stage of a width-16 ResNet-18 (PoCoDP3 w/o PoseEst's
//! tactile trunk) building the column matrix cost about as much as the product. Here each
//! image is copied once into a zero-padded plane of row length `Wp = W + 2p` (plus slack), and
//! the output is computed on the *extended* grid `q = oh·Wp + ow` (`ow < Wp`, the columns
//! `ow ≥ Wo` are discarded): tap `(i, j)` of position `q` reads padded element `q + i·Wp + j`,
//! so sixteen consecutive positions are one contiguous load, multiplied by a broadcast weight
//! into sixteen accumulators, one per output channel of the block (256 running sums in
//! registers). Each output is one chain of fused multiply-adds over `(c, i, j)` in order.
//!
//! - input gradient: the same kernel on `gy` padded by `k − 1 − p` with the weights flipped and
//!   transposed (`dx = gy ⋆ rot180(w)ᵀ`),
//! - weight gradient: `dw[o, (c, i, j)] = Σ_b Σ_q gy_ext[o, q] · x_pad[c, q + i·Wp + j]`, with
//!   sixteen lane accumulators per weight (4 × 4 weights per register block), summed over a
//!   fixed range of images per thread and reduced in a fixed order.
//!
//! A stride-2 layer with a large kernel (the 7×7 ResNet stem) runs as the stride-1 convolution
//! of its four polyphase components ([`polyphase_applies`]).
//!
//! Work is split over images (forward, input gradient) or fixed image ranges (weight gradient),
//! so results are identical between runs at the same thread count; like every kernel built with
//! [`simd_dispatch!`](crate::simd_dispatch), machines without FMA round differently.

use super::conv::{Geom, force_portable, sum_parts_in_order, weight_r_major};
use crate::simd::{LANES, madd, reduce_lanes};

/// Output channels per register block.
const OB: usize = 16;

/// Whether the direct kernels compute this stride-1 convolution (its output channels in
/// blocks of [`OB`], square kernel and padding, output rows of at least 8, narrow enough
/// that im2col dominates, and at least as much padding as the gradient needs).
pub(crate) fn applies(g: &Geom, o: usize) -> bool {
    g.sh == 1
        && g.sw == 1
        && g.kh == g.kw
        && g.ph == g.pw
        && g.ph < g.kh
        && o.is_multiple_of(OB)
        && (OB..=64).contains(&o)
        && g.c <= 64
        && g.wo >= 8
        && g.ho >= 8
}

/// Whether the input gradient can also run direct (its "output" channels are the input's).
fn dx_applies(g: &Geom) -> bool {
    g.c.is_multiple_of(OB)
}

/// Zero-padded copies of `n` planes per image: planes of `row = w + 2p` columns and
/// `rows = h + 2p` rows, each plane `plane` floats long (slack for the last vector's overrun),
/// image after image.
pub(crate) struct Padded {
    data: Vec<f32>,
    n: usize,
    plane: usize,
    row: usize,
}

impl Padded {
    /// The row and plane lengths of an `h × w` plane padded by `p` for a `k`-wide kernel.
    fn dims(h: usize, w: usize, p: usize, k: usize) -> (usize, usize) {
        let row = w + 2 * p;
        (row, (h + 2 * p) * row + k + LANES)
    }

    /// One image `src` `[n, h, w]` (n planes) padded by `p` on every side.
    fn new(src: &[f32], n: usize, h: usize, w: usize, p: usize, k: usize) -> Padded {
        let (row, plane) = Padded::dims(h, w, p, k);
        let mut data = vec![0.0f32; n * plane];
        for ci in 0..n {
            for y in 0..h {
                let d = ci * plane + (y + p) * row + p;
                copy_row(
                    &mut data[d..d + w],
                    &src[(ci * h + y) * w..(ci * h + y + 1) * w],
                );
            }
        }
        Padded {
            data,
            n,
            plane,
            row,
        }
    }

    /// Image `bi`'s planes.
    fn image(&self, bi: usize) -> &[f32] {
        &self.data[bi * self.n * self.plane..(bi + 1) * self.n * self.plane]
    }
}

/// `dst.copy_from_slice(src)` for the short rows of a feature map, without a `memcpy` call
/// per row (rows of 8–64 floats, where the call cost as much as the copy).
#[inline(always)]
fn copy_row(dst: &mut [f32], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s;
    }
}

/// The extended grid's length for `ho` output rows of `row` columns, rounded up to vectors.
fn ext_len(ho: usize, row: usize) -> usize {
    (ho * row).div_ceil(LANES) * LANES
}

/// Where the kernels read and write, one entry per vector of sixteen output positions.
///
/// When the output rows are a whole number of vectors (`wo` a multiple of 16: the 16×16 and
/// 32×32 maps of the tactile trunk), each vector is sixteen columns of one output row, read at
/// `oh·row + col` in the padded planes and written straight into the layer's `[ho, wo]`
/// planes. Otherwise the vectors tile the extended grid `q = oh·row + ow` (`ow < row`), whose
/// `row − wo` padding columns per row are computed and discarded.
struct Positions {
    /// Offset of each vector's first position in a padded plane.
    x: Vec<usize>,
    /// Offset of the same vector in an output plane.
    out: Vec<usize>,
    /// Floats per output plane (`ho·wo`, or the extended grid's length).
    stride: usize,
    /// Whether the output planes are the layer's own (else the extended grid).
    exact: bool,
}

impl Positions {
    fn new(ho: usize, wo: usize, row: usize) -> Positions {
        if wo.is_multiple_of(LANES) {
            let per = wo / LANES;
            let (x, out) = (0..ho * per)
                .map(|v| {
                    let (oh, col) = (v / per, (v % per) * LANES);
                    (oh * row + col, oh * wo + col)
                })
                .unzip();
            Positions {
                x,
                out,
                stride: ho * wo,
                exact: true,
            }
        } else {
            let lr = ext_len(ho, row);
            let q: Vec<usize> = (0..lr).step_by(LANES).collect();
            Positions {
                x: q.clone(),
                out: q,
                stride: lr,
                exact: false,
            }
        }
    }
}

/// The forward kernel's taps: `(x offset, weight offset)` of every `(c, i, j)` that `keep`
/// admits, in that order; `x offset = c·plane + i·row + j` in the padded planes, `weight
/// offset = ((c·k + i)·k + j)·o` in the `[c·k·k, o]` weight.
fn fwd_taps(
    c: usize,
    k: usize,
    plane: usize,
    row: usize,
    o: usize,
    keep: impl Fn(usize, usize, usize) -> bool,
) -> Vec<(usize, usize)> {
    let mut taps = Vec::with_capacity(c * k * k);
    for ci in 0..c {
        for i in 0..k {
            for j in 0..k {
                if keep(ci, i, j) {
                    taps.push((ci * plane + i * row + j, ((ci * k + i) * k + j) * o));
                }
            }
        }
    }
    taps
}

/// `out[oc·stride + out_pos[v] + l] = Σ_taps wp[wo + oc] · x[x_pos[v] + xo + l]` for every
/// vector `v`, lane `l < 16` and `oc < o` (a multiple of [`OB`]), the taps `(xo, wo)` in order.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn fwd_kernel<const FMA: bool>(
    x: &[f32],
    taps: &[(usize, usize)],
    wp: &[f32],
    o: usize,
    x_pos: &[usize],
    out_pos: &[usize],
    stride: usize,
    out: &mut [f32],
) {
    for (&qx, &qo) in x_pos.iter().zip(out_pos) {
        for ob in (0..o).step_by(OB) {
            let mut acc = [[0.0f32; LANES]; OB];
            for &(xo, wo) in taps {
                let xv: &[f32; LANES] = x[qx + xo..qx + xo + LANES].try_into().unwrap();
                let wr: &[f32; OB] = wp[wo + ob..wo + ob + OB].try_into().unwrap();
                for t in 0..OB {
                    for l in 0..LANES {
                        acc[t][l] = madd::<FMA>(wr[t], xv[l], acc[t][l]);
                    }
                }
            }
            for (t, a) in acc.iter().enumerate() {
                out[(ob + t) * stride + qo..(ob + t) * stride + qo + LANES].copy_from_slice(a);
            }
        }
    }
}

crate::simd_dispatch!(fn fwd_portable(x: &[f32], taps: &[(usize, usize)], wp: &[f32], o: usize, x_pos: &[usize], out_pos: &[usize], stride: usize, out: &mut [f32]) => fwd_kernel);

/// [`fwd_kernel`] with explicit AVX-512 registers where the CPU has them (LLVM does not keep
/// the portable kernel's 16 × 16 accumulators in registers), else the portable kernel: the same
/// fused multiply-adds in the same order, so the same bits as its FMA build.
fn fwd_dispatch(
    x: &[f32],
    taps: &[(usize, usize)],
    wp: &[f32],
    o: usize,
    pos: &Positions,
    out: &mut [f32],
) {
    // Every load and store below stays inside the slices (checked here once).
    let max_xo = taps.iter().map(|t| t.0).max().unwrap_or(0);
    let max_wo = taps.iter().map(|t| t.1).max().unwrap_or(0);
    let max_qx = pos.x.iter().copied().max().unwrap_or(0);
    let max_qo = pos.out.iter().copied().max().unwrap_or(0);
    assert!(x.len() >= max_qx + max_xo + LANES && wp.len() >= max_wo + o);
    assert!(max_qo + LANES <= pos.stride && out.len() >= o * pos.stride);
    assert!(o.is_multiple_of(OB) && pos.x.len() == pos.out.len());
    #[cfg(target_arch = "x86_64")]
    if !force_portable() && crate::simd::simd_level() == crate::simd::SimdLevel::Avx512 {
        // SAFETY: AVX-512F detected at run time; bounds asserted above.
        unsafe { avx512::fwd(x, taps, wp, o, &pos.x, &pos.out, pos.stride, out) };
        return;
    }
    fwd_portable(x, taps, wp, o, &pos.x, &pos.out, pos.stride, out)
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{DW_O, DW_R, LANES, OB};
    use std::arch::x86_64::*;

    /// See [`super::fwd_kernel`]; bounds are the caller's.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn fwd(
        x: &[f32],
        taps: &[(usize, usize)],
        wp: &[f32],
        o: usize,
        x_pos: &[usize],
        out_pos: &[usize],
        stride: usize,
        out: &mut [f32],
    ) {
        let (xp, wpp, ep) = (x.as_ptr(), wp.as_ptr(), out.as_mut_ptr());
        for (&qx, &qo) in x_pos.iter().zip(out_pos) {
            for ob in (0..o).step_by(OB) {
                let mut acc = [_mm512_setzero_ps(); OB];
                for &(xo, wo) in taps {
                    // SAFETY: in bounds by the caller's assertions.
                    unsafe {
                        let xv = _mm512_loadu_ps(xp.add(qx + xo));
                        let wr = wpp.add(wo + ob);
                        for (t, a) in acc.iter_mut().enumerate() {
                            *a = _mm512_fmadd_ps(_mm512_set1_ps(*wr.add(t)), xv, *a);
                        }
                    }
                }
                for (t, a) in acc.iter().enumerate() {
                    // SAFETY: in bounds by the caller's assertions.
                    unsafe { _mm512_storeu_ps(ep.add((ob + t) * stride + qo), *a) };
                }
            }
        }
    }

    /// See [`super::dw_block`]; bounds are the caller's.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn dw_block<const R: usize>(
        gy: &[f32],
        stride: usize,
        g_pos: &[usize],
        x_pos: &[usize],
        o0: usize,
        x: &[f32],
        off: &[usize],
        r0: usize,
        nr: usize,
        acc: &mut [f32],
    ) {
        let (gp, xp, ap) = (gy.as_ptr(), x.as_ptr(), acc.as_mut_ptr());
        let mut a = [[_mm512_setzero_ps(); R]; DW_O];
        for (t, at) in a.iter_mut().enumerate() {
            for (u, au) in at.iter_mut().enumerate() {
                // SAFETY: in bounds by the caller's assertions.
                *au = unsafe { _mm512_loadu_ps(ap.add(((o0 + t) * nr + r0 + u) * LANES)) };
            }
        }
        for (&qg, &qx) in g_pos.iter().zip(x_pos) {
            let mut gv = [_mm512_setzero_ps(); DW_O];
            for (t, v) in gv.iter_mut().enumerate() {
                // SAFETY: in bounds by the caller's assertions.
                *v = unsafe { _mm512_loadu_ps(gp.add((o0 + t) * stride + qg)) };
            }
            for u in 0..R {
                // SAFETY: in bounds by the caller's assertions.
                let xv = unsafe { _mm512_loadu_ps(xp.add(off[u] + qx)) };
                for t in 0..DW_O {
                    a[t][u] = _mm512_fmadd_ps(gv[t], xv, a[t][u]);
                }
            }
        }
        for (t, at) in a.iter().enumerate() {
            for (u, au) in at.iter().enumerate() {
                // SAFETY: in bounds by the caller's assertions.
                unsafe { _mm512_storeu_ps(ap.add(((o0 + t) * nr + r0 + u) * LANES), *au) };
            }
        }
    }

    const _: () = assert!(DW_R == 4);
}

/// The images a direct kernel reads: `[b, c, h, w]` as given (each image padded by `p` when
/// its turn comes), or already padded.
enum Images<'a> {
    Raw {
        x: &'a [f32],
        c: usize,
        h: usize,
        w: usize,
        p: usize,
        k: usize,
    },
    Padded(&'a Padded),
}

impl Images<'_> {
    /// `(row, plane)` of the padded planes.
    fn dims(&self) -> (usize, usize) {
        match *self {
            Images::Raw { h, w, p, k, .. } => Padded::dims(h, w, p, k),
            Images::Padded(p) => (p.row, p.plane),
        }
    }

    /// Runs `f` on image `bi`'s padded planes.
    fn with_image<R>(&self, bi: usize, f: impl FnOnce(&[f32]) -> R) -> R {
        match *self {
            Images::Raw { x, c, h, w, p, k } => {
                let img = c * h * w;
                f(&Padded::new(&x[bi * img..(bi + 1) * img], c, h, w, p, k).data)
            }
            Images::Padded(p) => f(p.image(bi)),
        }
    }
}

/// A stride-1 convolution of one padded image `xp` (rows of `row` floats) at the positions
/// `pos` through `taps` with packed weights `wp` `[c·k·k, o]` into `y` `[o, ho, wo]` (plus
/// `bias`).
#[allow(clippy::too_many_arguments)]
fn conv_image(
    xp: &[f32],
    row: usize,
    pos: &Positions,
    ho: usize,
    wo: usize,
    taps: &[(usize, usize)],
    wp: &[f32],
    o: usize,
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    if pos.exact {
        fwd_dispatch(xp, taps, wp, o, pos, y);
        if let Some(b) = bias {
            for (plane, &v) in y.chunks_exact_mut(ho * wo).zip(b) {
                for d in plane {
                    *d += v;
                }
            }
        }
        return;
    }
    let mut ext = vec![0.0f32; o * pos.stride];
    fwd_dispatch(xp, taps, wp, o, pos, &mut ext);
    for oc in 0..o {
        let v = bias.map_or(0.0, |b| b[oc]);
        for oh in 0..ho {
            let src = &ext[oc * pos.stride + oh * row..oc * pos.stride + oh * row + wo];
            let dst = &mut y[(oc * ho + oh) * wo..(oc * ho + oh + 1) * wo];
            for (d, s) in dst.iter_mut().zip(src) {
                *d = s + v;
            }
        }
    }
}

/// Runs `conv_image` on every image of the batch, over threads when there is enough work:
/// `c` input channels, a `k`-wide kernel, `[o, ho, wo]` out per image.
#[allow(clippy::too_many_arguments)]
fn conv_batch(
    images: &Images,
    b: usize,
    c: usize,
    k: usize,
    ho: usize,
    wo: usize,
    taps: &[(usize, usize)],
    wp: &[f32],
    o: usize,
    bias: Option<&[f32]>,
) -> Vec<f32> {
    let img_out = o * ho * wo;
    let (row, _) = images.dims();
    // The same positions for every image: built once per batch.
    let pos = Positions::new(ho, wo, row);
    let mut y = vec![0.0f32; b * img_out];
    let run = |bi: usize, yi: &mut [f32]| {
        images.with_image(bi, |xp| {
            conv_image(xp, row, &pos, ho, wo, taps, wp, o, bias, yi)
        })
    };
    if b > 1 && rayon::current_num_threads() > 1 && b * img_out * c * k * k >= 1 << 21 {
        // On the spinning helpers: a batch of a few images (inference) is a chain of short
        // convolutions, where waking rayon's workers each time costs more than it brings.
        crate::spin::for_each_chunk_mut(&mut y, img_out, &run);
    } else {
        y.chunks_mut(img_out)
            .enumerate()
            .for_each(|(bi, yi)| run(bi, yi));
    }
    y
}

/// Forward: `y [b, o, ho, wo]`.
pub(crate) fn forward(x: &[f32], w: &[f32], bias: Option<&[f32]>, g: &Geom, o: usize) -> Vec<f32> {
    let (k, p) = (g.kh, g.ph);
    let wp = weight_r_major(w, o, g.c * k * k);
    let images = Images::Raw {
        x,
        c: g.c,
        h: g.h,
        w: g.w,
        p,
        k,
    };
    let (row, plane) = images.dims();
    let taps = fwd_taps(g.c, k, plane, row, o, |_, _, _| true);
    conv_batch(&images, g.b, g.c, k, g.ho, g.wo, &taps, &wp, o, bias)
}

/// Input gradient, or `None` when its channel count does not fit the direct kernel.
pub(crate) fn input_grad(gy: &[f32], w: &[f32], g: &Geom, o: usize) -> Option<Vec<f32>> {
    if !dx_applies(g) {
        return None;
    }
    let k = g.kh;
    let kk = k * k;
    // dx[c] = Σ_(o, i′, j′) w[o, c, k−1−i′, k−1−j′] · gy_pad[o, y + i′, x + j′], padding k−1−p:
    // packed as [(o, i′, j′), c].
    let mut wp = vec![0.0f32; o * kk * g.c];
    for oc in 0..o {
        for ci in 0..g.c {
            for i in 0..k {
                for j in 0..k {
                    let src = ((oc * g.c + ci) * k + (k - 1 - i)) * k + (k - 1 - j);
                    wp[((oc * k + i) * k + j) * g.c + ci] = w[src];
                }
            }
        }
    }
    let images = Images::Raw {
        x: gy,
        c: o,
        h: g.ho,
        w: g.wo,
        p: k - 1 - g.ph,
        k,
    };
    let (row, plane) = images.dims();
    let taps = fwd_taps(o, k, plane, row, g.c, |_, _, _| true);
    Some(conv_batch(
        &images, g.b, o, k, g.h, g.w, &taps, &wp, g.c, None,
    ))
}

/// Whether a stride-2 convolution with a large kernel runs as the stride-1 direct convolution
/// of its four polyphase components: with `x_(c, πi, πj)[u, v] = x_pad[c, 2u + πi, 2v + πj]`,
/// `y = Σ w[o, c, 2a + πi, 2b + πj] · x_(c, πi, πj)[oh + a, ow + b]`, a ⌈k/2⌉-wide kernel over
/// 4·C channels. Of its `4·⌈k/2⌉²` taps per input channel only those with `2a + πi < k` and
/// `2b + πj < k` carry a weight (for the ResNet stem, 7×7 over 3 channels, 147 of 192), and only
/// those are computed; the strided gather of im2col, most of the stem's time there, is gone.
pub(crate) fn polyphase_applies(g: &Geom, o: usize) -> bool {
    g.sh == 2
        && g.sw == 2
        && g.kh == g.kw
        && g.kh >= 5
        && g.ph == g.pw
        && applies(&phase_geom(g), o)
}

/// The stride-1 geometry of the polyphase components (no padding: it is inside them).
fn phase_geom(g: &Geom) -> Geom {
    let kq = g.kh.div_ceil(2);
    Geom {
        c: 4 * g.c,
        h: g.ho + kq - 1,
        w: g.wo + kq - 1,
        kh: kq,
        kw: kq,
        sh: 1,
        sw: 1,
        ph: 0,
        pw: 0,
        ..*g
    }
}

/// Whether tap `(a, b)` of polyphase channel `pc` (`= 4c + 2πi + πj`) carries a weight of a
/// `k`-wide kernel.
fn phase_tap_live(pc: usize, a: usize, b: usize, k: usize) -> bool {
    let (pi, pj) = ((pc % 4) / 2, pc % 2);
    2 * a + pi < k && 2 * b + pj < k
}

/// `x` `[b, c, h, w]` as its polyphase components `[b, 4c, hq, wq]` (zero outside the input),
/// laid out as the direct kernels' padded planes (no further padding).
fn phase_input(x: &[f32], g: &Geom, q: &Geom) -> Padded {
    let (row, plane) = Padded::dims(q.h, q.w, 0, q.kh);
    let mut data = vec![0.0f32; g.b * q.c * plane];
    for bc in 0..g.b * g.c {
        let src = &x[bc * g.h * g.w..(bc + 1) * g.h * g.w];
        for ph in 0..4 {
            let (pi, pj) = (ph / 2, ph % 2);
            let dst = &mut data[(bc * 4 + ph) * plane..(bc * 4 + ph) * plane + q.h * q.w];
            for u in 0..q.h {
                let y = (2 * u + pi) as isize - g.ph as isize;
                if y < 0 || y >= g.h as isize {
                    continue;
                }
                let line = &src[y as usize * g.w..(y as usize + 1) * g.w];
                for (v, d) in dst[u * q.w..(u + 1) * q.w].iter_mut().enumerate() {
                    let xx = (2 * v + pj) as isize - g.pw as isize;
                    if xx >= 0 && xx < g.w as isize {
                        *d = line[xx as usize];
                    }
                }
            }
        }
    }
    Padded {
        data,
        n: q.c,
        plane,
        row,
    }
}

/// Index of `w[o, c, i, j]` in the polyphase weight `[o, 4c, kq, kq]`.
fn phase_index(o: usize, c: usize, i: usize, j: usize, g: &Geom, kq: usize) -> usize {
    (((o * g.c + c) * 4 + (i % 2) * 2 + j % 2) * kq + i / 2) * kq + j / 2
}

/// Forward of a stride-2 convolution through its polyphase components.
pub(crate) fn polyphase_forward(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    g: &Geom,
    o: usize,
) -> Vec<f32> {
    polyphase_forward_keep(x, w, bias, g, o).0
}

/// [`polyphase_forward`], also returning the polyphase input for
/// [`polyphase_weight_grad_of`] (so the backward pass does not build it again).
pub(crate) fn polyphase_forward_keep(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    g: &Geom,
    o: usize,
) -> (Vec<f32>, Padded) {
    let q = phase_geom(g);
    let (k, kq) = (g.kh, q.kh);
    let mut wq = vec![0.0f32; o * q.c * kq * kq];
    for oc in 0..o {
        for ci in 0..g.c {
            for i in 0..k {
                for j in 0..k {
                    wq[phase_index(oc, ci, i, j, g, kq)] = w[((oc * g.c + ci) * k + i) * k + j];
                }
            }
        }
    }
    let wp = weight_r_major(&wq, o, q.c * kq * kq);
    let phase = phase_input(x, g, &q);
    let taps = fwd_taps(q.c, kq, phase.plane, phase.row, o, |pc, a, b| {
        phase_tap_live(pc, a, b, k)
    });
    let y = conv_batch(
        &Images::Padded(&phase),
        g.b,
        q.c,
        kq,
        g.ho,
        g.wo,
        &taps,
        &wp,
        o,
        bias,
    );
    (y, phase)
}

/// Weight gradient of a stride-2 convolution through its polyphase components (the tests'
/// entry; the training graph keeps the forward pass's polyphase input).
#[cfg(test)]
fn polyphase_weight_grad(x: &[f32], gy: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    polyphase_weight_grad_of(&phase_input(x, g, &phase_geom(g)), gy, g, o)
}

/// [`polyphase_weight_grad`] from the polyphase input that [`polyphase_forward_keep`] built.
pub(crate) fn polyphase_weight_grad_of(phase: &Padded, gy: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let q = phase_geom(g);
    let (k, kq) = (g.kh, q.kh);
    let rows: Vec<usize> = (0..q.c * kq * kq)
        .filter(|&r| phase_tap_live(r / (kq * kq), (r / kq) % kq, r % kq, k))
        .collect();
    let dq = weight_grad_rows(&Images::Padded(phase), gy, &q, o, &rows);
    let mut dw = vec![0.0f32; o * g.c * k * k];
    let nq = rows.len();
    let mut at = vec![usize::MAX; q.c * kq * kq];
    for (n, &r) in rows.iter().enumerate() {
        at[r] = n;
    }
    for oc in 0..o {
        for ci in 0..g.c {
            for i in 0..k {
                for j in 0..k {
                    let r = phase_index(0, ci, i, j, g, kq);
                    dw[((oc * g.c + ci) * k + i) * k + j] = dq[oc * nq + at[r]];
                }
            }
        }
    }
    dw
}

/// Weight rows per register block of the weight-gradient kernel, and output channels.
const DW_R: usize = 4;
const DW_O: usize = 4;

/// Adds `Σ_v gy[oc·stride + g_pos[v] + l] · x[off[r] + x_pos[v] + l]` into lane `l` of
/// `acc[(oc·nr + r)·LANES ..]` for all `oc < o`, `r < nr`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dw_kernel<const FMA: bool>(
    gy: &[f32],
    stride: usize,
    g_pos: &[usize],
    x_pos: &[usize],
    o: usize,
    x: &[f32],
    off: &[usize],
    nr: usize,
    acc: &mut [f32],
) {
    for o0 in (0..o).step_by(DW_O) {
        let mut r0 = 0;
        while r0 < nr {
            if r0 + DW_R <= nr {
                dw_block::<FMA, DW_R>(
                    gy,
                    stride,
                    g_pos,
                    x_pos,
                    o0,
                    x,
                    &off[r0..r0 + DW_R],
                    r0,
                    nr,
                    acc,
                );
                r0 += DW_R;
            } else {
                dw_block::<FMA, 1>(
                    gy,
                    stride,
                    g_pos,
                    x_pos,
                    o0,
                    x,
                    &off[r0..r0 + 1],
                    r0,
                    nr,
                    acc,
                );
                r0 += 1;
            }
        }
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dw_block<const FMA: bool, const R: usize>(
    gy: &[f32],
    stride: usize,
    g_pos: &[usize],
    x_pos: &[usize],
    o0: usize,
    x: &[f32],
    off: &[usize],
    r0: usize,
    nr: usize,
    acc: &mut [f32],
) {
    let mut a = [[[0.0f32; LANES]; R]; DW_O];
    for (t, at) in a.iter_mut().enumerate() {
        for (u, au) in at.iter_mut().enumerate() {
            let s = ((o0 + t) * nr + r0 + u) * LANES;
            au.copy_from_slice(&acc[s..s + LANES]);
        }
    }
    for (&qg, &qx) in g_pos.iter().zip(x_pos) {
        let mut gv = [[0.0f32; LANES]; DW_O];
        for (t, v) in gv.iter_mut().enumerate() {
            v.copy_from_slice(&gy[(o0 + t) * stride + qg..(o0 + t) * stride + qg + LANES]);
        }
        for u in 0..R {
            let xv: &[f32; LANES] = x[off[u] + qx..off[u] + qx + LANES].try_into().unwrap();
            for t in 0..DW_O {
                for l in 0..LANES {
                    a[t][u][l] = madd::<FMA>(gv[t][l], xv[l], a[t][u][l]);
                }
            }
        }
    }
    for (t, at) in a.iter().enumerate() {
        for (u, au) in at.iter().enumerate() {
            let s = ((o0 + t) * nr + r0 + u) * LANES;
            acc[s..s + LANES].copy_from_slice(au);
        }
    }
}

crate::simd_dispatch!(fn dw_portable(gy: &[f32], stride: usize, g_pos: &[usize], x_pos: &[usize], o: usize, x: &[f32], off: &[usize], nr: usize, acc: &mut [f32]) => dw_kernel);

/// [`dw_kernel`] with explicit AVX-512 registers where the CPU has them, else the portable
/// kernel (same operations in the same order).
#[allow(clippy::too_many_arguments)]
fn dw_dispatch(
    gy: &[f32],
    stride: usize,
    g_pos: &[usize],
    x_pos: &[usize],
    o: usize,
    x: &[f32],
    off: &[usize],
    acc: &mut [f32],
) {
    let nr = off.len();
    let max = |v: &[usize]| v.iter().copied().max().unwrap_or(0);
    assert!(g_pos.len() == x_pos.len() && x.len() >= max(off) + max(x_pos) + LANES);
    assert!(o >= 1 && gy.len() >= (o - 1) * stride + max(g_pos) + LANES);
    assert!(acc.len() >= o * nr * LANES && o.is_multiple_of(DW_O));
    #[cfg(target_arch = "x86_64")]
    if !force_portable() && crate::simd::simd_level() == crate::simd::SimdLevel::Avx512 {
        for o0 in (0..o).step_by(DW_O) {
            let mut r0 = 0;
            while r0 < nr {
                // SAFETY: AVX-512F detected at run time; bounds asserted above.
                unsafe {
                    if r0 + DW_R <= nr {
                        let off = &off[r0..r0 + DW_R];
                        avx512::dw_block::<DW_R>(gy, stride, g_pos, x_pos, o0, x, off, r0, nr, acc);
                        r0 += DW_R;
                    } else {
                        let off = &off[r0..r0 + 1];
                        avx512::dw_block::<1>(gy, stride, g_pos, x_pos, o0, x, off, r0, nr, acc);
                        r0 += 1;
                    }
                }
            }
        }
        return;
    }
    dw_portable(gy, stride, g_pos, x_pos, o, x, off, nr, acc)
}

/// Weight gradient `[o, c·k·k]`: the images split into one fixed range per thread, each range's
/// lane sums accumulated image by image, the ranges' lane sums added in order, then each
/// weight's sixteen lanes reduced pairwise.
pub(crate) fn weight_grad(x: &[f32], gy: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let images = Images::Raw {
        x,
        c: g.c,
        h: g.h,
        w: g.w,
        p: g.ph,
        k: g.kh,
    };
    let rows: Vec<usize> = (0..g.c * g.kh * g.kw).collect();
    weight_grad_rows(&images, gy, g, o, &rows)
}

/// The weight gradient's rows `rows` (indices `(c·k + i)·k + j` into `[c·k·k]`), `[o,
/// rows.len()]`: see [`weight_grad`].
fn weight_grad_rows(images: &Images, gy: &[f32], g: &Geom, o: usize, rows: &[usize]) -> Vec<f32> {
    let k = g.kh;
    let nr = rows.len();
    let img_out = o * g.ho * g.wo;
    let work = g.b * img_out * nr;
    let parts = if rayon::current_num_threads() > 1 && work >= 1 << 21 {
        rayon::current_num_threads().min(g.b)
    } else {
        1
    };
    let (row, plane) = images.dims();
    let pos = Positions::new(g.ho, g.wo, row);
    let off: Vec<usize> = rows
        .iter()
        .map(|&r| (r / (k * k)) * plane + ((r / k) % k) * row + r % k)
        .collect();
    let partial = |part: usize| -> Vec<f32> {
        let (b0, b1) = (part * g.b / parts, (part + 1) * g.b / parts);
        let mut acc = vec![0.0f32; o * nr * LANES];
        // gy on the extended grid, zero in the discarded columns and the tail (unused when
        // the output rows are whole vectors: the kernel then reads gy itself).
        let mut gext = if pos.exact {
            Vec::new()
        } else {
            vec![0.0f32; o * pos.stride]
        };
        for bi in b0..b1 {
            let gi = &gy[bi * img_out..(bi + 1) * img_out];
            if !pos.exact {
                for oc in 0..o {
                    for oh in 0..g.ho {
                        let s = (oc * g.ho + oh) * g.wo;
                        let d = oc * pos.stride + oh * row;
                        copy_row(&mut gext[d..d + g.wo], &gi[s..s + g.wo]);
                    }
                }
            }
            let gsrc = if pos.exact { gi } else { &gext[..] };
            images.with_image(bi, |xp| {
                dw_dispatch(gsrc, pos.stride, &pos.out, &pos.x, o, xp, &off, &mut acc)
            });
        }
        acc
    };
    let total = sum_parts_in_order(parts, partial);
    total
        .chunks_exact(LANES)
        .map(|l| reduce_lanes(l.try_into().unwrap()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::conv::{conv_dw, conv_dx, conv_fwd};

    fn geom(b: usize, c: usize, h: usize, w: usize, k: usize, p: usize) -> Geom {
        Geom {
            b,
            c,
            h,
            w,
            kh: k,
            kw: k,
            sh: 1,
            sw: 1,
            ph: p,
            pw: p,
            ho: h + 2 * p + 1 - k,
            wo: w + 2 * p + 1 - k,
        }
    }

    fn rand(n: usize, seed: u64) -> Vec<f32> {
        crate::tests::randn(&[n], seed, 1.0).to_vec()
    }

    fn assert_close(a: &[f32], b: &[f32], what: &str) {
        crate::tests::assert_close_to_scale(a, b, 2e-6, &format!("{what} (direct vs im2col)"));
    }

    /// (b, c, o, h, w, k, p): the ResNet-18 stage shapes at width 16 and 32, an odd-sized map
    /// without padding, 3 input channels (the input gradient falls back to im2col), a 5×5
    /// kernel, 48 outputs (three register blocks) and a 1×1 kernel.
    const CASES: [(usize, usize, usize, usize, usize, usize, usize); 7] = [
        (3, 16, 16, 16, 16, 3, 1),
        (2, 32, 32, 8, 8, 3, 1),
        (2, 32, 16, 10, 12, 3, 0),
        (2, 3, 32, 11, 11, 5, 2),
        (1, 16, 48, 9, 8, 3, 1),
        (2, 64, 64, 8, 8, 3, 1),
        (2, 16, 16, 9, 9, 1, 0),
    ];

    struct Out {
        y: Vec<f32>,
        dx: Option<Vec<f32>>,
        dw: Vec<f32>,
    }

    fn run_direct(case: usize) -> Out {
        let (b, c, o, h, w, k, p) = CASES[case];
        let g = geom(b, c, h, w, k, p);
        let s = 10 * case as u64;
        let (x, wt, bias) = (
            rand(b * c * h * w, s + 1),
            rand(o * c * k * k, s + 2),
            rand(o, s + 3),
        );
        let gy = rand(b * o * g.ho * g.wo, s + 4);
        Out {
            y: forward(&x, &wt, Some(&bias), &g, o),
            dx: input_grad(&gy, &wt, &g, o),
            dw: weight_grad(&x, &gy, &g, o),
        }
    }

    #[test]
    fn direct_kernels_match_im2col_forward_and_gradients() {
        for (case, &(b, c, o, h, w, k, p)) in CASES.iter().enumerate() {
            let g = geom(b, c, h, w, k, p);
            assert!(applies(&g, o), "case {case} should take the direct path");
            let s = 10 * case as u64;
            let (x, wt, bias) = (
                rand(b * c * h * w, s + 1),
                rand(o * c * k * k, s + 2),
                rand(o, s + 3),
            );
            let gy = rand(b * o * g.ho * g.wo, s + 4);
            let d = run_direct(case);
            let what = |t: &str| format!("case {case} {t}");
            assert_close(&d.y, &conv_fwd(&x, &wt, Some(&bias), &g, o), &what("y"));
            assert_eq!(d.dx.is_some(), c % OB == 0, "case {case}: direct dx");
            if let Some(dx) = &d.dx {
                assert_close(dx, &conv_dx(&gy, &wt, &g, o), &what("dx"));
            }
            assert_close(&d.dw, &conv_dw(&x, &gy, &g, o), &what("dw"));
        }
    }

    #[test]
    fn avx512_kernels_give_the_portable_kernels_bits() {
        for case in 0..CASES.len() {
            let fast = run_direct(case);
            let portable = crate::ops::conv::with_portable_kernels(|| run_direct(case));
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fast.y), bits(&portable.y), "case {case} y");
            assert_eq!(
                fast.dx.as_deref().map(bits),
                portable.dx.as_deref().map(bits),
                "case {case} dx"
            );
            assert_eq!(bits(&fast.dw), bits(&portable.dw), "case {case} dw");
        }
    }

    #[test]
    fn direct_results_do_not_depend_on_the_run_and_forward_not_on_threads() {
        let pool = |n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
        };
        for case in [0usize, 1] {
            let one = pool(1).install(|| run_direct(case));
            let two = pool(2).install(|| run_direct(case));
            let again = pool(2).install(|| run_direct(case));
            assert_eq!(one.y, two.y, "case {case}: forward, 1 vs 2 threads");
            assert_eq!(
                one.dx, two.dx,
                "case {case}: input gradient, 1 vs 2 threads"
            );
            assert_eq!(two.dw, again.dw, "case {case}: weight gradient, two runs");
        }
    }

    #[test]
    fn polyphase_stride_2_matches_im2col() {
        // The ResNet stem at 64 px (7×7, stride 2, padding 3), an odd input size, a 5×5 kernel.
        for (case, &(b, c, o, h, k, p)) in [
            (2usize, 3usize, 16usize, 64usize, 7usize, 3usize),
            (1, 3, 32, 37, 7, 3),
            (2, 4, 16, 21, 5, 2),
        ]
        .iter()
        .enumerate()
        {
            let ho = (h + 2 * p - k) / 2 + 1;
            let g = Geom {
                sh: 2,
                sw: 2,
                ho,
                wo: ho,
                ..geom(b, c, h, h, k, p)
            };
            assert!(polyphase_applies(&g, o), "case {case}");
            let s = 100 + 10 * case as u64;
            let (x, wt, bias) = (
                rand(b * c * h * h, s + 1),
                rand(o * c * k * k, s + 2),
                rand(o, s + 3),
            );
            let gy = rand(b * o * ho * ho, s + 4);
            let what = |t: &str| format!("polyphase case {case} {t}");
            assert_close(
                &polyphase_forward(&x, &wt, Some(&bias), &g, o),
                &conv_fwd(&x, &wt, Some(&bias), &g, o),
                &what("y"),
            );
            assert_close(
                &polyphase_weight_grad(&x, &gy, &g, o),
                &conv_dw(&x, &gy, &g, o),
                &what("dw"),
            );
        }
        let g3 = Geom {
            sh: 2,
            sw: 2,
            ho: 8,
            wo: 8,
            ..geom(2, 16, 16, 16, 3, 1)
        };
        assert!(!polyphase_applies(&g3, 32), "3×3 stride 2 stays on im2col");
    }

    #[test]
    fn only_narrow_stride_1_layers_take_the_direct_path() {
        let g = geom(2, 16, 16, 16, 3, 1);
        assert!(applies(&g, 16) && applies(&g, 64));
        assert!(!applies(&g, 24), "outputs not in blocks of 16");
        assert!(!applies(&g, 128), "wide layers stay on the GEMM");
        assert!(!applies(&Geom { sh: 2, sw: 2, ..g }, 16), "stride 2");
        assert!(!applies(&geom(2, 16, 4, 4, 3, 1), 16), "4×4 maps");
        assert!(!applies(&geom(2, 128, 16, 16, 3, 1), 16), "wide input");
    }
}
