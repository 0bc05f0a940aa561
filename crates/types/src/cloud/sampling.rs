//! Downsampling a cloud to a fixed number of points: farthest point sampling, seeded random
//! sampling, and zero-padding when there are too few points (reported, never silent).

use crate::rng::Rng;

use super::PointCloud;
use crate::error::CloudError;

type Result<T> = std::result::Result<T, CloudError>;

/// A cloud brought to exactly the requested number of points.
#[derive(Clone, Debug, PartialEq)]
pub struct Sampled {
    /// The sampled cloud, exactly the requested length: the chosen points first, then
    /// `padded` zero points (zero colour too, when the source has colours).
    pub cloud: PointCloud,
    /// Source index of each chosen (non-padding) point, in the order they were chosen.
    pub indices: Vec<usize>,
    /// How many zero points were appended because the source had too few.
    pub padded: usize,
}

/// Where farthest point sampling starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum FpsStart {
    /// The first point of the cloud (`pytorch3d.ops.sample_farthest_points` with
    /// `random_start_point=False`, which DP3 uses).
    #[default]
    First,
    /// The given point index.
    Index(usize),
}

/// Indices of `n` points chosen by farthest point sampling: start at `start`, then repeatedly
/// take the point whose distance to the chosen set is largest.
///
/// Cost O(N·n) time and O(N) memory: one running minimum distance per point is updated with
/// the newest choice only. Ties go to the lowest index, chosen points are never chosen again,
/// so with `n ≤ N` the indices are distinct even when the cloud has duplicate points, and the
/// result depends only on the input (no randomness).
///
/// Fails when `n > N`, `start` is out of range, or a point is not finite.
///
/// ```
/// use poco_types::{farthest_point_indices, FpsStart};
/// let pts = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [1.0, 0.0, 0.0]];
/// assert_eq!(farthest_point_indices(&pts, 2, FpsStart::First).unwrap(), vec![0, 2]);
/// ```
pub fn farthest_point_indices(
    points: &[[f32; 3]],
    n: usize,
    start: FpsStart,
) -> Result<Vec<usize>> {
    let len = points.len();
    if n > len {
        return Err(CloudError::InvalidParameter {
            what: "FPS sample count",
            reason: format!(
                "asked for {n} points from a cloud of {len}; use farthest_point_sample to pad"
            ),
        });
    }
    if n == 0 {
        return Ok(Vec::new());
    }
    if let Some(index) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(CloudError::NonFinite {
            what: "point",
            index,
            value: points[index],
        });
    }
    let first = match start {
        FpsStart::First => 0,
        FpsStart::Index(i) if i < len => i,
        FpsStart::Index(i) => {
            return Err(CloudError::IndexOutOfRange {
                what: "FPS start",
                index: i,
                len,
            });
        }
    };
    Ok(super::fps::indices(points, n, first))
}

/// Farthest point sampling to exactly `n` points, zero-padding (and reporting it) when the
/// cloud has fewer. See [`farthest_point_indices`] for the algorithm.
///
/// ```
/// use poco_types::{farthest_point_sample, FpsStart, PointCloud};
/// let cloud = PointCloud::from_points(vec![[1.0, 2.0, 3.0]]);
/// let s = farthest_point_sample(&cloud, 3, FpsStart::First).unwrap();
/// assert_eq!(s.padded, 2);
/// assert_eq!(s.cloud.points, vec![[1.0, 2.0, 3.0], [0.0; 3], [0.0; 3]]);
/// ```
pub fn farthest_point_sample(cloud: &PointCloud, n: usize, start: FpsStart) -> Result<Sampled> {
    cloud.validate()?;
    let take = n.min(cloud.len());
    let indices = farthest_point_indices(&cloud.points, take, start)?;
    assemble(cloud, indices, n)
}

/// `n` distinct points drawn uniformly at random (a partial Fisher–Yates shuffle driven by
/// poco's seeded [`Rng`]), zero-padding (and reporting it) when the cloud has fewer. The same
/// seed gives the same points.
pub fn random_sample(cloud: &PointCloud, n: usize, rng: &mut Rng) -> Result<Sampled> {
    cloud.validate()?;
    let take = n.min(cloud.len());
    let mut order: Vec<usize> = (0..cloud.len()).collect();
    for i in 0..take {
        let j = rng.int_range(i, order.len());
        order.swap(i, j);
    }
    order.truncate(take);
    assemble(cloud, order, n)
}

/// The whole cloud followed by zero points up to `n` points, reporting how many were added.
/// Fails when the cloud already has more than `n` points (sample it first).
pub fn pad_with_zeros(cloud: &PointCloud, n: usize) -> Result<Sampled> {
    cloud.check_lengths()?;
    if cloud.len() > n {
        return Err(CloudError::InvalidParameter {
            what: "padding target",
            reason: format!("the cloud has {} points, more than {n}", cloud.len()),
        });
    }
    assemble(cloud, (0..cloud.len()).collect(), n)
}

fn assemble(cloud: &PointCloud, indices: Vec<usize>, n: usize) -> Result<Sampled> {
    let mut out = cloud.select(&indices)?;
    let padded = n - indices.len();
    out.points.resize(n, [0.0; 3]);
    if let Some(colors) = out.colors.as_mut() {
        colors.resize(n, [0.0; 3]);
    }
    Ok(Sampled {
        cloud: out,
        indices,
        padded,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_cloud(seed: u64, n: usize) -> Vec<[f32; 3]> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| {
                [
                    rng.uniform_range(-1.0, 1.0),
                    rng.uniform_range(-1.0, 1.0),
                    rng.uniform_range(-1.0, 1.0),
                ]
            })
            .collect()
    }

    fn min_pairwise(points: &[[f32; 3]]) -> f32 {
        let mut best = f32::INFINITY;
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                let d: f32 = (0..3).map(|a| (points[i][a] - points[j][a]).powi(2)).sum();
                best = best.min(d.sqrt());
            }
        }
        best
    }

    #[test]
    fn fps_is_deterministic_and_distinct() {
        let pts = grid_cloud(1, 2000);
        let a = farthest_point_indices(&pts, 128, FpsStart::First).unwrap();
        let b = farthest_point_indices(&pts, 128, FpsStart::First).unwrap();
        assert_eq!(a, b);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), 128);
        assert_eq!(a[0], 0);
    }

    #[test]
    fn fps_picks_the_cube_corners_of_a_cube_with_interior_points() {
        // Eight corners of the unit cube hidden among interior points; starting from the
        // centre, the first eight farthest points must be exactly the corners.
        let mut pts = vec![[0.5f32, 0.5, 0.5]];
        for k in 0..50 {
            let t = k as f32 / 50.0;
            pts.push([0.2 + 0.6 * t, 0.3 + 0.4 * t, 0.5]);
        }
        let corners: Vec<[f32; 3]> = (0..8)
            .map(|c| [(c & 1) as f32, ((c >> 1) & 1) as f32, ((c >> 2) & 1) as f32])
            .collect();
        let corner_start = pts.len();
        pts.extend_from_slice(&corners);
        let chosen = farthest_point_indices(&pts, 9, FpsStart::First).unwrap();
        assert_eq!(chosen[0], 0);
        let mut picked: Vec<usize> = chosen[1..].to_vec();
        picked.sort_unstable();
        assert_eq!(picked, (corner_start..corner_start + 8).collect::<Vec<_>>());
    }

    #[test]
    fn fps_on_a_line_picks_ends_then_middle() {
        let pts: Vec<[f32; 3]> = (0..=10).map(|i| [i as f32, 0.0, 0.0]).collect();
        let chosen = farthest_point_indices(&pts, 3, FpsStart::Index(3)).unwrap();
        assert_eq!(chosen, vec![3, 10, 0]);
    }

    #[test]
    fn fps_min_pairwise_distance_beats_random_sampling() {
        let pts = grid_cloud(7, 3000);
        let cloud = PointCloud::from_points(pts.clone());
        let fps = farthest_point_sample(&cloud, 64, FpsStart::First).unwrap();
        let d_fps = min_pairwise(&fps.cloud.points);
        for seed in 0..10 {
            let mut rng = Rng::new(seed);
            let rnd = random_sample(&cloud, 64, &mut rng).unwrap();
            let d_rnd = min_pairwise(&rnd.cloud.points);
            assert!(d_fps > d_rnd, "seed {seed}: fps {d_fps} vs random {d_rnd}");
        }
    }

    #[test]
    fn fps_handles_duplicate_points_without_repeating_indices() {
        let pts = vec![[0.0f32; 3]; 5];
        let chosen = farthest_point_indices(&pts, 5, FpsStart::First).unwrap();
        assert_eq!(chosen, vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn fps_rejects_too_many_nonfinite_and_bad_start() {
        let pts = vec![[0.0f32; 3], [f32::NAN, 0.0, 0.0]];
        assert!(matches!(
            farthest_point_indices(&pts, 3, FpsStart::First),
            Err(CloudError::InvalidParameter { .. })
        ));
        assert!(matches!(
            farthest_point_indices(&pts, 2, FpsStart::First),
            Err(CloudError::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            farthest_point_indices(&pts[..1], 1, FpsStart::Index(4)),
            Err(CloudError::IndexOutOfRange { .. })
        ));
    }

    #[test]
    fn sampling_too_few_points_pads_with_zeros_and_reports_it() {
        let cloud =
            PointCloud::with_colors(vec![[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]], vec![[0.5; 3]; 2])
                .unwrap();
        let s = farthest_point_sample(&cloud, 5, FpsStart::First).unwrap();
        assert_eq!(s.padded, 3);
        assert_eq!(s.cloud.len(), 5);
        assert_eq!(s.indices, vec![0, 1]);
        assert_eq!(s.cloud.colors.as_ref().unwrap()[4], [0.0; 3]);
        let mut rng = Rng::new(3);
        let r = random_sample(&cloud, 4, &mut rng).unwrap();
        assert_eq!(r.padded, 2);
        let p = pad_with_zeros(&cloud, 2).unwrap();
        assert_eq!(p.padded, 0);
        assert!(pad_with_zeros(&cloud, 1).is_err());
        let empty = farthest_point_sample(&PointCloud::default(), 3, FpsStart::First).unwrap();
        assert_eq!(empty.padded, 3);
    }

    #[test]
    fn random_sample_same_seed_same_points_and_distinct() {
        let cloud = PointCloud::from_points(grid_cloud(2, 500));
        let a = random_sample(&cloud, 100, &mut Rng::new(9)).unwrap();
        let b = random_sample(&cloud, 100, &mut Rng::new(9)).unwrap();
        let c = random_sample(&cloud, 100, &mut Rng::new(10)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.indices, c.indices);
        let mut sorted = a.indices.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), 100);
        assert_eq!(a.padded, 0);
    }
}
