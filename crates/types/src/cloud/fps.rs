//! The farthest-point-sampling kernel behind [`crate::farthest_point_indices`] (poco's one FPS:
//! the data pipeline's and the simulator's per-step clouds).
//!
//! It gives exactly the indices of the point-by-point loop (same arithmetic, same lowest-index
//! tie-break; the tests below check equality against that loop on random clouds and on ties)
//! but keeps the coordinates and running distances in separate arrays and runs each round as
//! one branch-free pass that updates the distances and tracks, per lane, the maximum and the
//! first index reaching it — a loop the compiler vectorises (AVX2 when the CPU has it, chosen
//! at run time). Measured 4–6× faster than the point-by-point loop on the cropped 64 × 64 and
//! 128 × 128 depth clouds (`cargo bench -p poco-sim --bench sim -- fps`, docs/benchmarks.md
//! "poco-sim"); before, sampling was over half of a control step.

/// Lanes of the update pass: two AVX2 registers (four SSE2 ones), so the loop keeps several
/// independent maxima in flight.
const LANES: usize = 16;

/// Indices of `n` points chosen by farthest point sampling, starting at point `first`:
/// repeatedly take the point whose squared distance to the chosen set is largest, ties to the
/// lowest index. `n` is clamped to the number of points; the caller checks the points are
/// finite and `first` is in range.
pub(crate) fn indices(points: &[[f32; 3]], n: usize, first: usize) -> Vec<usize> {
    let len = points.len();
    let n = n.min(len);
    let mut chosen = Vec::with_capacity(n);
    if n == 0 {
        return chosen;
    }
    let padded = len.div_ceil(LANES) * LANES;
    // Padding lanes hold −1 like chosen points: never the maximum while a real point is left.
    let mut xs = vec![0.0f32; padded];
    let mut ys = vec![0.0f32; padded];
    let mut zs = vec![0.0f32; padded];
    for (i, p) in points.iter().enumerate() {
        xs[i] = p[0];
        ys[i] = p[1];
        zs[i] = p[2];
    }
    let mut min_dist = vec![f32::INFINITY; padded];
    for d in &mut min_dist[len..] {
        *d = -1.0;
    }
    let mut current = first;
    for _ in 0..n {
        chosen.push(current);
        // A chosen point keeps −1: every real distance is ≥ 0, so the minimum below leaves it.
        min_dist[current] = -1.0;
        let c = [xs[current], ys[current], zs[current]];
        let (best, index) = update_round(&mut min_dist, &xs, &ys, &zs, c);
        if best < 0.0 {
            break;
        }
        current = index;
    }
    chosen
}

/// One round: `d_i ← min(d_i, |p_i − c|²)` over all points, returning the largest `d_i` and the
/// lowest index holding it. Dispatches to an AVX2 build of the same code when the CPU has it;
/// both builds do the same IEEE operations (no fused multiply-add), so the result does not
/// depend on the CPU.
fn update_round(d: &mut [f32], xs: &[f32], ys: &[f32], zs: &[f32], c: [f32; 3]) -> (f32, usize) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { update_round_avx2(d, xs, ys, zs, c) };
        }
    }
    update_round_kernel(d, xs, ys, zs, c)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn update_round_avx2(
    d: &mut [f32],
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    c: [f32; 3],
) -> (f32, usize) {
    update_round_kernel(d, xs, ys, zs, c)
}

/// The round itself, written so it vectorises: per lane, the running maximum and the first
/// chunk that reached it (a strict `>` keeps the earliest), then the lowest index among the
/// lanes that hold the overall maximum.
#[inline(always)]
fn update_round_kernel(
    d: &mut [f32],
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    c: [f32; 3],
) -> (f32, usize) {
    let mut lane_max = [f32::NEG_INFINITY; LANES];
    let mut lane_chunk = [0u32; LANES];
    for (chunk, (((d, x), y), z)) in d
        .chunks_exact_mut(LANES)
        .zip(xs.chunks_exact(LANES))
        .zip(ys.chunks_exact(LANES))
        .zip(zs.chunks_exact(LANES))
        .enumerate()
    {
        let chunk = chunk as u32;
        for k in 0..LANES {
            let dx = x[k] - c[0];
            let dy = y[k] - c[1];
            let dz = z[k] - c[2];
            let dist = dx * dx + dy * dy + dz * dz;
            // `min` of two non-NaN values is the reference's `if dist < d { d = dist }`; an
            // unconditional store keeps the loop free of masked stores.
            let m = d[k].min(dist);
            d[k] = m;
            let better = m > lane_max[k];
            lane_chunk[k] = if better { chunk } else { lane_chunk[k] };
            lane_max[k] = lane_max[k].max(m);
        }
    }
    let best = lane_max
        .iter()
        .fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
    let index = (0..LANES)
        .filter(|&k| lane_max[k] == best)
        .map(|k| lane_chunk[k] as usize * LANES + k)
        .min()
        .unwrap_or(0);
    (best, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The point-by-point loop the kernel must reproduce exactly.
    fn reference(points: &[[f32; 3]], n: usize, first: usize) -> Vec<usize> {
        let mut min_dist = vec![f32::INFINITY; points.len()];
        let mut chosen = Vec::new();
        let mut current = first;
        for _ in 0..n.min(points.len()) {
            chosen.push(current);
            min_dist[current] = -1.0;
            let c = points[current];
            let (mut best, mut best_dist) = (usize::MAX, f32::NEG_INFINITY);
            for (i, (p, d)) in points.iter().zip(min_dist.iter_mut()).enumerate() {
                if *d >= 0.0 {
                    let (dx, dy, dz) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
                    let dist = dx * dx + dy * dy + dz * dz;
                    if dist < *d {
                        *d = dist;
                    }
                    if *d > best_dist {
                        best_dist = *d;
                        best = i;
                    }
                }
            }
            if best == usize::MAX {
                break;
            }
            current = best;
        }
        chosen
    }

    #[test]
    fn fps_indices_equal_the_point_by_point_loop_on_random_clouds() {
        let mut rng = crate::rng::Rng::new(3);
        for len in [1usize, 2, 7, 8, 9, 63, 500, 2049] {
            let points: Vec<[f32; 3]> = (0..len)
                .map(|_| [rng.uniform(), rng.uniform() * 0.5, rng.uniform() * 0.1])
                .collect();
            for n in [1usize, 5, 64, 512] {
                for first in [0, len / 2, len - 1] {
                    assert_eq!(
                        indices(&points, n, first),
                        reference(&points, n, first),
                        "len {len}, n {n}, first {first}"
                    );
                }
            }
        }
    }

    #[test]
    fn fps_ties_and_duplicates_match_the_point_by_point_loop() {
        // A grid with many equal distances and every point duplicated.
        let mut points = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                let p = [i as f32 * 0.01, j as f32 * 0.01, 0.0];
                points.push(p);
                points.push(p);
            }
        }
        for n in [10usize, 36, 72, 100] {
            let fast = indices(&points, n, 0);
            assert_eq!(fast, reference(&points, n, 0), "n {n}");
            let mut unique = fast.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(unique.len(), fast.len(), "indices are distinct");
        }
    }
}
