//! Layout helpers of the packed U-Net: im2col on channels-last activations and the sinusoidal
//! step embedding.

/// im2col for a 1-D convolution on channels-last input `[batch, len, c]`: one output row per
/// (batch entry, output position), holding the `k` input rows of its window side by side
/// (zeros outside the sequence). Returns the output length.
#[allow(clippy::too_many_arguments)]
pub(crate) fn im2col(
    x: &[f32],
    batch: usize,
    len: usize,
    c: usize,
    k: usize,
    stride: usize,
    pad: usize,
    out: &mut Vec<f32>,
) -> usize {
    let out_len = (len + 2 * pad - k) / stride + 1;
    out.clear();
    out.resize(batch * out_len * k * c, 0.0);
    for b in 0..batch {
        for p in 0..out_len {
            let row = &mut out[(b * out_len + p) * k * c..(b * out_len + p + 1) * k * c];
            for j in 0..k {
                let src = (p * stride + j) as isize - pad as isize;
                if (0..len as isize).contains(&src) {
                    let s = (b * len + src as usize) * c;
                    row[j * c..(j + 1) * c].copy_from_slice(&x[s..s + c]);
                }
            }
        }
    }
    out_len
}

/// Diffusion Policy's sinusoidal step embedding, computed the way PyTorch does in f32:
/// `f_i = exp(i · −ln(10⁴)/(d/2 − 1))`, `emb = [sin(t f_i), cos(t f_i)]`.
pub(crate) fn sinusoidal_embedding(times: &[f32], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    let scale = -((10000.0f64).ln() / (half - 1) as f64) as f32;
    let freqs: Vec<f32> = (0..half).map(|i| (i as f32 * scale).exp()).collect();
    let mut out = vec![0.0f32; times.len() * dim];
    for (row, &t) in out.chunks_exact_mut(dim).zip(times) {
        for (i, &f) in freqs.iter().enumerate() {
            let angle = t * f;
            row[i] = angle.sin();
            row[half + i] = angle.cos();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn im2col_gathers_padded_windows() {
        // batch 1, len 3, 1 channel, k 3, pad 1: rows [0,1,2], [1,2,3], [2,3,0] of x = 1,2,3.
        let mut out = Vec::new();
        let len = im2col(&[1.0, 2.0, 3.0], 1, 3, 1, 3, 1, 1, &mut out);
        assert_eq!(len, 3);
        assert_eq!(out, vec![0.0, 1.0, 2.0, 1.0, 2.0, 3.0, 2.0, 3.0, 0.0]);
        // stride 2, k 3, pad 1 on len 4: windows at −1..1 and 1..3.
        let len = im2col(&[1.0, 2.0, 3.0, 4.0], 1, 4, 1, 3, 2, 1, &mut out);
        assert_eq!(len, 2);
        assert_eq!(out, vec![0.0, 1.0, 2.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn sinusoidal_embedding_matches_the_formula() {
        let emb = sinusoidal_embedding(&[0.0, 10.0], 8);
        assert_eq!(&emb[..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
        for i in 0..4 {
            let f = (-(10000.0f64).ln() * i as f64 / 3.0).exp();
            assert!((emb[8 + i] as f64 - (10.0 * f).sin()).abs() < 2e-6);
            assert!((emb[12 + i] as f64 - (10.0 * f).cos()).abs() < 2e-6);
        }
    }
}
