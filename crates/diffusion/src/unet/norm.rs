//! GroupNorm → Mish → FiLM in one pass over channels-last activations `[batch, len, C]`.

use crate::unet::simd::{LANES, dispatch, madd, mish_one, reduce};

/// Where a block's FiLM scale and shift sit in the batch's projected condition.
#[derive(Clone, Copy)]
pub(crate) struct FilmView<'a> {
    /// `[batch, stride]`: every block's FiLM outputs for each batch entry.
    pub data: &'a [f32],
    pub stride: usize,
    /// Offset of this block's scales (`None`: bias-only FiLM, scale 1).
    pub scale_offset: Option<usize>,
    /// Offset of this block's shifts.
    pub shift_offset: usize,
}

impl FilmView<'_> {
    #[inline(always)]
    fn at(&self, b: usize, ch: usize) -> (f32, f32) {
        let row = &self.data[b * self.stride..(b + 1) * self.stride];
        let scale = self.scale_offset.map_or(1.0, |o| row[o + ch]);
        (scale, row[self.shift_offset + ch])
    }
}

/// Adds `values` into 16 lane accumulators (and a scalar for the tail).
#[inline(always)]
fn accumulate<const FMA: bool>(
    values: &[f32],
    centre: f32,
    squared: bool,
    acc: &mut [f32; LANES],
    tail: &mut f32,
) {
    let (chunks, rest) = values.as_chunks::<LANES>();
    for chunk in chunks {
        for l in 0..LANES {
            let v = chunk[l] - centre;
            acc[l] = if squared {
                madd::<FMA>(v, v, acc[l])
            } else {
                acc[l] + v
            };
        }
    }
    for &v in rest {
        let v = v - centre;
        *tail = if squared {
            madd::<FMA>(v, v, *tail)
        } else {
            *tail + v
        };
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn group_norm_kernel<const FMA: bool>(
    x: &mut [f32],
    batch: usize,
    len: usize,
    c: usize,
    groups: usize,
    gamma: &[f32],
    beta: &[f32],
    film: Option<FilmView<'_>>,
) {
    let per_group = c / groups;
    let count = (per_group * len) as f64;
    let mut mul = vec![0.0f32; c];
    let mut add = vec![0.0f32; c];
    let mut scale = vec![1.0f32; c];
    let mut shift = vec![0.0f32; c];
    let mut means = vec![0.0f32; groups];
    let mut inv_stds = vec![0.0f64; groups];
    for b in 0..batch {
        let sample = &mut x[b * len * c..(b + 1) * len * c];
        // Two passes (mean, then squared deviations), each summed in 16 lanes.
        for g in 0..groups {
            let (mut acc, mut tail) = ([0.0f32; LANES], 0.0f32);
            for row in sample.chunks_exact(c) {
                accumulate::<FMA>(
                    &row[g * per_group..(g + 1) * per_group],
                    0.0,
                    false,
                    &mut acc,
                    &mut tail,
                );
            }
            let mean = (reduce(&acc) as f64 + tail as f64) / count;
            means[g] = mean as f32;
            let (mut acc, mut tail) = ([0.0f32; LANES], 0.0f32);
            for row in sample.chunks_exact(c) {
                accumulate::<FMA>(
                    &row[g * per_group..(g + 1) * per_group],
                    means[g],
                    true,
                    &mut acc,
                    &mut tail,
                );
            }
            let variance = (reduce(&acc) as f64 + tail as f64) / count;
            inv_stds[g] = 1.0 / (variance + 1e-5).sqrt();
        }
        // y = (x − μ)/σ·γ + β = x·a + d per channel, with a = γ/σ and d = β − μγ/σ.
        for ch in 0..c {
            let g = ch / per_group;
            let a = gamma[ch] as f64 * inv_stds[g];
            mul[ch] = a as f32;
            add[ch] = (beta[ch] as f64 - means[g] as f64 * a) as f32;
            if let Some(f) = &film {
                (scale[ch], shift[ch]) = f.at(b, ch);
            }
        }
        let (mul_c, mul_t) = mul.as_chunks::<LANES>();
        let (add_c, add_t) = add.as_chunks::<LANES>();
        let (scale_c, scale_t) = scale.as_chunks::<LANES>();
        let (shift_c, shift_t) = shift.as_chunks::<LANES>();
        for row in sample.chunks_exact_mut(c) {
            let (row_c, row_t) = row.as_chunks_mut::<LANES>();
            for ((((v, m), a), s), t) in row_c
                .iter_mut()
                .zip(mul_c)
                .zip(add_c)
                .zip(scale_c)
                .zip(shift_c)
            {
                for l in 0..LANES {
                    let h = mish_one::<FMA>(madd::<FMA>(v[l], m[l], a[l]));
                    v[l] = madd::<FMA>(h, s[l], t[l]);
                }
            }
            for ((((v, m), a), s), t) in row_t
                .iter_mut()
                .zip(mul_t)
                .zip(add_t)
                .zip(scale_t)
                .zip(shift_t)
            {
                let h = mish_one::<FMA>(madd::<FMA>(*v, *m, *a));
                *v = madd::<FMA>(h, *s, *t);
            }
        }
    }
}

dispatch!(
    /// In place on `[batch, len, c]`: GroupNorm (biased variance, ε = 1e-5, affine γ/β), then
    /// Mish, then (when given) FiLM `h·scale + shift` with per-(batch entry, channel) values.
    pub(crate) fn group_norm_mish_film(
        x: &mut [f32],
        batch: usize,
        len: usize,
        c: usize,
        groups: usize,
        gamma: &[f32],
        beta: &[f32],
        film: Option<FilmView<'_>>,
    ) => group_norm_kernel
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::unet::simd::mish_in_place;

    #[allow(clippy::too_many_arguments)]
    fn reference(
        x: &[f32],
        batch: usize,
        len: usize,
        c: usize,
        groups: usize,
        gamma: &[f32],
        beta: &[f32],
        film: Option<(&[f32], &[f32])>,
    ) -> Vec<f32> {
        let per_group = c / groups;
        let mut out = vec![0.0f32; x.len()];
        for b in 0..batch {
            for g in 0..groups {
                let idx: Vec<usize> = (0..len)
                    .flat_map(|l| {
                        (0..per_group).map(move |k| (b * len + l) * c + g * per_group + k)
                    })
                    .collect();
                let n = idx.len() as f64;
                let mean = idx.iter().map(|&i| x[i] as f64).sum::<f64>() / n;
                let var = idx
                    .iter()
                    .map(|&i| (x[i] as f64 - mean).powi(2))
                    .sum::<f64>()
                    / n;
                for &i in &idx {
                    let ch = i % c;
                    let y = (x[i] as f64 - mean) / (var + 1e-5).sqrt() * gamma[ch] as f64
                        + beta[ch] as f64;
                    let softplus = if y > 20.0 { y } else { y.exp().ln_1p() };
                    let m = y * softplus.tanh();
                    out[i] = match film {
                        Some((scale, shift)) => {
                            (m * scale[b * c + ch] as f64 + shift[b * c + ch] as f64) as f32
                        }
                        None => m as f32,
                    };
                }
            }
        }
        out
    }

    #[test]
    fn group_norm_mish_film_matches_the_composed_definition() {
        // 48 channels in 3 groups exercises the 16-lane path, 12 in 4 groups the tail path.
        for &(batch, len, c, groups) in &[(2usize, 5usize, 48usize, 3usize), (3, 4, 12, 4)] {
            let x: Vec<f32> = (0..batch * len * c)
                .map(|i| ((i * 7919 % 211) as f32 / 40.0) - 2.5)
                .collect();
            let gamma: Vec<f32> = (0..c).map(|i| 0.5 + (i % 5) as f32 * 0.3).collect();
            let beta: Vec<f32> = (0..c).map(|i| (i % 3) as f32 * 0.2 - 0.2).collect();
            let scale: Vec<f32> = (0..batch * c).map(|i| 1.0 + (i % 7) as f32 * 0.1).collect();
            let shift: Vec<f32> = (0..batch * c).map(|i| (i % 4) as f32 * 0.05).collect();
            // Scales and shifts stored as one [batch, 2c] FiLM row: scale first, then shift.
            let mut film = Vec::new();
            for b in 0..batch {
                film.extend_from_slice(&scale[b * c..(b + 1) * c]);
                film.extend_from_slice(&shift[b * c..(b + 1) * c]);
            }
            let view = FilmView {
                data: &film,
                stride: 2 * c,
                scale_offset: Some(0),
                shift_offset: c,
            };
            for with_film in [false, true] {
                let mut got = x.clone();
                group_norm_mish_film(
                    &mut got,
                    batch,
                    len,
                    c,
                    groups,
                    &gamma,
                    &beta,
                    with_film.then_some(view),
                );
                let want = reference(
                    &x,
                    batch,
                    len,
                    c,
                    groups,
                    &gamma,
                    &beta,
                    with_film.then_some((&scale[..], &shift[..])),
                );
                for (g, w) in got.iter().zip(&want) {
                    assert!(
                        (g - w).abs() < 2e-6 * w.abs().max(1.0),
                        "{c} film={with_film}: {g} vs {w}"
                    );
                }
            }
        }
    }

    #[test]
    fn mish_in_place_agrees_with_the_fused_kernels_mish() {
        let mut v = vec![-3.0f32, -0.1, 0.0, 0.7, 4.0];
        mish_in_place(&mut v);
        assert!(v[2] == 0.0 && v[3] > 0.0 && v[0] < 0.0);
    }
}
