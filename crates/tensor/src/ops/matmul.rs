//! Matrix products: `matmul` (2-D and batched with broadcast batch dims) and the fused
//! `linear` (x·Wᵀ + b) that Linear layers use.

use crate::autograd::tracking;
use crate::error::{Result, shape_err};
use crate::gemm::{Operand, gemm, par_for};
use crate::ops::binary::Plan;
use crate::shape::{Shape, broadcast_shapes};
use crate::tensor::Tensor;
use faer::Par;
use rayon::prelude::*;

/// How the batch dims of a batched product line up.
struct Batches {
    m: usize,
    k: usize,
    n: usize,
    /// For each output batch, the index of the A matrix and of the B matrix.
    pairs: Vec<(usize, usize)>,
    a_count: usize,
    b_count: usize,
}

impl Batches {
    fn a_is_identity(&self) -> bool {
        self.a_count == self.pairs.len()
    }
    fn b_is_identity(&self) -> bool {
        self.b_count == self.pairs.len()
    }
}

fn plan(a: &Shape, b: &Shape) -> Result<(Shape, Batches)> {
    if a.rank() < 2 || b.rank() < 2 {
        return shape_err(
            "matmul",
            format!("{a} × {b}: both operands need at least 2 dimensions"),
        );
    }
    let (m, k) = (a[a.rank() - 2], a[a.rank() - 1]);
    let (k2, n) = (b[b.rank() - 2], b[b.rank() - 1]);
    if k != k2 {
        return shape_err(
            "matmul",
            format!("{a} × {b}: inner dimensions {k} and {k2} differ"),
        );
    }
    let ab = Shape::from_known(&a[..a.rank() - 2]);
    let bb = Shape::from_known(&b[..b.rank() - 2]);
    let ob = match broadcast_shapes("matmul", &ab, &bb) {
        Ok(s) => s,
        Err(_) => {
            return shape_err(
                "matmul",
                format!("{a} × {b}: batch dimensions {ab} and {bb} do not broadcast"),
            );
        }
    };
    let mut pairs = Vec::with_capacity(ob.numel());
    Plan::new(&ob, &ab, &bb).for_each_run(|_, oa, obb, len, ia, ib| {
        for i in 0..len {
            pairs.push((oa + i * ia, obb + i * ib));
        }
    });
    let mut out_dims = ob.dims().to_vec();
    out_dims.push(m);
    out_dims.push(n);
    let out = Shape::new(&out_dims)?;
    Ok((
        out,
        Batches {
            m,
            k,
            n,
            pairs,
            a_count: ab.numel(),
            b_count: bb.numel(),
        },
    ))
}

/// `dst[t] = op(A)[ai] · op(B)[bi]` over the batch pairs, where each matrix of A is
/// `ar × ac` (stored) and likewise B; `ta`/`tb` transpose the stored matrices.
#[allow(clippy::too_many_arguments)]
fn batched_gemm(
    dst: &mut [f32],
    (dm, dn): (usize, usize),
    a: &[f32],
    (ar, ac, ta): (usize, usize, bool),
    b: &[f32],
    (br, bc, tb): (usize, usize, bool),
    pairs: &[(usize, usize)],
) {
    let (sa, sb, sd) = (ar * ac, br * bc, dm * dn);
    let inner = if ta { ar } else { ac };
    let per = dm * dn * inner;
    let one = |d: &mut [f32], &(ia, ib): &(usize, usize), par: Option<Par>| {
        let mut oa = Operand::new(&a[ia * sa..(ia + 1) * sa], ar, ac);
        let mut ob = Operand::new(&b[ib * sb..(ib + 1) * sb], br, bc);
        if ta {
            oa = oa.t();
        }
        if tb {
            ob = ob.t();
        }
        gemm(d, dn, oa, ob, false, par);
    };
    if pairs.len() > 1 && matches!(par_for(dm, dn, inner), Par::Seq) && per * pairs.len() >= 1 << 16
    {
        dst.par_chunks_mut(sd.max(1))
            .zip(pairs.par_iter())
            .for_each(|(d, p)| one(d, p, Some(Par::Seq)));
    } else {
        for (t, p) in pairs.iter().enumerate() {
            one(&mut dst[t * sd..(t + 1) * sd], p, None);
        }
    }
}

impl Tensor {
    /// Matrix product over the last two dims: `[…, m, k] × […, k, n] → […, m, n]`, with the
    /// batch dims (all but the last two) broadcast NumPy-style. Runs on faer; products of at
    /// least 128³ multiply-adds use both cores.
    pub fn matmul(&self, other: &Tensor) -> Result<Tensor> {
        let (out, bt) = plan(&self.shape, &other.shape)?;
        let (m, k, n) = (bt.m, bt.k, bt.n);
        let mut data = vec![0.0f32; out.numel()];
        let flat = bt.b_count == 1 && bt.a_is_identity();
        if flat {
            // B is one matrix: fold A's batch into its rows, one product.
            let rows = bt.a_count * m;
            gemm(
                &mut data,
                n,
                Operand::new(self.data(), rows, k),
                Operand::new(other.data(), k, n),
                false,
                None,
            );
        } else {
            batched_gemm(
                &mut data,
                (m, n),
                self.data(),
                (m, k, false),
                other.data(),
                (k, n, false),
                &bt.pairs,
            );
        }
        if !tracking(&[self, other]) {
            return Ok(Tensor::from_parts(data, out));
        }
        Ok(Tensor::from_op(
            data,
            out,
            "matmul",
            vec![self.clone(), other.clone()],
            Box::new(move |g, ins, needs| {
                let (a, b) = (ins[0].data(), ins[1].data());
                let mut ga = None;
                let mut gb = None;
                if flat {
                    let rows = bt.a_count * m;
                    if needs[0] {
                        let mut d = vec![0.0f32; rows * k];
                        gemm(
                            &mut d,
                            k,
                            Operand::new(g, rows, n),
                            Operand::new(b, k, n).t(),
                            false,
                            None,
                        );
                        ga = Some(d);
                    }
                    if needs[1] {
                        let mut d = vec![0.0f32; k * n];
                        gemm(
                            &mut d,
                            n,
                            Operand::new(a, rows, k).t(),
                            Operand::new(g, rows, n),
                            false,
                            None,
                        );
                        gb = Some(d);
                    }
                    return Ok(vec![ga, gb]);
                }
                if needs[0] {
                    let mut d = vec![0.0f32; bt.a_count * m * k];
                    if bt.a_is_identity() {
                        // dA[t] = dC[t]·B[bi]ᵀ, each t distinct.
                        let pairs: Vec<(usize, usize)> = bt
                            .pairs
                            .iter()
                            .enumerate()
                            .map(|(t, &(_, ib))| (t, ib))
                            .collect();
                        batched_gemm(&mut d, (m, k), g, (m, n, false), b, (k, n, true), &pairs);
                    } else {
                        for (t, &(ia, ib)) in bt.pairs.iter().enumerate() {
                            gemm(
                                &mut d[ia * m * k..(ia + 1) * m * k],
                                k,
                                Operand::new(&g[t * m * n..(t + 1) * m * n], m, n),
                                Operand::new(&b[ib * k * n..(ib + 1) * k * n], k, n).t(),
                                true,
                                None,
                            );
                        }
                    }
                    ga = Some(d);
                }
                if needs[1] {
                    let mut d = vec![0.0f32; bt.b_count * k * n];
                    if bt.b_is_identity() {
                        let pairs: Vec<(usize, usize)> = bt
                            .pairs
                            .iter()
                            .enumerate()
                            .map(|(t, &(ia, _))| (ia, t))
                            .collect();
                        batched_gemm(&mut d, (k, n), a, (m, k, true), g, (m, n, false), &pairs);
                    } else {
                        for (t, &(ia, ib)) in bt.pairs.iter().enumerate() {
                            gemm(
                                &mut d[ib * k * n..(ib + 1) * k * n],
                                n,
                                Operand::new(&a[ia * m * k..(ia + 1) * m * k], m, k).t(),
                                Operand::new(&g[t * m * n..(t + 1) * m * n], m, n),
                                true,
                                None,
                            );
                        }
                    }
                    gb = Some(d);
                }
                Ok(vec![ga, gb])
            }),
        ))
    }

    /// The affine map of a Linear layer, `y = x·Wᵀ + b`, fused in one op: `x` is
    /// `[…, in]`, `weight` is `[out, in]` (PyTorch's layout), `bias` is `[out]`; `y` is
    /// `[…, out]`.
    pub fn linear(&self, weight: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
        if weight.rank() != 2 || self.rank() == 0 || self.shape[self.rank() - 1] != weight.shape[1]
        {
            return shape_err(
                "linear",
                format!(
                    "input {} does not fit weight {} (expects [out, in] with in = the input's last dim)",
                    self.shape, weight.shape
                ),
            );
        }
        let (nout, nin) = (weight.shape[0], weight.shape[1]);
        if let Some(b) = bias
            && b.shape != [nout]
        {
            return shape_err(
                "linear",
                format!(
                    "bias {} does not fit weight {} (expects [{nout}])",
                    b.shape, weight.shape
                ),
            );
        }
        let rows = self.numel() / nin.max(1);
        let out_shape = self.shape.with_dim(self.rank() - 1, nout);
        let mut data = vec![0.0f32; rows * nout];
        if let Some(b) = bias {
            for r in data.chunks_exact_mut(nout.max(1)) {
                r.copy_from_slice(b.data());
            }
        }
        gemm(
            &mut data,
            nout,
            Operand::new(self.data(), rows, nin),
            Operand::new(weight.data(), nout, nin).t(),
            bias.is_some(),
            None,
        );
        let mut inputs = vec![self, weight];
        if let Some(b) = bias {
            inputs.push(b);
        }
        if !tracking(&inputs) {
            return Ok(Tensor::from_parts(data, out_shape));
        }
        Ok(Tensor::from_op(
            data,
            out_shape,
            "linear",
            inputs.into_iter().cloned().collect(),
            Box::new(move |g, ins, needs| {
                let (x, w) = (ins[0].data(), ins[1].data());
                let gx = needs[0].then(|| {
                    let mut d = vec![0.0f32; rows * nin];
                    gemm(
                        &mut d,
                        nin,
                        Operand::new(g, rows, nout),
                        Operand::new(w, nout, nin),
                        false,
                        None,
                    );
                    d
                });
                let gw = needs[1].then(|| {
                    let mut d = vec![0.0f32; nout * nin];
                    gemm(
                        &mut d,
                        nin,
                        Operand::new(g, rows, nout).t(),
                        Operand::new(x, rows, nin),
                        false,
                        None,
                    );
                    d
                });
                let mut grads = vec![gx, gw];
                if ins.len() > 2 {
                    grads.push(needs[2].then(|| {
                        let mut acc = vec![0.0f64; nout];
                        for r in g.chunks_exact(nout.max(1)) {
                            for (a, &v) in acc.iter_mut().zip(r) {
                                *a += v as f64;
                            }
                        }
                        acc.into_iter().map(|v| v as f32).collect()
                    }));
                }
                Ok(grads)
            }),
        ))
    }
}
