//! Training windows over episodes, as Diffusion Policy's `SequenceSampler` makes them, and the
//! seeded train/validation split by episode.
//!
//! A window is `H` consecutive steps starting at `start` (which may be negative): steps
//! `start … start + H − 1`, each clamped into the episode `[0, L − 1]` — the edge step repeated,
//! exactly what `sample_sequence` does when it fills the padding with the first and last
//! sample. The observations are the window's first `To` steps, the actions all `H`.
//!
//! With `pad_before = To − 1` and `pad_after = Ta − 1`, starts run from `−pad_before` to
//! `L − H + pad_after` (`create_indices`), so an episode of `L` steps gives
//! `L − H + pad_before + pad_after + 1` windows (none when that is ≤ 0).

use poco_tensor::Rng;

/// One training sample: an episode and a (possibly negative) start step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// Episode index in the data set.
    pub episode: usize,
    /// First step of the window; negative inside the front padding.
    pub start: isize,
}

impl Window {
    /// Step `k` of the window (`0 ≤ k < H`) as an index into an episode of `len` steps: the
    /// clamped `start + k`.
    pub fn step(&self, k: usize, len: usize) -> usize {
        let s = self.start + k as isize;
        s.clamp(0, len as isize - 1) as usize
    }
}

/// Every window of an episode of `len` steps (DP's `create_indices` for one episode).
pub fn episode_windows(
    episode: usize,
    len: usize,
    horizon: usize,
    pad_before: usize,
    pad_after: usize,
) -> Vec<Window> {
    if len == 0 || horizon == 0 {
        return Vec::new();
    }
    // DP clamps both paddings to H − 1.
    let pad_before = pad_before.min(horizon - 1) as isize;
    let pad_after = pad_after.min(horizon - 1) as isize;
    let first = -pad_before;
    let last = len as isize - horizon as isize + pad_after;
    (first..=last)
        .map(|start| Window { episode, start })
        .collect()
}

/// Splits `episodes` indices into (train, validation) as DP's `get_val_mask`: `n_val =
/// min(max(1, round(n · fraction)), n − 1)` episodes drawn without replacement by a seeded
/// permutation (none when `fraction = 0` or there is only one episode). Both lists ascending.
pub fn split_episodes(episodes: usize, fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    if fraction <= 0.0 || episodes < 2 {
        return ((0..episodes).collect(), Vec::new());
    }
    let n_val = ((episodes as f64 * fraction).round() as usize)
        .max(1)
        .min(episodes - 1);
    let mut rng = Rng::new(seed);
    let order = rng.permutation(episodes);
    let mut val: Vec<usize> = order[..n_val].to_vec();
    let mut train: Vec<usize> = order[n_val..].to_vec();
    val.sort_unstable();
    train.sort_unstable();
    (train, val)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_of_a_twenty_step_episode_hand_worked() {
        // L = 20, H = 16, To = 2, Ta = 8: starts −1 … 20 − 16 + 7 = 11, i.e. 13 windows
        // (= L − H + pad_before + pad_after + 1 = 20 − 16 + 1 + 7 + 1).
        let w = episode_windows(3, 20, 16, 1, 7);
        assert_eq!(w.len(), 13);
        assert_eq!(
            w[0],
            Window {
                episode: 3,
                start: -1
            }
        );
        assert_eq!(
            w[12],
            Window {
                episode: 3,
                start: 11
            }
        );
        // The first window repeats step 0 once: steps 0, 0, 1, …, 14.
        let steps: Vec<usize> = (0..16).map(|k| w[0].step(k, 20)).collect();
        assert_eq!(steps, [0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]);
        // The last window runs 11 … 19 and repeats step 19 seven times.
        let steps: Vec<usize> = (0..16).map(|k| w[12].step(k, 20)).collect();
        assert_eq!(
            steps,
            [
                11, 12, 13, 14, 15, 16, 17, 18, 19, 19, 19, 19, 19, 19, 19, 19
            ]
        );
    }

    #[test]
    fn short_episode_gives_windows_only_within_the_padding() {
        // L = 9: starts −1 … 9 − 16 + 7 = 0: two windows, both mostly padding.
        let w = episode_windows(0, 9, 16, 1, 7);
        assert_eq!(w.len(), 2);
        // L = 7: last start −2 < first −1: none.
        assert!(episode_windows(0, 7, 16, 1, 7).is_empty());
        assert!(episode_windows(0, 0, 16, 1, 7).is_empty());
    }

    #[test]
    fn paddings_are_clamped_to_horizon_minus_one_as_in_dp() {
        let w = episode_windows(0, 4, 2, 5, 5);
        // pad 1 each: starts −1 … 4 − 2 + 1 = 3.
        assert_eq!(w.first().map(|w| w.start), Some(-1));
        assert_eq!(w.last().map(|w| w.start), Some(3));
    }

    #[test]
    fn split_holds_out_rounded_fraction_and_is_seeded() {
        let (train, val) = split_episodes(10, 0.2, 42);
        assert_eq!(val.len(), 2);
        assert_eq!(train.len(), 8);
        let mut all: Vec<usize> = train.iter().chain(&val).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(split_episodes(10, 0.2, 42), (train, val));
        // At least one validation episode, at least one training episode.
        assert_eq!(split_episodes(3, 0.01, 0).1.len(), 1);
        assert_eq!(split_episodes(2, 0.9, 0).0.len(), 1);
        assert!(split_episodes(5, 0.0, 0).1.is_empty());
        assert!(split_episodes(1, 0.5, 0).1.is_empty());
    }
}
