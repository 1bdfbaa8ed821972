//! Goal and input of tasks made of attributes with one value each (character creation, the
//! photo menu).

use std::sync::Arc;

use super::choose_distinct;
use crate::rng::{Rng, splitmix64};
use crate::user::GoalErrorCounting;

/// Largest goal space (`n_per_attr^n_attr`) a non-trivial [`GoalSplit`] accepts: its member
/// list is built once, at configuration time.
pub const MAX_SPLIT_GOALS: u64 = 1 << 16;

/// Which goals episodes draw (training on some goals, evaluating on unseen ones; config keys
/// `goal_fraction`, `goal_split_seed`, `goal_holdout`).
///
/// Goal `g` has the mixed-radix index `i(g) = Σ_a g_a · n_per^(n_attr−1−a)` (attribute 0 most
/// significant). It is in the training set iff `u(i) < fraction`, with
/// `u(i) = ⌊splitmix64(i ⊕ splitmix64(seed)) / 2^11⌋ / 2^53` uniform in `[0, 1)`: a pure
/// function of `(i, seed, fraction)`, so a training run and a later evaluation agree without
/// sharing state, and a larger fraction gives a superset. With `holdout` episodes draw from
/// the complement (the unseen goals). Goals are uniform over the chosen set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalSplit {
    /// Share of all goals in the training set, in `(0, 1]`.
    pub fraction: f64,
    /// Which goals those are.
    pub seed: u64,
    /// Draw from the complement of the training set instead.
    pub holdout: bool,
}

impl Default for GoalSplit {
    /// All goals: `fraction = 1`, `seed = 0`, no holdout (the task's uniform goals).
    fn default() -> Self {
        Self {
            fraction: 1.0,
            seed: 0,
            holdout: false,
        }
    }
}

impl GoalSplit {
    /// `u(i)` of the type docs: the uniform in `[0, 1)` goal `index` is compared against.
    #[must_use]
    pub fn uniform(&self, index: u64) -> f64 {
        let mut k = self.seed;
        let mut t = index ^ splitmix64(&mut k);
        (splitmix64(&mut t) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Whether goal `index` is in the training set (`u(index) < fraction`; regardless of
    /// `holdout`).
    #[must_use]
    pub fn in_training_set(&self, index: u64) -> bool {
        self.uniform(index) < self.fraction
    }

    /// Every goal is drawn (`fraction ≥ 1` without holdout): no member list is needed.
    #[must_use]
    pub fn is_all(&self) -> bool {
        self.fraction >= 1.0 && !self.holdout
    }

    /// The indices of the goals episodes draw, ascending; `None` when [`GoalSplit::is_all`].
    /// Errors: `fraction` outside `(0, 1]` or NaN, a goal space above [`MAX_SPLIT_GOALS`], an
    /// empty set.
    pub fn members(&self, n_attr: usize, n_per: usize) -> Result<Option<Arc<[u32]>>, String> {
        if !(self.fraction > 0.0 && self.fraction <= 1.0) {
            return Err(format!(
                "goal_fraction must be in (0, 1], got {}",
                self.fraction
            ));
        }
        if self.is_all() {
            return Ok(None);
        }
        let total = u32::try_from(n_attr)
            .ok()
            .and_then(|e| (n_per as u64).checked_pow(e))
            .filter(|&t| t <= MAX_SPLIT_GOALS)
            .ok_or_else(|| {
                format!(
                    "goal_fraction < 1 or goal_holdout needs at most {MAX_SPLIT_GOALS} goals, \
                     but n_per_attr^n_attr = {n_per}^{n_attr} is more"
                )
            })?;
        let list: Vec<u32> = (0..total)
            .filter(|&i| self.in_training_set(i) != self.holdout)
            .map(|i| i as u32)
            .collect();
        if list.is_empty() {
            return Err(format!(
                "the {} set of goal_fraction = {}, goal_split_seed = {} is empty (of {total} goals)",
                if self.holdout { "held-out" } else { "training" },
                self.fraction,
                self.seed
            ));
        }
        Ok(Some(list.into()))
    }
}

/// `n_attr` attributes with `n_per` values each; items are numbered `a * n_per + v`.
#[derive(Debug, Clone)]
pub struct AttrState {
    /// Number of attributes.
    pub n_attr: usize,
    /// Values per attribute.
    pub n_per: usize,
    /// Goal value per attribute.
    pub goal: Vec<usize>,
    /// Current value per attribute.
    pub input: Vec<usize>,
    scratch: Vec<usize>,
    split: GoalSplit,
    /// Indices of the goals [`AttrState::reset`] draws from (`None`: all), shared by clones.
    goals: Option<Arc<[u32]>>,
}

impl AttrState {
    /// All attributes at value 0.
    #[must_use]
    pub fn new(n_attr: usize, n_per: usize) -> Self {
        Self {
            n_attr,
            n_per,
            goal: vec![0; n_attr],
            input: vec![0; n_attr],
            scratch: Vec::new(),
            split: GoalSplit::default(),
            goals: None,
        }
    }

    /// Restricts the goals to `split`'s set (see [`GoalSplit::members`] for the errors).
    pub fn set_split(&mut self, split: GoalSplit) -> Result<(), String> {
        self.goals = split.members(self.n_attr, self.n_per)?;
        self.split = split;
        Ok(())
    }

    /// The goal split.
    #[must_use]
    pub fn split(&self) -> GoalSplit {
        self.split
    }

    /// Mixed-radix index of the goal, `Σ_a g_a · n_per^(n_attr−1−a)` (wrapping beyond 2^64).
    #[must_use]
    pub fn goal_index(&self) -> u64 {
        self.goal.iter().fold(0u64, |i, &g| {
            i.wrapping_mul(self.n_per as u64).wrapping_add(g as u64)
        })
    }

    /// Whether the current goal is in the split's training set (always with the default).
    #[must_use]
    pub fn goal_in_training_set(&self) -> bool {
        self.split.in_training_set(self.goal_index())
    }

    /// Goal uniform over the split's set (one draw per attribute with all goals, one draw from
    /// the member list otherwise); input uniform (never equal to the goal) or with exactly `k`
    /// differences.
    pub fn reset(&mut self, rng: &mut Rng, n_diff: Option<usize>) {
        let n = self.n_per;
        match &self.goals {
            None => {
                for g in &mut self.goal {
                    *g = rng.below(n);
                }
            }
            Some(list) => {
                let mut i = list.get(rng.below(list.len())).copied().unwrap_or(0) as usize;
                for g in self.goal.iter_mut().rev() {
                    *g = i % n;
                    i /= n;
                }
            }
        }
        match n_diff {
            None => loop {
                for x in &mut self.input {
                    *x = rng.below(n);
                }
                if self.input != self.goal {
                    break;
                }
            },
            Some(k) => {
                let k = k.clamp(1, self.n_attr);
                self.input.clone_from(&self.goal);
                let mut idx = core::mem::take(&mut self.scratch);
                choose_distinct(rng, self.n_attr, k, &mut idx);
                for &a in &idx {
                    self.input[a] = (self.goal[a] + 1 + rng.below(n - 1)) % n;
                }
                self.scratch = idx;
            }
        }
    }

    /// Sets the attribute of `item` to its value.
    pub fn select(&mut self, item: usize) {
        if let Some(x) = self.input.get_mut(item / self.n_per) {
            *x = item % self.n_per;
        }
    }

    /// Whether `item` is the goal value of an attribute that differs now.
    #[must_use]
    pub fn needed(&self, item: usize) -> bool {
        let a = item / self.n_per;
        let v = item % self.n_per;
        a < self.n_attr && self.goal[a] == v && self.input[a] != v
    }

    /// Mismatches under `counting`.
    #[must_use]
    pub fn mismatches(&self, counting: GoalErrorCounting) -> f64 {
        let n = self
            .goal
            .iter()
            .zip(&self.input)
            .filter(|(g, x)| g != x)
            .count() as f64;
        match counting {
            GoalErrorCounting::Attributes => n,
            GoalErrorCounting::Entries => 2.0 * n,
        }
    }

    /// Input equals goal.
    #[must_use]
    pub fn success(&self) -> bool {
        self.goal == self.input
    }

    /// One-hot of `v` (input or goal) into `out[..n_attr * n_per]`.
    pub fn write(&self, v: &[usize], out: &mut [f32]) {
        for (a, &x) in v.iter().enumerate() {
            out[a * self.n_per + x] = 1.0;
        }
    }
}
