//! Min–max normalisation to [−1, 1] per dimension: Diffusion Policy's `LinearNormalizer` in
//! `limits` mode.
//!
//! For a dimension with training minimum `lo` and maximum `hi`:
//! `scale = 2 / (hi − lo)`, `offset = −1 − scale · lo`, so `lo ↦ −1` and `hi ↦ 1`. A dimension
//! whose range is below [`RANGE_EPS`] (1e-4) is only centred: `scale = 1`, `offset = −lo`
//! (DP's `offset = (out_max + out_min)/2 − lo`), so a constant stays finite and maps to 0.

use poco_tensor::Tensor;

use crate::error::{EvalError, Result};

/// Dimensions whose training range is below this are centred, not scaled.
pub const RANGE_EPS: f32 = 1e-4;

/// An affine map `y = scale · x + offset` per dimension, fitted on training data.
#[derive(Clone, Debug, PartialEq)]
pub struct AffineNormalizer {
    /// Per-dimension scale.
    pub scale: Vec<f32>,
    /// Per-dimension offset.
    pub offset: Vec<f32>,
    /// Training minimum per dimension (kept for reports).
    pub min: Vec<f32>,
    /// Training maximum per dimension.
    pub max: Vec<f32>,
}

impl AffineNormalizer {
    /// Fits the limits of `data`, rows of `dim` values (`data.len()` a multiple of `dim`).
    /// Fails on no rows or on non-finite values.
    pub fn fit(what: &'static str, data: &[f32], dim: usize) -> Result<Self> {
        let mut min = vec![f32::INFINITY; dim];
        let mut max = vec![f32::NEG_INFINITY; dim];
        if dim == 0 || data.is_empty() || !data.len().is_multiple_of(dim) {
            return Err(EvalError::Input {
                what,
                message: format!(
                    "cannot fit a normaliser on {} values of {dim} per row",
                    data.len()
                ),
            });
        }
        for (i, row) in data.chunks_exact(dim).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(EvalError::Input {
                        what,
                        message: format!("row {i} dimension {j} is {v}"),
                    });
                }
                min[j] = min[j].min(v);
                max[j] = max[j].max(v);
            }
        }
        Ok(Self::from_limits(min, max))
    }

    /// [`AffineNormalizer::fit`], then widens every dimension `j` whose training range is below
    /// `min_range[j]` to that range around its midpoint, so a dimension that barely moves in the
    /// demonstrations (an in-hand offset the fingers centre, the wobble of a resting object's
    /// tilt) is not amplified by thousands into noise at test time.
    pub fn fit_with_min_range(
        what: &'static str,
        data: &[f32],
        dim: usize,
        min_range: &[f32],
    ) -> Result<Self> {
        let fitted = Self::fit(what, data, dim)?;
        if min_range.len() != dim {
            return Err(EvalError::Input {
                what,
                message: format!("{} minimum ranges for {dim} dimensions", min_range.len()),
            });
        }
        let (mut min, mut max) = (fitted.min.clone(), fitted.max.clone());
        for j in 0..dim {
            if max[j] - min[j] < min_range[j] {
                let mid = 0.5 * (max[j] + min[j]);
                min[j] = mid - 0.5 * min_range[j];
                max[j] = mid + 0.5 * min_range[j];
            }
        }
        let mut out = Self::from_limits(min, max);
        // Report the data's own limits.
        out.min = fitted.min;
        out.max = fitted.max;
        Ok(out)
    }

    /// The map for given limits.
    pub fn from_limits(min: Vec<f32>, max: Vec<f32>) -> Self {
        let mut scale = Vec::with_capacity(min.len());
        let mut offset = Vec::with_capacity(min.len());
        for (&lo, &hi) in min.iter().zip(&max) {
            if hi - lo < RANGE_EPS {
                scale.push(1.0);
                offset.push(-lo);
            } else {
                let s = 2.0 / (hi - lo);
                scale.push(s);
                offset.push(-1.0 - s * lo);
            }
        }
        Self {
            scale,
            offset,
            min,
            max,
        }
    }

    /// Values per row.
    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    /// Normalises rows of `dim` values in place.
    pub fn normalize_in_place(&self, data: &mut [f32]) {
        let d = self.dim();
        for row in data.chunks_exact_mut(d) {
            for ((v, s), o) in row.iter_mut().zip(&self.scale).zip(&self.offset) {
                *v = *v * s + o;
            }
        }
    }

    /// Undoes [`AffineNormalizer::normalize_in_place`].
    pub fn unnormalize_in_place(&self, data: &mut [f32]) {
        let d = self.dim();
        for row in data.chunks_exact_mut(d) {
            for ((v, s), o) in row.iter_mut().zip(&self.scale).zip(&self.offset) {
                *v = (*v - o) / s;
            }
        }
    }

    /// The map as tensors `[prefix.scale, prefix.offset, prefix.min, prefix.max]` for a
    /// checkpoint.
    pub fn to_tensors(&self, prefix: &str) -> Result<Vec<(String, Tensor)>> {
        let d = self.dim();
        Ok(vec![
            (
                format!("{prefix}.scale"),
                Tensor::from_slice(&self.scale, &[d])?,
            ),
            (
                format!("{prefix}.offset"),
                Tensor::from_slice(&self.offset, &[d])?,
            ),
            (
                format!("{prefix}.min"),
                Tensor::from_slice(&self.min, &[d])?,
            ),
            (
                format!("{prefix}.max"),
                Tensor::from_slice(&self.max, &[d])?,
            ),
        ])
    }

    /// Reads the map saved by [`AffineNormalizer::to_tensors`] from `tensors`.
    pub fn from_tensors(
        tensors: &[(String, Tensor)],
        prefix: &str,
        dim: usize,
        file: &std::path::Path,
    ) -> Result<Self> {
        let get = |name: &str| -> Result<Vec<f32>> {
            let full = format!("{prefix}.{name}");
            let t = tensors
                .iter()
                .find(|(n, _)| *n == full)
                .map(|(_, t)| t)
                .ok_or_else(|| {
                    EvalError::checkpoint(file, format!("normaliser tensor `{full}` is missing"))
                })?;
            if t.dims() != [dim] || !t.all_finite() {
                return Err(EvalError::checkpoint(
                    file,
                    format!(
                        "normaliser tensor `{full}` has shape {:?} (needs [{dim}]) or is not \
                         finite",
                        t.dims()
                    ),
                ));
            }
            Ok(t.to_vec())
        };
        let scale = get("scale")?;
        if scale.contains(&0.0) {
            return Err(EvalError::checkpoint(
                file,
                format!("normaliser `{prefix}` has a zero scale"),
            ));
        }
        Ok(Self {
            scale,
            offset: get("offset")?,
            min: get("min")?,
            max: get("max")?,
        })
    }
}

/// The normalisers of one policy: actions, robot state and point coordinates (per x/y/z — and
/// r/g/b with colours — over all points, as DP3 does), fitted on the training episodes only.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    /// Actions (`ACTION_DIM` dimensions; `H · ACTION_DIM` for relative chunks).
    pub action: AffineNormalizer,
    /// Robot state (`InputSpec::state_dim()` dimensions).
    pub state: AffineNormalizer,
    /// Point channels (3 or 6), `None` without a point cloud.
    pub points: Option<AffineNormalizer>,
}

impl Normalizer {
    /// Every tensor of every map, for the checkpoint (`normalizer.action.scale`, …).
    pub fn to_tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.action.to_tensors("normalizer.action")?;
        out.extend(self.state.to_tensors("normalizer.state")?);
        if let Some(p) = &self.points {
            out.extend(p.to_tensors("normalizer.points")?);
        }
        Ok(out)
    }

    /// Reads the maps saved by [`Normalizer::to_tensors`]; `point_channels` is 0 without a
    /// point cloud.
    pub fn from_tensors(
        tensors: &[(String, Tensor)],
        point_channels: usize,
        file: &std::path::Path,
    ) -> Result<Self> {
        Self::from_tensors_with_state(tensors, point_channels, poco_data::STATE_DIM, file)
    }

    /// [`Normalizer::from_tensors`] with a state stream of `state_dim` values
    /// ([`super::InputSpec::state_dim`]).
    pub fn from_tensors_with_state(
        tensors: &[(String, Tensor)],
        point_channels: usize,
        state_dim: usize,
        file: &std::path::Path,
    ) -> Result<Self> {
        Self::from_tensors_with_dims(
            tensors,
            point_channels,
            state_dim,
            poco_data::ACTION_DIM,
            file,
        )
    }

    /// [`Normalizer::from_tensors_with_state`] with an action map of `action_dim` values
    /// (`H · ACTION_DIM` for relative chunks, normalised per chunk index).
    pub fn from_tensors_with_dims(
        tensors: &[(String, Tensor)],
        point_channels: usize,
        state_dim: usize,
        action_dim: usize,
        file: &std::path::Path,
    ) -> Result<Self> {
        Ok(Self {
            action: AffineNormalizer::from_tensors(tensors, "normalizer.action", action_dim, file)?,
            state: AffineNormalizer::from_tensors(tensors, "normalizer.state", state_dim, file)?,
            points: if point_channels > 0 {
                Some(AffineNormalizer::from_tensors(
                    tensors,
                    "normalizer.points",
                    point_channels,
                    file,
                )?)
            } else {
                None
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn narrow_dimensions_are_widened_to_their_floor_hand_worked() {
        // Dimension 0 spans [0, 2e-4] (DP's limits would scale it by 10⁴): floored to a range of
        // 0.01 around 1e-4, scale 2/0.01 = 200, offset −200 · 1e-4 = −0.02. Dimension 1 spans
        // [−1, 1], above its floor: unchanged.
        let n =
            AffineNormalizer::fit_with_min_range("test", &[0.0, -1.0, 2e-4, 1.0], 2, &[0.01, 0.5])
                .unwrap();
        assert!((n.scale[0] - 200.0).abs() < 1e-3, "{:?}", n.scale);
        assert!((n.offset[0] + 0.02).abs() < 1e-6, "{:?}", n.offset);
        assert_eq!((n.scale[1], n.offset[1]), (1.0, 0.0));
        // The data's own limits are reported.
        assert_eq!(n.max[0], 2e-4);
        assert!(AffineNormalizer::fit_with_min_range("test", &[0.0, 1.0], 2, &[0.1]).is_err());
    }

    #[test]
    fn limits_map_to_minus_one_and_one_hand_worked() {
        // Dimension 0 spans [2, 6]: scale 2/4 = 0.5, offset −1 − 0.5·2 = −2.
        // Dimension 1 spans [−1, 1]: scale 1, offset 0.
        let n = AffineNormalizer::fit("test", &[2.0, -1.0, 6.0, 1.0, 4.0, 0.0], 2).unwrap();
        assert_eq!(n.scale, vec![0.5, 1.0]);
        assert_eq!(n.offset, vec![-2.0, 0.0]);
        let mut x = vec![2.0, -1.0, 6.0, 1.0, 4.0, 0.5];
        n.normalize_in_place(&mut x);
        assert_eq!(x, vec![-1.0, -1.0, 1.0, 1.0, 0.0, 0.5]);
        n.unnormalize_in_place(&mut x);
        assert_eq!(x, vec![2.0, -1.0, 6.0, 1.0, 4.0, 0.5]);
    }

    #[test]
    fn constant_dimension_is_only_centred() {
        // Range 5e-5 < 1e-4: scale 1, offset −lo, so lo ↦ 0 and values keep their spacing.
        let n = AffineNormalizer::fit("test", &[3.0, 3.00005, 3.0], 1).unwrap();
        assert_eq!(n.scale, vec![1.0]);
        assert_eq!(n.offset, vec![-3.0]);
        let mut x = vec![3.0, 3.5];
        n.normalize_in_place(&mut x);
        assert_eq!(x, vec![0.0, 0.5]);
    }

    #[test]
    fn non_finite_training_value_is_an_error_naming_the_row() {
        let e = AffineNormalizer::fit("actions", &[0.0, 1.0, f32::NAN, 2.0], 2).unwrap_err();
        let text = e.to_string();
        assert!(text.contains("actions") && text.contains("row 1"), "{text}");
    }

    #[test]
    fn normaliser_survives_a_tensor_round_trip() {
        let n = Normalizer {
            action: AffineNormalizer::from_limits(vec![0.0; 10], vec![1.0; 10]),
            state: AffineNormalizer::from_limits(vec![-1.0; 10], vec![2.0; 10]),
            points: Some(AffineNormalizer::from_limits(vec![0.0; 3], vec![0.5; 3])),
        };
        let t = n.to_tensors().unwrap();
        let back = Normalizer::from_tensors(&t, 3, std::path::Path::new("x")).unwrap();
        assert_eq!(back, n);
        let missing = Normalizer::from_tensors(&t[..4], 3, std::path::Path::new("ck"))
            .unwrap_err()
            .to_string();
        assert!(missing.contains("normalizer.state.scale"), "{missing}");
    }
}
