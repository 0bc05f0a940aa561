//! The last `To` observations of a rollout, for [`super::Policy::predict`].

use std::collections::VecDeque;

use poco_data::Observation;

/// Keeps the most recent `To` observations. At the start of an episode it holds fewer;
/// [`super::Policy::predict`] then repeats the first one in front, as Diffusion Policy's
/// environment wrapper does.
#[derive(Clone, Debug)]
pub struct ObservationHistory {
    steps: VecDeque<Observation>,
    capacity: usize,
}

impl ObservationHistory {
    /// An empty history of `obs_steps` (To) observations.
    pub fn new(obs_steps: usize) -> Self {
        Self {
            steps: VecDeque::with_capacity(obs_steps.max(1)),
            capacity: obs_steps.max(1),
        }
    }

    /// Forgets everything (new episode).
    pub fn clear(&mut self) {
        self.steps.clear();
    }

    /// Adds the newest observation, dropping the oldest beyond To.
    pub fn push(&mut self, observation: Observation) {
        if self.steps.len() == self.capacity {
            self.steps.pop_front();
        }
        self.steps.push_back(observation);
    }

    /// The observations, oldest first.
    pub fn as_slice(&mut self) -> &[Observation] {
        self.steps.make_contiguous()
    }

    /// How many are held.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }
}
