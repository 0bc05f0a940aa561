//! Convolutions: conv1d, conv-transpose1d and conv2d (stride, zero padding, dilation 1,
//! groups 1), as im2col + one GEMM over the whole batch; narrow stride-1 conv2d layers take
//! the direct kernels of `conv2d_direct` instead.
//!
//! The batch is processed in chunks of whole images: a chunk's column matrix
//! (`[C·kh·kw, g·Ho·Wo]`, kept near 1 MiB so it stays in cache) is built, multiplied by the
//! weight `[O, C·kh·kw]` and written to the chunk's output images. Large maps use one image
//! per chunk (the product writes the output image in place); small maps group images, so the
//! deep layers of a ResNet at 84×84 (3×3 maps) still run as usefully shaped products. Chunks are spread over threads; each output value is computed by one thread, and
//! weight gradients are summed over fixed image ranges in a fixed order, so results are
//! identical between runs at the same thread count.

use super::layout::transpose_2d;
use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::gemm::{Operand, gemm};
use crate::shape::Shape;
use crate::tensor::Tensor;
use rayon::prelude::*;

/// The geometry of a 2-D convolution over a `[b, c, h, w]` input.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Geom {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub kh: usize,
    pub kw: usize,
    pub sh: usize,
    pub sw: usize,
    pub ph: usize,
    pub pw: usize,
    pub ho: usize,
    pub wo: usize,
}

impl Geom {
    /// A conv1d over `[b, c, l]` as a 2-D convolution of height 1.
    fn conv1d(
        b: usize,
        c: usize,
        l: usize,
        k: usize,
        stride: usize,
        pad: usize,
        lo: usize,
    ) -> Geom {
        Geom {
            b,
            c,
            h: 1,
            w: l,
            kh: 1,
            kw: k,
            sh: 1,
            sw: stride,
            ph: 0,
            pw: pad,
            ho: 1,
            wo: lo,
        }
    }

    /// Rows of the column matrix: c·kh·kw.
    fn k(&self) -> usize {
        self.c * self.kh * self.kw
    }
    /// Columns of the column matrix: b·ho·wo.
    fn n(&self) -> usize {
        self.b * self.ho * self.wo
    }
    /// Output positions per image.
    fn hw_out(&self) -> usize {
        self.ho * self.wo
    }

    /// The output columns `ow` whose input column `ow·s + j − p` lies in `0..w`.
    fn valid_cols(&self, j: usize) -> (usize, usize) {
        let lo = if self.pw > j {
            (self.pw - j).div_ceil(self.sw)
        } else {
            0
        };
        // Largest ow with ow·s + j − p ≤ w − 1.
        let hi = if self.w + self.pw > j {
            ((self.w + self.pw - j - 1) / self.sw + 1).min(self.wo)
        } else {
            0
        };
        (lo.min(hi), hi)
    }
}

/// `col[(c, i, j), (b′, oh, ow)] = x[b0 + b′, c, oh·sh + i − ph, ow·sw + j − pw]` (0 outside)
/// for the `nb` images from `b0`; every entry of `col` (`[k, nb·ho·wo]`) is written.
fn im2col_into(x: &[f32], g: &Geom, b0: usize, nb: usize, col: &mut [f32]) {
    let hw = g.hw_out();
    let n = nb * hw;
    let kk = g.kh * g.kw;
    for (r, row) in col.chunks_mut(n.max(1)).enumerate().take(g.k()) {
        let c = r / kk;
        let i = (r / g.kw) % g.kh;
        let j = r % g.kw;
        let (lo, hi) = g.valid_cols(j);
        for bi in 0..nb {
            let b = b0 + bi;
            let plane = &x[(b * g.c + c) * g.h * g.w..(b * g.c + c + 1) * g.h * g.w];
            for oh in 0..g.ho {
                let dst = &mut row[bi * hw + oh * g.wo..bi * hw + (oh + 1) * g.wo];
                let y = (oh * g.sh + i) as isize - g.ph as isize;
                if y < 0 || y >= g.h as isize || lo >= hi {
                    dst.fill(0.0);
                    continue;
                }
                dst[..lo].fill(0.0);
                dst[hi..].fill(0.0);
                let src = &plane[y as usize * g.w..(y as usize + 1) * g.w];
                let x0 = lo * g.sw + j - g.pw;
                if g.sw == 1 {
                    dst[lo..hi].copy_from_slice(&src[x0..x0 + (hi - lo)]);
                } else {
                    for (k, d) in dst[lo..hi].iter_mut().enumerate() {
                        *d = src[x0 + k * g.sw];
                    }
                }
            }
        }
    }
}

/// The adjoint of [`im2col_into`]: adds each entry of `col` (`[k, nb·ho·wo]`) into the input
/// position it came from, in `dx` (the `nb` images' `[nb, c, h, w]` block).
fn col2im_add(col: &[f32], g: &Geom, nb: usize, dx: &mut [f32]) {
    let hw = g.hw_out();
    let n = nb * hw;
    let plane = g.h * g.w;
    let kk = g.kh * g.kw;
    for r in 0..g.k() {
        let c = r / kk;
        let i = (r / g.kw) % g.kh;
        let j = r % g.kw;
        let (lo, hi) = g.valid_cols(j);
        if lo >= hi {
            continue;
        }
        let row = &col[r * n..(r + 1) * n];
        for bi in 0..nb {
            let img = &mut dx[(bi * g.c + c) * plane..(bi * g.c + c + 1) * plane];
            for oh in 0..g.ho {
                let y = (oh * g.sh + i) as isize - g.ph as isize;
                if y < 0 || y >= g.h as isize {
                    continue;
                }
                let src = &row[bi * hw + oh * g.wo..bi * hw + (oh + 1) * g.wo];
                let line = &mut img[y as usize * g.w..(y as usize + 1) * g.w];
                let x0 = lo * g.sw + j - g.pw;
                if g.sw == 1 {
                    for (d, s) in line[x0..x0 + (hi - lo)].iter_mut().zip(&src[lo..hi]) {
                        *d += s;
                    }
                } else {
                    for (k, s) in src[lo..hi].iter().enumerate() {
                        line[x0 + k * g.sw] += s;
                    }
                }
            }
        }
    }
}

/// `[b, o, hw] → [o, b·hw]`.
pub(crate) fn to_channel_major(y: &[f32], b: usize, o: usize, hw: usize) -> Vec<f32> {
    let mut t = vec![0.0f32; y.len()];
    for bi in 0..b {
        for oi in 0..o {
            t[(oi * b + bi) * hw..(oi * b + bi + 1) * hw]
                .copy_from_slice(&y[(bi * o + oi) * hw..(bi * o + oi + 1) * hw]);
        }
    }
    t
}

/// `[o, b·hw] → [b, o, hw]` into `y`, adding `bias[o]`.
fn scatter_channel_major(
    t: &[f32],
    b: usize,
    o: usize,
    hw: usize,
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    for bi in 0..b {
        for oi in 0..o {
            let dst = &mut y[(bi * o + oi) * hw..(bi * o + oi + 1) * hw];
            let src = &t[(oi * b + bi) * hw..(oi * b + bi + 1) * hw];
            match bias {
                Some(bs) => {
                    let v = bs[oi];
                    for (d, s) in dst.iter_mut().zip(src) {
                        *d = s + v;
                    }
                }
                None => dst.copy_from_slice(src),
            }
        }
    }
}

/// Σ over b and positions of `gy [b, o, hw]` → `[o]`, in f64.
fn bias_grad(gy: &[f32], b: usize, o: usize, hw: usize) -> Vec<f32> {
    let mut acc = vec![0.0f64; o];
    for bi in 0..b {
        for (oi, a) in acc.iter_mut().enumerate() {
            let s: f64 = gy[(bi * o + oi) * hw..(bi * o + oi + 1) * hw]
                .iter()
                .map(|&v| v as f64)
                .sum();
            *a += s;
        }
    }
    acc.into_iter().map(|v| v as f32).collect()
}

/// Images per work chunk. Two costs pull in opposite directions: a chunk's column matrix
/// (`k × g·ho·wo` floats) should stay near the 2 MiB L2 cache (measured on the 2-core build
/// machine, faer's products slow down two- to four-fold once their right operand outgrows
/// it), and every chunk streams the weight `[o, k]` once more (twice in the weight gradient),
/// so a chunk should have at least `o` columns. Large maps end up with one image per chunk
/// (the product then writes the output image in place); the deep layers of a ResNet at 84×84
/// (3×3 maps, 512 channels) take the whole batch.
fn images_per_chunk(g: &Geom, o: usize) -> usize {
    let hw = g.hw_out().max(1);
    let target_cols = (262_144 / g.k().max(1)).max(o).clamp(64, 4096);
    let per = ((target_cols + hw / 2) / hw).clamp(1, g.b.max(1));
    // At least one chunk per thread when the convolution is worth splitting: a single chunk
    // left the deep layers' column matrix, transposes and col2im on one thread, and faer's own
    // split of their products (m = o, n = b·hw, k = c·9) gained little on two.
    let threads = rayon::current_num_threads();
    if threads > 1 && g.b >= threads && o * g.k() * g.n() >= PAR_WORK {
        per.min(g.b.div_ceil(threads))
    } else {
        per
    }
}

/// Whether to spread the chunks over threads (each chunk's products then run sequentially).
fn parallel_chunks(g: &Geom, o: usize, chunks: usize) -> bool {
    chunks > 1 && rayon::current_num_threads() > 1 && o * g.k() * g.n() >= PAR_WORK
}

/// Multiply-adds from which a convolution is spread over threads.
const PAR_WORK: usize = 1 << 21;

/// Runs `run(chunk index, chunk)` on the `step`-long chunks of `out`, over threads when `par`.
///
/// In parallel on the spinning helpers ([`crate::spin`]): with a few images (inference) the
/// convolutions are short and follow each other, and waking rayon's workers for each cost more
/// than the second thread brought.
fn for_each_chunk(out: &mut [f32], step: usize, par: bool, run: impl Fn(usize, &mut [f32]) + Sync) {
    if par {
        crate::spin::for_each_chunk_mut(out, step, &run);
    } else {
        out.chunks_mut(step)
            .enumerate()
            .for_each(|(ci, c)| run(ci, c));
    }
}

/// Forward convolution: `y [b, o, ho·wo] = w [o, k] ⋆ x` (+ bias), chunk by chunk.
pub(crate) fn conv_fwd(x: &[f32], w: &[f32], bias: Option<&[f32]>, g: &Geom, o: usize) -> Vec<f32> {
    let (k, hw) = (g.k(), g.hw_out());
    let per = images_per_chunk(g, o);
    let chunks = g.b.div_ceil(per);
    let mut y = vec![0.0f32; g.b * o * hw];
    let par = parallel_chunks(g, o, chunks);
    let run = |ci: usize, ychunk: &mut [f32]| {
        let nb = ychunk.len() / (o * hw).max(1);
        let n = nb * hw;
        let mut col = vec![0.0f32; k * n];
        im2col_into(x, g, ci * per, nb, &mut col);
        let gp = if par { Some(faer::Par::Seq) } else { None };
        if nb == 1 {
            if let Some(bs) = bias {
                for (row, &v) in ychunk.chunks_mut(hw.max(1)).zip(bs) {
                    row.fill(v);
                }
            }
            gemm(
                ychunk,
                hw,
                Operand::new(w, o, k),
                Operand::new(&col, k, n),
                bias.is_some(),
                gp,
            );
        } else {
            let mut t = vec![0.0f32; o * n];
            gemm(
                &mut t,
                n,
                Operand::new(w, o, k),
                Operand::new(&col, k, n),
                false,
                gp,
            );
            scatter_channel_major(&t, nb, o, hw, bias, ychunk);
        }
    };
    for_each_chunk(&mut y, (per * o * hw).max(1), par, run);
    y
}

/// Input gradient of a convolution (also the forward of a transposed convolution):
/// `dx = col2im(wᵀ · gy)`, chunk by chunk into disjoint images.
pub(crate) fn conv_dx(gy: &[f32], w: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let (k, hw) = (g.k(), g.hw_out());
    let per = images_per_chunk(g, o);
    let chunks = g.b.div_ceil(per);
    let img = g.c * g.h * g.w;
    let mut dx = vec![0.0f32; g.b * img];
    let par = parallel_chunks(g, o, chunks);
    // wᵀ as a dense [k, o] matrix once, so every product sees an untransposed left operand.
    let wt = transpose_2d(&w[..o * k], o, k, k);
    let run = |ci: usize, dxchunk: &mut [f32]| {
        let nb = dxchunk.len() / img.max(1);
        let n = nb * hw;
        let b0 = ci * per;
        let gp = if par { Some(faer::Par::Seq) } else { None };
        let gslice = &gy[b0 * o * hw..(b0 + nb) * o * hw];
        let gt_owned;
        let gt: &[f32] = if nb == 1 {
            gslice
        } else {
            gt_owned = to_channel_major(gslice, nb, o, hw);
            &gt_owned
        };
        let mut dcol = vec![0.0f32; k * n];
        gemm(
            &mut dcol,
            n,
            Operand::new(&wt, k, o),
            Operand::new(gt, o, n),
            false,
            gp,
        );
        col2im_add(&dcol, g, nb, dxchunk);
    };
    for_each_chunk(&mut dx, (per * img).max(1), par, run);
    dx
}

/// Weight gradient of a convolution: `dw [o, k] = Σ_chunks gy_chunk · im2col(x_chunk)ᵀ`.
/// The images are split into one contiguous range per thread, each summed in order, and the
/// partial sums are added in range order: identical results at the same thread count.
pub(crate) fn conv_dw(x: &[f32], gy: &[f32], g: &Geom, o: usize) -> Vec<f32> {
    let (k, hw) = (g.k(), g.hw_out());
    let per = images_per_chunk(g, o);
    let chunks = g.b.div_ceil(per);
    let par = parallel_chunks(g, o, chunks);
    let parts = if par {
        rayon::current_num_threads().min(chunks)
    } else {
        1
    };
    let partial = |p: usize| -> Vec<f32> {
        let (c0, c1) = (p * chunks / parts, (p + 1) * chunks / parts);
        let gp = if par { Some(faer::Par::Seq) } else { None };
        let mut dw = vec![0.0f32; o * k];
        for ci in c0..c1 {
            let b0 = ci * per;
            let nb = per.min(g.b - b0);
            let n = nb * hw;
            let mut col = vec![0.0f32; k * n];
            im2col_into(x, g, b0, nb, &mut col);
            let gslice = &gy[b0 * o * hw..(b0 + nb) * o * hw];
            let gt_owned;
            let gt: &[f32] = if nb == 1 {
                gslice
            } else {
                gt_owned = to_channel_major(gslice, nb, o, hw);
                &gt_owned
            };
            gemm(
                &mut dw,
                k,
                Operand::new(gt, o, n),
                Operand::new(&col, k, n).t(),
                ci > c0,
                gp,
            );
        }
        dw
    };
    sum_parts_in_order(parts, partial)
}

/// `Σ_p partial(p)` for `p < parts`, the parts computed over threads (when more than one) and
/// added in part order: the fixed reduction every weight gradient uses.
pub(crate) fn sum_parts_in_order(
    parts: usize,
    partial: impl Fn(usize) -> Vec<f32> + Sync + Send,
) -> Vec<f32> {
    if parts <= 1 {
        return partial(0);
    }
    let sums: Vec<Vec<f32>> = (0..parts).into_par_iter().map(partial).collect();
    let mut total = sums[0].clone();
    for s in &sums[1..] {
        for (a, b) in total.iter_mut().zip(s) {
            *a += b;
        }
    }
    total
}

/// A weight `[o, r]` (r = c·kh·kw) as `[r, o]`, the layout the direct kernels broadcast from.
pub(crate) fn weight_r_major(w: &[f32], o: usize, r: usize) -> Vec<f32> {
    transpose_2d(w, o, r, r)
}

/// Tests set this (through [`with_portable_kernels`]) to run the portable kernels of
/// `conv2d_direct` and `conv2d_lanes` on an AVX-512 machine; process-wide, so that rayon's
/// workers see it too.
#[cfg(test)]
static FORCE_PORTABLE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether the direct conv2d kernels must take their portable path (only ever in tests).
#[inline]
pub(crate) fn force_portable() -> bool {
    #[cfg(test)]
    {
        FORCE_PORTABLE.load(std::sync::atomic::Ordering::Relaxed)
    }
    #[cfg(not(test))]
    {
        false
    }
}

/// Runs `f` with the direct conv2d kernels on their portable path. Callers are serialised, so
/// one test's section cannot end another's; a concurrent test that happens to run portably
/// computes the same bits (which is what the callers check).
#[cfg(test)]
pub(crate) fn with_portable_kernels<T>(f: impl FnOnce() -> T) -> T {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    FORCE_PORTABLE.store(true, std::sync::atomic::Ordering::Relaxed);
    let out = f();
    FORCE_PORTABLE.store(false, std::sync::atomic::Ordering::Relaxed);
    out
}

/// Whether `POCO_CONV2D_IM2COL=1` sends every conv2d to im2col + GEMM (read once; for A/B
/// measurements of the direct kernels, `crates/tensor/examples/resnet_probe.rs`).
fn im2col_only() -> bool {
    static ONLY: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ONLY.get_or_init(|| std::env::var("POCO_CONV2D_IM2COL").is_ok_and(|v| v == "1"))
}

/// A convolution given as the geometry of the input and a weight `[o, c·kh·kw]`.
fn conv_forward(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    g: Geom,
    o: usize,
    out_shape: Shape,
    name: &'static str,
) -> Tensor {
    let hw = g.hw_out();
    use super::conv2d_direct as direct_conv;
    // The direct kernels are for conv2d; conv1d's channels-first path stays on im2col.
    let is_2d = name == "conv2d" && !im2col_only();
    let winograd = is_2d && super::conv2d_winograd::applies(&g, o);
    let direct = is_2d && !winograd && direct_conv::applies(&g, o);
    let polyphase = is_2d && !winograd && !direct && direct_conv::polyphase_applies(&g, o);
    let lanes = is_2d && !direct && !polyphase && super::conv2d_lanes::applies(&g, o);
    let (xd, wd, bd) = (x.data(), weight.data(), bias.map(|b| b.data()));
    let mut inputs = vec![x, weight];
    if let Some(b) = bias {
        inputs.push(b);
    }
    let track = tracking(&inputs);
    // The polyphase input, kept for the weight gradient when one will be asked for.
    let mut phase = None;
    let y = if winograd {
        super::conv2d_winograd::forward(xd, wd, bd, &g, o)
    } else if direct {
        direct_conv::forward(xd, wd, bd, &g, o)
    } else if polyphase && track {
        let (y, p) = direct_conv::polyphase_forward_keep(xd, wd, bd, &g, o);
        phase = Some(p);
        y
    } else if polyphase {
        direct_conv::polyphase_forward(xd, wd, bd, &g, o)
    } else if lanes {
        super::conv2d_lanes::forward(xd, wd, bd, &g, o)
    } else {
        conv_fwd(xd, wd, bd, &g, o)
    };
    if !track {
        return Tensor::from_parts(y, out_shape);
    }
    Tensor::from_op(
        y,
        out_shape,
        name,
        inputs.into_iter().cloned().collect(),
        Box::new(move |gy, ins, needs| {
            let gx = needs[0].then(|| {
                let wd = ins[1].data();
                if winograd {
                    super::conv2d_winograd::input_grad(gy, wd, &g, o)
                } else if direct && let Some(dx) = direct_conv::input_grad(gy, wd, &g, o) {
                    dx
                } else if is_2d
                    && super::conv2d_lanes::applies(&g, o)
                    && super::conv2d_lanes::dx_applies(&g)
                {
                    super::conv2d_lanes::input_grad(gy, wd, &g, o)
                } else {
                    conv_dx(gy, wd, &g, o)
                }
            });
            let gw = needs[1].then(|| {
                if winograd {
                    super::conv2d_winograd::weight_grad(ins[0].data(), gy, &g, o)
                } else if direct {
                    direct_conv::weight_grad(ins[0].data(), gy, &g, o)
                } else if let Some(phase) = &phase {
                    direct_conv::polyphase_weight_grad_of(phase, gy, &g, o)
                } else if lanes && super::conv2d_lanes::dw_applies(&g, o) {
                    super::conv2d_lanes::weight_grad(ins[0].data(), gy, &g, o)
                } else {
                    conv_dw(ins[0].data(), gy, &g, o)
                }
            });
            let mut grads = vec![gx, gw];
            if ins.len() > 2 {
                grads.push(needs[2].then(|| bias_grad(gy, g.b, o, hw)));
            }
            Ok(grads)
        }),
    )
}

fn out_size(op: &'static str, len: usize, k: usize, s: usize, p: usize) -> Result<usize> {
    if s == 0 {
        return arg_err(op, "stride must be at least 1");
    }
    let padded = len + 2 * p;
    if padded < k {
        return shape_err(
            op,
            format!("kernel {k} is larger than the padded input {padded} ({len} + 2·{p})"),
        );
    }
    Ok((padded - k) / s + 1)
}

fn check_bias(op: &'static str, bias: Option<&Tensor>, o: usize) -> Result<()> {
    if let Some(b) = bias
        && b.shape != [o]
    {
        return shape_err(
            op,
            format!("bias {} does not fit {o} output channels", b.shape),
        );
    }
    Ok(())
}

impl Tensor {
    /// 1-D convolution (PyTorch `conv1d`, groups 1, dilation 1): input `[B, C, L]`, weight
    /// `[O, C, K]`, optional bias `[O]`; output `[B, O, (L + 2p − K)/s + 1]`.
    pub fn conv1d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Tensor> {
        let op = "conv1d";
        if self.rank() != 3 || weight.rank() != 3 || self.shape[1] != weight.shape[1] {
            return shape_err(
                op,
                format!(
                    "input {} and weight {} do not fit (expects [B, C, L] and [O, C, K])",
                    self.shape, weight.shape
                ),
            );
        }
        let (b, c, l) = (self.shape[0], self.shape[1], self.shape[2]);
        let (o, k) = (weight.shape[0], weight.shape[2]);
        check_bias(op, bias, o)?;
        let lo = out_size(op, l, k, stride, padding)?;
        if super::conv1d_cl::applies(b, lo) {
            return Ok(self.conv1d_channels_last(weight, bias, stride, padding, lo));
        }
        let g = Geom::conv1d(b, c, l, k, stride, padding, lo);
        Ok(conv_forward(
            self,
            weight,
            bias,
            g,
            o,
            Shape::from_known(&[b, o, lo]),
            op,
        ))
    }

    /// conv1d on the channels-last path (see `conv1d_cl`); shapes already checked.
    pub(crate) fn conv1d_channels_last(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
        lo: usize,
    ) -> Tensor {
        use super::conv1d_cl::{Conv1dGeom, backward, forward};
        let g = Conv1dGeom {
            b: self.shape[0],
            c: self.shape[1],
            l: self.shape[2],
            o: weight.shape[0],
            k: weight.shape[2],
            stride,
            pad: padding,
            lo,
        };
        let out_shape = Shape::from_known(&[g.b, g.o, lo]);
        let mut inputs = vec![self, weight];
        if let Some(b) = bias {
            inputs.push(b);
        }
        let track = tracking(&inputs);
        let (y, col, wr) = forward(self.data(), weight.data(), bias.map(|b| b.data()), &g);
        if !track {
            return Tensor::from_parts(y, out_shape);
        }
        Tensor::from_op(
            y,
            out_shape,
            "conv1d",
            inputs.into_iter().cloned().collect(),
            Box::new(move |gy, ins, needs| {
                let (gx, gw) = backward(gy, &wr, &col, &g, needs[0], needs[1]);
                let mut grads = vec![gx, gw];
                if ins.len() > 2 {
                    grads.push(needs[2].then(|| bias_grad(gy, g.b, g.o, g.lo)));
                }
                Ok(grads)
            }),
        )
    }

    /// conv1d forced onto the channels-first path (the one single samples take), for tests
    /// that compare the two.
    #[cfg(test)]
    pub(crate) fn conv1d_channels_first(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Tensor {
        let (b, c, l) = (self.shape[0], self.shape[1], self.shape[2]);
        let (o, k) = (weight.shape[0], weight.shape[2]);
        let lo = (l + 2 * padding - k) / stride + 1;
        let g = Geom::conv1d(b, c, l, k, stride, padding, lo);
        conv_forward(
            self,
            weight,
            bias,
            g,
            o,
            Shape::from_known(&[b, o, lo]),
            "conv1d",
        )
    }

    /// 2-D convolution (PyTorch `conv2d`, groups 1, dilation 1), the same stride and padding
    /// on both axes: input `[B, C, H, W]`, weight `[O, C, kh, kw]`, optional bias `[O]`.
    pub fn conv2d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Tensor> {
        let op = "conv2d";
        if self.rank() != 4 || weight.rank() != 4 || self.shape[1] != weight.shape[1] {
            return shape_err(
                op,
                format!(
                    "input {} and weight {} do not fit (expects [B, C, H, W] and [O, C, kh, kw])",
                    self.shape, weight.shape
                ),
            );
        }
        let (b, c, h, w) = (self.shape[0], self.shape[1], self.shape[2], self.shape[3]);
        let (o, kh, kw) = (weight.shape[0], weight.shape[2], weight.shape[3]);
        check_bias(op, bias, o)?;
        let ho = out_size(op, h, kh, stride, padding)?;
        let wo = out_size(op, w, kw, stride, padding)?;
        let g = Geom {
            b,
            c,
            h,
            w,
            kh,
            kw,
            sh: stride,
            sw: stride,
            ph: padding,
            pw: padding,
            ho,
            wo,
        };
        Ok(conv_forward(
            self,
            weight,
            bias,
            g,
            o,
            Shape::from_known(&[b, o, ho, wo]),
            op,
        ))
    }

    /// 1-D transposed convolution (PyTorch `conv_transpose1d`, groups 1, dilation 1): input
    /// `[B, Cin, L]`, weight `[Cin, Cout, K]`, optional bias `[Cout]`; output
    /// `[B, Cout, (L − 1)s − 2p + K + output_padding]`. It is the input-gradient of a conv1d
    /// with the same weight, computed as GEMM + col2im.
    pub fn conv_transpose1d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: usize,
        padding: usize,
        output_padding: usize,
    ) -> Result<Tensor> {
        let op = "conv_transpose1d";
        if self.rank() != 3 || weight.rank() != 3 || self.shape[1] != weight.shape[0] {
            return shape_err(
                op,
                format!(
                    "input {} and weight {} do not fit (expects [B, Cin, L] and [Cin, Cout, K])",
                    self.shape, weight.shape
                ),
            );
        }
        if stride == 0 {
            return arg_err(op, "stride must be at least 1");
        }
        if output_padding >= stride {
            return arg_err(
                op,
                format!("output_padding {output_padding} must be smaller than the stride {stride}"),
            );
        }
        let (b, cin, l) = (self.shape[0], self.shape[1], self.shape[2]);
        let (cout, k) = (weight.shape[1], weight.shape[2]);
        check_bias(op, bias, cout)?;
        let full = (l.max(1) - 1) * stride + k + output_padding;
        if l == 0 || full < 2 * padding + 1 {
            return shape_err(
                op,
                format!(
                    "input {} with kernel {k}, stride {stride}, padding {padding} gives no output",
                    self.shape
                ),
            );
        }
        let lout = full - 2 * padding;
        // The equivalent conv maps [B, Cout, lout] → [B, Cin, l] with the same weight
        // ([Cin, Cout·K] as a conv weight); this op is that conv's input gradient.
        let g = Geom {
            b,
            c: cout,
            h: 1,
            w: lout,
            kh: 1,
            kw: k,
            sh: 1,
            sw: stride,
            ph: 0,
            pw: padding,
            ho: 1,
            wo: l,
        };
        let mut y = conv_dx(self.data(), weight.data(), &g, cin);
        if let Some(bs) = bias {
            for (row, &v) in y.chunks_mut(lout).zip(bs.data().iter().cycle()) {
                for e in row {
                    *e += v;
                }
            }
        }
        let out_shape = Shape::from_known(&[b, cout, lout]);
        let mut inputs = vec![self, weight];
        if let Some(bs) = bias {
            inputs.push(bs);
        }
        if !tracking(&inputs) {
            return Ok(Tensor::from_parts(y, out_shape));
        }
        Ok(Tensor::from_op(
            y,
            out_shape,
            op,
            inputs.into_iter().cloned().collect(),
            Box::new(move |gy, ins, needs| {
                let gx = needs[0].then(|| conv_fwd(gy, ins[1].data(), None, &g, cin));
                let gw = needs[1].then(|| conv_dw(gy, ins[0].data(), &g, cin));
                let mut grads = vec![gx, gw];
                if ins.len() > 2 {
                    grads.push(needs[2].then(|| bias_grad(gy, b, cout, lout)));
                }
                Ok(grads)
            }),
        ))
    }
}
