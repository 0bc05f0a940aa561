//! Shape and layout ops: reshape, permute/transpose, concat, split, narrow, index-select,
//! gather, stack, broadcast.

use crate::autograd::tracking;
use crate::error::{Result, arg_err, shape_err};
use crate::shape::{MAX_RANK, Shape, broadcast_shapes, check_axis};
use crate::tensor::Tensor;
use rayon::prelude::*;

/// `src` read as `[rows, cols]` with row stride `ld ≥ cols` (row-major), transposed to a dense
/// `[cols, rows]`, in 32 × 32 blocks (a plain loop writes every value to another cache line:
/// at the 512-channel layers' 2.4 M weights it was a few per cent of a two-thread training
/// pass, on one thread), the blocks of output rows split over threads when large. It only
/// moves values.
pub(crate) fn transpose_2d(src: &[f32], rows: usize, cols: usize, ld: usize) -> Vec<f32> {
    const BS: usize = 32;
    let mut out = vec![0.0f32; rows * cols];
    if rows == 0 || cols == 0 {
        return out;
    }
    assert!(
        ld >= cols && src.len() >= (rows - 1) * ld + cols,
        "transpose_2d: {rows} × {cols} values with row stride {ld} from {}",
        src.len()
    );
    // Output rows c0..c0 + BS (input columns) per task.
    let block = |bi: usize, dst: &mut [f32]| {
        let c0 = bi * BS;
        let nc = dst.len() / rows;
        for r0 in (0..rows).step_by(BS) {
            for r in r0..(r0 + BS).min(rows) {
                let s = &src[r * ld + c0..r * ld + c0 + nc];
                for (j, &v) in s.iter().enumerate() {
                    dst[j * rows + r] = v;
                }
            }
        }
    };
    if rows * cols >= 1 << 18 && rayon::current_num_threads() > 1 {
        out.par_chunks_mut(BS * rows)
            .enumerate()
            .for_each(|(bi, d)| block(bi, d));
    } else {
        out.chunks_mut(BS * rows)
            .enumerate()
            .for_each(|(bi, d)| block(bi, d));
    }
    out
}

/// Copies `x` (shape `dims`) into the order given by `perm` (out dim i = in dim perm[i]).
fn permute_data(x: &[f32], dims: &[usize], perm: &[usize]) -> Vec<f32> {
    let r = dims.len();
    let in_strides = Shape::from_known(dims).strides();
    let mut od = [0usize; MAX_RANK];
    let mut os = [0usize; MAX_RANK];
    for i in 0..r {
        od[i] = dims[perm[i]];
        os[i] = in_strides[perm[i]];
    }
    let n = x.len();
    let mut out = vec![0.0f32; n];
    if r == 0 || n == 0 {
        out.copy_from_slice(x);
        return out;
    }
    let inner = od[r - 1];
    let is = os[r - 1];
    let mut idx = [0usize; MAX_RANK];
    let mut off = 0usize;
    let mut o = 0usize;
    while o < n {
        let dst = &mut out[o..o + inner];
        if is == 1 {
            dst.copy_from_slice(&x[off..off + inner]);
        } else {
            for (k, d) in dst.iter_mut().enumerate() {
                *d = x[off + k * is];
            }
        }
        o += inner;
        for d in (0..r - 1).rev() {
            idx[d] += 1;
            off += os[d];
            if idx[d] < od[d] {
                break;
            }
            off -= os[d] * od[d];
            idx[d] = 0;
        }
    }
    out
}

impl Tensor {
    /// The same data with a new shape of the same element count (no copy; the gradient is
    /// reshaped back). See [`Tensor::flatten_from`] for the common case.
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        let s = Shape::new(shape)?;
        if s.numel() != self.numel() {
            return shape_err(
                "reshape",
                format!(
                    "{} ({} elements) cannot become {s} ({} elements)",
                    self.shape,
                    self.numel(),
                    s.numel()
                ),
            );
        }
        if !tracking(&[self]) {
            return Ok(Tensor {
                data: self.data.clone(),
                shape: s,
                node: None,
            });
        }
        Ok(Tensor::from_op_shared(
            self.data.clone(),
            s,
            "reshape",
            vec![self.clone()],
            Box::new(|g, _, _| Ok(vec![Some(g.to_vec())])),
        ))
    }

    /// Merges dims `axis..` into one: `[B, C, H, W].flatten_from(1)` → `[B, C·H·W]`.
    pub fn flatten_from(&self, axis: usize) -> Result<Tensor> {
        if axis > self.rank() {
            return arg_err(
                "flatten_from",
                format!("axis {axis} is out of range for shape {}", self.shape),
            );
        }
        let mut d: Vec<usize> = self.dims()[..axis].to_vec();
        d.push(self.dims()[axis..].iter().product());
        self.reshape(&d)
    }

    /// Inserts a size-1 dimension at `axis` (0 ≤ axis ≤ rank).
    pub fn unsqueeze(&self, axis: usize) -> Result<Tensor> {
        if axis > self.rank() {
            return arg_err(
                "unsqueeze",
                format!("axis {axis} is out of range for shape {}", self.shape),
            );
        }
        let mut d = self.dims().to_vec();
        d.insert(axis, 1);
        self.reshape(&d)
    }

    /// Removes dimension `axis`, which must have size 1.
    pub fn squeeze(&self, axis: usize) -> Result<Tensor> {
        check_axis("squeeze", &self.shape, axis)?;
        if self.shape[axis] != 1 {
            return shape_err(
                "squeeze",
                format!(
                    "dimension {axis} of {} has size {}, not 1",
                    self.shape, self.shape[axis]
                ),
            );
        }
        let mut d = self.dims().to_vec();
        d.remove(axis);
        self.reshape(&d)
    }

    /// Reorders dimensions: output dimension i is input dimension `perm[i]` (copies).
    pub fn permute(&self, perm: &[usize]) -> Result<Tensor> {
        let r = self.rank();
        let mut seen = [false; MAX_RANK];
        if perm.len() != r
            || perm
                .iter()
                .any(|&p| p >= r || std::mem::replace(&mut seen[p], true))
        {
            return arg_err(
                "permute",
                format!(
                    "{perm:?} is not a permutation of the {r} dims of {}",
                    self.shape
                ),
            );
        }
        let out_dims: Vec<usize> = perm.iter().map(|&p| self.shape[p]).collect();
        let out_shape = Shape::from_known(&out_dims);
        let data = permute_data(self.data(), self.dims(), perm);
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, out_shape));
        }
        let mut inv = vec![0usize; r];
        for (i, &p) in perm.iter().enumerate() {
            inv[p] = i;
        }
        Ok(Tensor::from_op(
            data,
            out_shape,
            "permute",
            vec![self.clone()],
            Box::new(move |g, _, _| Ok(vec![Some(permute_data(g, &out_dims, &inv))])),
        ))
    }

    /// Swaps two dimensions (copies).
    pub fn transpose(&self, a: usize, b: usize) -> Result<Tensor> {
        check_axis("transpose", &self.shape, a)?;
        check_axis("transpose", &self.shape, b)?;
        let mut perm: Vec<usize> = (0..self.rank()).collect();
        perm.swap(a, b);
        self.permute(&perm)
    }

    /// The transpose of a matrix (rank 2).
    pub fn t(&self) -> Result<Tensor> {
        if self.rank() != 2 {
            return shape_err("t", format!("needs a matrix, got shape {}", self.shape));
        }
        self.transpose(0, 1)
    }

    /// Joins tensors along `axis`; all other dims must agree.
    pub fn concat(tensors: &[&Tensor], axis: usize) -> Result<Tensor> {
        let Some(first) = tensors.first() else {
            return arg_err("concat", "needs at least one tensor");
        };
        check_axis("concat", &first.shape, axis)?;
        let mut total = 0usize;
        for t in tensors {
            let ok = t.rank() == first.rank()
                && (0..first.rank()).all(|i| i == axis || t.shape[i] == first.shape[i]);
            if !ok {
                return shape_err(
                    "concat",
                    format!("{} and {} differ outside axis {axis}", first.shape, t.shape),
                );
            }
            total += t.shape[axis];
        }
        let out_shape = first.shape.with_dim(axis, total);
        let (outer, _, inner) = out_shape.split_at_axis(axis);
        let mut data = vec![0.0f32; out_shape.numel()];
        let row = total * inner;
        let mut col = 0usize;
        for t in tensors {
            let w = t.shape[axis] * inner;
            let x = t.data();
            for o in 0..outer {
                data[o * row + col..o * row + col + w].copy_from_slice(&x[o * w..(o + 1) * w]);
            }
            col += w;
        }
        let inputs: Vec<&Tensor> = tensors.to_vec();
        if !tracking(&inputs) {
            return Ok(Tensor::from_parts(data, out_shape));
        }
        let widths: Vec<usize> = tensors.iter().map(|t| t.shape[axis] * inner).collect();
        Ok(Tensor::from_op(
            data,
            out_shape,
            "concat",
            tensors.iter().map(|t| (*t).clone()).collect(),
            Box::new(move |g, _, needs| {
                let mut col = 0usize;
                let mut grads = Vec::with_capacity(widths.len());
                for (&w, &need) in widths.iter().zip(needs) {
                    if need {
                        let mut gi = vec![0.0f32; outer * w];
                        for o in 0..outer {
                            gi[o * w..(o + 1) * w]
                                .copy_from_slice(&g[o * row + col..o * row + col + w]);
                        }
                        grads.push(Some(gi));
                    } else {
                        grads.push(None);
                    }
                    col += w;
                }
                Ok(grads)
            }),
        ))
    }

    /// Stacks equally shaped tensors along a new dimension `axis`.
    pub fn stack(tensors: &[&Tensor], axis: usize) -> Result<Tensor> {
        let Some(first) = tensors.first() else {
            return arg_err("stack", "needs at least one tensor");
        };
        for t in tensors {
            if t.shape != first.shape {
                return shape_err("stack", format!("{} and {} differ", first.shape, t.shape));
            }
        }
        let expanded: Vec<Tensor> = tensors
            .iter()
            .map(|t| t.unsqueeze(axis))
            .collect::<Result<_>>()?;
        let refs: Vec<&Tensor> = expanded.iter().collect();
        Tensor::concat(&refs, axis)
    }

    /// The slice `start..start + len` of dimension `axis` (copies).
    pub fn narrow(&self, axis: usize, start: usize, len: usize) -> Result<Tensor> {
        check_axis("narrow", &self.shape, axis)?;
        let size = self.shape[axis];
        if start.checked_add(len).is_none_or(|e| e > size) {
            return arg_err(
                "narrow",
                format!(
                    "{start}..{} is out of range for dimension {axis} (size {size}) of {}",
                    start.saturating_add(len),
                    self.shape
                ),
            );
        }
        let (outer, _, inner) = self.shape.split_at_axis(axis);
        let out_shape = self.shape.with_dim(axis, len);
        let x = self.data();
        let (row, w, off) = (size * inner, len * inner, start * inner);
        let mut data = vec![0.0f32; outer * w];
        for o in 0..outer {
            data[o * w..(o + 1) * w].copy_from_slice(&x[o * row + off..o * row + off + w]);
        }
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, out_shape));
        }
        let numel = self.numel();
        Ok(Tensor::from_op(
            data,
            out_shape,
            "narrow",
            vec![self.clone()],
            Box::new(move |g, _, _| {
                let mut gx = vec![0.0f32; numel];
                for o in 0..outer {
                    gx[o * row + off..o * row + off + w].copy_from_slice(&g[o * w..(o + 1) * w]);
                }
                Ok(vec![Some(gx)])
            }),
        ))
    }

    /// Splits dimension `axis` into consecutive pieces of the given sizes (which must add up
    /// to the dimension).
    pub fn split(&self, sizes: &[usize], axis: usize) -> Result<Vec<Tensor>> {
        check_axis("split", &self.shape, axis)?;
        let total: usize = sizes.iter().sum();
        if total != self.shape[axis] {
            return shape_err(
                "split",
                format!(
                    "sizes {sizes:?} add up to {total}, but dimension {axis} of {} is {}",
                    self.shape, self.shape[axis]
                ),
            );
        }
        let mut start = 0;
        let mut out = Vec::with_capacity(sizes.len());
        for &s in sizes {
            out.push(self.narrow(axis, start, s)?);
            start += s;
        }
        Ok(out)
    }

    /// Splits dimension `axis` into `n` equal pieces.
    pub fn chunk(&self, n: usize, axis: usize) -> Result<Vec<Tensor>> {
        check_axis("chunk", &self.shape, axis)?;
        if n == 0 || !self.shape[axis].is_multiple_of(n) {
            return shape_err(
                "chunk",
                format!(
                    "dimension {axis} of {} does not split into {n} equal pieces",
                    self.shape
                ),
            );
        }
        self.split(&vec![self.shape[axis] / n; n], axis)
    }

    /// Selects entries `indices` along `axis` (repeats allowed): the output's `axis` has
    /// `indices.len()` entries. The gradient adds up over repeats.
    pub fn index_select(&self, axis: usize, indices: &[usize]) -> Result<Tensor> {
        check_axis("index_select", &self.shape, axis)?;
        let size = self.shape[axis];
        if let Some(&bad) = indices.iter().find(|&&i| i >= size) {
            return arg_err(
                "index_select",
                format!(
                    "index {bad} is out of range for dimension {axis} (size {size}) of {}",
                    self.shape
                ),
            );
        }
        let (outer, _, inner) = self.shape.split_at_axis(axis);
        let k = indices.len();
        let out_shape = self.shape.with_dim(axis, k);
        let x = self.data();
        let mut data = vec![0.0f32; outer * k * inner];
        for o in 0..outer {
            for (j, &i) in indices.iter().enumerate() {
                let src = (o * size + i) * inner;
                data[(o * k + j) * inner..(o * k + j + 1) * inner]
                    .copy_from_slice(&x[src..src + inner]);
            }
        }
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, out_shape));
        }
        let numel = self.numel();
        let indices = indices.to_vec();
        Ok(Tensor::from_op(
            data,
            out_shape,
            "index_select",
            vec![self.clone()],
            Box::new(move |g, _, _| {
                let mut gx = vec![0.0f32; numel];
                for o in 0..outer {
                    for (j, &i) in indices.iter().enumerate() {
                        let dst = (o * size + i) * inner;
                        let src = (o * k + j) * inner;
                        for t in 0..inner {
                            gx[dst + t] += g[src + t];
                        }
                    }
                }
                Ok(vec![Some(gx)])
            }),
        ))
    }

    /// `torch.gather`: `out[i₀…, j, …] = self[i₀…, index[i₀…, j, …], …]` along `axis`, where
    /// `index` (row-major, shape `index_shape`) has the rank of `self` and, on the other axes,
    /// sizes not larger than `self`'s. The output has `index_shape`.
    pub fn gather(&self, axis: usize, index: &[usize], index_shape: &[usize]) -> Result<Tensor> {
        check_axis("gather", &self.shape, axis)?;
        let is = Shape::new(index_shape)?;
        if is.rank() != self.rank()
            || is.numel() != index.len()
            || (0..self.rank()).any(|i| i != axis && is[i] > self.shape[i])
        {
            return shape_err(
                "gather",
                format!(
                    "index of shape {is} ({} values) does not fit input {} along axis {axis}",
                    index.len(),
                    self.shape
                ),
            );
        }
        let size = self.shape[axis];
        if let Some(&bad) = index.iter().find(|&&i| i >= size) {
            return arg_err(
                "gather",
                format!(
                    "index {bad} is out of range for dimension {axis} (size {size}) of {}",
                    self.shape
                ),
            );
        }
        // Source offset of each output element.
        let xs = self.shape.strides();
        let r = self.rank();
        let mut src = vec![0usize; index.len()];
        let mut idx = [0usize; MAX_RANK];
        for (n, s) in src.iter_mut().enumerate() {
            let mut off = 0;
            for d in 0..r {
                off += if d == axis { index[n] } else { idx[d] } * xs[d];
            }
            *s = off;
            for d in (0..r).rev() {
                idx[d] += 1;
                if idx[d] < is[d] {
                    break;
                }
                idx[d] = 0;
            }
        }
        let x = self.data();
        let data: Vec<f32> = src.iter().map(|&s| x[s]).collect();
        if !tracking(&[self]) {
            return Ok(Tensor::from_parts(data, is));
        }
        let numel = self.numel();
        Ok(Tensor::from_op(
            data,
            is,
            "gather",
            vec![self.clone()],
            Box::new(move |g, _, _| {
                let mut gx = vec![0.0f32; numel];
                for (&s, &gv) in src.iter().zip(g) {
                    gx[s] += gv;
                }
                Ok(vec![Some(gx)])
            }),
        ))
    }

    /// Repeats size-1 (or missing leading) dims to reach `shape` (NumPy broadcasting; copies).
    /// The gradient sums over the repeats.
    pub fn broadcast_to(&self, shape: &[usize]) -> Result<Tensor> {
        let target = Shape::new(shape)?;
        let out = broadcast_shapes("broadcast_to", &self.shape, &target)?;
        if out != target {
            return shape_err(
                "broadcast_to",
                format!("{} cannot broadcast to {target}", self.shape),
            );
        }
        if out == self.shape {
            return Ok(self.clone());
        }
        let zeros = Tensor::from_parts(vec![0.0; out.numel()], out);
        zeros.detach().add(self)
    }
}

#[cfg(test)]
mod transpose_tests {
    use super::transpose_2d;

    #[test]
    fn blocked_transpose_matches_the_definition_serial_and_parallel() {
        // Sizes off the 32-block grid, and one large enough for the threaded path.
        for &(rows, cols) in &[(1usize, 1usize), (3, 70), (33, 31), (64, 65), (600, 513)] {
            let src: Vec<f32> = (0..rows * cols).map(|i| i as f32).collect();
            for threads in [1, 2] {
                let t =
                    crate::tests::with_threads(threads, || transpose_2d(&src, rows, cols, cols));
                for r in 0..rows {
                    for c in 0..cols {
                        assert_eq!(
                            t[c * rows + r],
                            src[r * cols + c],
                            "{rows}×{cols} ({r}, {c})"
                        );
                    }
                }
            }
        }
        // A row stride past the columns (the GEMM operands' views).
        let src: Vec<f32> = (0..5 * 9).map(|i| i as f32).collect();
        let t = transpose_2d(&src, 5, 7, 9);
        for r in 0..5 {
            for c in 0..7 {
                assert_eq!(t[c * 5 + r], src[r * 9 + c]);
            }
        }
        assert!(transpose_2d(&[], 0, 5, 5).is_empty());
    }
}
