//! Analysis hooks: the states a sampler visits, and the paper's denoising analyses on them
//! (Fig. 7b: distance to the target chunk and cosine between each update and the direction to
//! the target; Fig. 7c: the trajectories themselves).

use crate::error::{DiffusionError, Result};

/// Everything one sampling run visited, recorded when the caller asks for it.
///
/// `states[0]` is the starting noise and `states[k + 1]` the state after step `k`, so the last
/// state is the returned chunk. `times[k]` labels `states[k]` in the generator's own time: the
/// training step for DDPM/DDIM (−1 for the final clean state), the step `t ∈ 0 … T` for
/// reference-guided diffusion (0 is clean), `τ ∈ [0, 1]` for flow matching (1 is clean).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SamplingTrace {
    /// `[B, H, Da]` of every state.
    pub shape: [usize; 3],
    /// The time label of each state.
    pub times: Vec<f32>,
    /// Each visited state, flat `[B, H, Da]`.
    pub states: Vec<Vec<f32>>,
    /// The clean estimate Â_0 the sampler formed at each step (one per step).
    pub clean_estimates: Vec<Vec<f32>>,
    /// Reference-guided only: the heads' disagreement δ at each step (see
    /// [`crate::reference_guided`]); empty for the other generators.
    pub disagreements: Vec<Vec<f32>>,
}

impl SamplingTrace {
    /// An empty trace for states of shape `[B, H, Da]`.
    pub fn new(shape: [usize; 3]) -> Self {
        Self {
            shape,
            ..Self::default()
        }
    }

    /// The number of steps taken.
    pub fn steps(&self) -> usize {
        self.states.len().saturating_sub(1)
    }

    fn chunk_len(&self) -> usize {
        self.shape[1] * self.shape[2]
    }

    /// `target` broadcast to `[B, H, Da]`: it may hold one chunk per batch entry or one chunk for
    /// all of them.
    fn target_for(&self, target: &[f32]) -> Result<Vec<f32>> {
        let chunk = self.chunk_len();
        let batch = self.shape[0];
        if target.len() == chunk * batch {
            Ok(target.to_vec())
        } else if target.len() == chunk {
            Ok(target.repeat(batch))
        } else {
            Err(DiffusionError::Shape {
                op: "SamplingTrace target",
                expected: format!("{} or {} values", chunk, chunk * batch),
                got: format!("{} values", target.len()),
            })
        }
    }

    /// For every state, the Euclidean distance between each batch entry's chunk and its target
    /// chunk, averaged over the batch (Fig. 7b, left).
    pub fn distances_to(&self, target: &[f32]) -> Result<Vec<f32>> {
        let target = self.target_for(target)?;
        let chunk = self.chunk_len().max(1);
        Ok(self
            .states
            .iter()
            .map(|state| {
                let per_entry: f64 = state
                    .chunks(chunk)
                    .zip(target.chunks(chunk))
                    .map(|(a, b)| norm_of_difference(a, b))
                    .sum();
                (per_entry / self.shape[0].max(1) as f64) as f32
            })
            .collect())
    }

    /// For every step k, the cosine between the update `A_{k+1} − A_k` and the direction to the
    /// target `target − A_k`, averaged over the batch entries where both are non-zero (Fig. 7b,
    /// right). A step where no entry qualifies gives NaN.
    pub fn update_cosines(&self, target: &[f32]) -> Result<Vec<f32>> {
        let target = self.target_for(target)?;
        let chunk = self.chunk_len().max(1);
        Ok(self
            .states
            .windows(2)
            .map(|pair| {
                let mut total = 0.0;
                let mut count = 0usize;
                for ((before, after), goal) in pair[0]
                    .chunks(chunk)
                    .zip(pair[1].chunks(chunk))
                    .zip(target.chunks(chunk))
                {
                    let (mut dot, mut update_sq, mut goal_sq) = (0.0f64, 0.0f64, 0.0f64);
                    for ((&b, &a), &g) in before.iter().zip(after).zip(goal) {
                        let update = (a - b) as f64;
                        let to_goal = (g - b) as f64;
                        dot += update * to_goal;
                        update_sq += update * update;
                        goal_sq += to_goal * to_goal;
                    }
                    if update_sq > 0.0 && goal_sq > 0.0 {
                        total += dot / (update_sq.sqrt() * goal_sq.sqrt());
                        count += 1;
                    }
                }
                if count == 0 {
                    f32::NAN
                } else {
                    (total / count as f64) as f32
                }
            })
            .collect())
    }

    /// For every step, the Euclidean norm of the heads' disagreement δ per batch entry, averaged
    /// over the batch (empty unless the generator is reference-guided).
    pub fn disagreement_norms(&self) -> Vec<f32> {
        let chunk = self.chunk_len().max(1);
        self.disagreements
            .iter()
            .map(|delta| {
                let total: f64 = delta
                    .chunks(chunk)
                    .map(|d| d.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt())
                    .sum();
                (total / self.shape[0].max(1) as f64) as f32
            })
            .collect()
    }
}

fn norm_of_difference(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| ((x - y) as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_step_trace() -> SamplingTrace {
        let mut trace = SamplingTrace::new([1, 1, 2]);
        trace.times = vec![2.0, 1.0, 0.0];
        trace.states = vec![vec![3.0, 4.0], vec![0.0, 4.0], vec![0.0, 0.0]];
        trace
    }

    #[test]
    fn distances_follow_the_states_to_the_target() {
        let trace = two_step_trace();
        assert_eq!(
            trace.distances_to(&[0.0, 0.0]).unwrap(),
            vec![5.0, 4.0, 0.0]
        );
        assert_eq!(trace.steps(), 2);
    }

    #[test]
    fn cosines_measure_how_directly_each_update_heads_for_the_target() {
        let trace = two_step_trace();
        let cosines = trace.update_cosines(&[0.0, 0.0]).unwrap();
        // Step 1: update (−3, 0) vs direction (−3, −4): cos = 9/(3·5) = 0.6. Step 2: straight.
        assert!((cosines[0] - 0.6).abs() < 1e-6);
        assert!((cosines[1] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn targets_broadcast_over_the_batch_and_wrong_sizes_are_errors() {
        let mut trace = SamplingTrace::new([2, 1, 1]);
        trace.states = vec![vec![1.0, -1.0]];
        assert_eq!(trace.distances_to(&[0.0]).unwrap(), vec![1.0]);
        assert_eq!(trace.distances_to(&[1.0, -1.0]).unwrap(), vec![0.0]);
        assert!(trace.distances_to(&[0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn a_step_that_starts_on_the_target_has_an_undefined_cosine() {
        let mut trace = SamplingTrace::new([1, 1, 1]);
        trace.states = vec![vec![0.0], vec![1.0]];
        assert!(trace.update_cosines(&[0.0]).unwrap()[0].is_nan());
    }

    #[test]
    fn disagreement_norms_average_over_the_batch() {
        let mut trace = SamplingTrace::new([2, 1, 2]);
        trace.disagreements = vec![vec![3.0, 4.0, 0.0, 1.0]];
        assert_eq!(trace.disagreement_norms(), vec![3.0]);
    }
}
