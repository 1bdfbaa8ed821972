//! The tasks: what the UI shows, what a click does, the goal and the reference behaviours.
//!
//! Every task implements [`Task`]; [`AnyTask`] holds any one of them so that callers (the
//! Python layer, batched stepping) need no generics.

pub mod attrs;
pub mod blocks;
pub mod character;
pub mod number;
pub mod photo;
pub mod reach;

use crate::rng::Rng;
use crate::user::GoalErrorCounting;

pub use attrs::GoalSplit;
pub use blocks::{BlockBuilding, BlockConfig};
pub use character::{CharacterConfig, CharacterCreation};
pub use number::NumberEntry;
pub use photo::{PhotoConfig, PhotoMenu};
pub use reach::{OutOfReach, ReachConfig};

/// An axis-aligned rectangle in normalised UI coordinates (`[0, 1]²`, y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Left edge.
    pub x0: f64,
    /// Top edge.
    pub y0: f64,
    /// Right edge.
    pub x1: f64,
    /// Bottom edge.
    pub y1: f64,
}

impl Rect {
    /// Centre point.
    #[must_use]
    pub fn centre(&self) -> [f64; 2] {
        [0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)]
    }

    /// Width (the extent the motor model scales σ by).
    #[must_use]
    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }

    /// Whether `p` lies inside (edges included on the low side only, so adjacent slots never
    /// both contain a point).
    #[must_use]
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.x0 && p[0] < self.x1 && p[1] >= self.y0 && p[1] < self.y1
    }
}

/// One UI task. Element ids (`0..n_elements`) name everything clickable (items and controls);
/// slots (`0..n_slots`) are the places the user can aim at, each showing at most one element.
pub trait Task {
    /// Short name, e.g. `"character_creation"`.
    fn name(&self) -> &'static str;
    /// Number of distinct clickable elements (size of the interface agent's history one-hot).
    fn n_elements(&self) -> usize;
    /// Number of slots: the user's high-level action is `Discrete(n_slots)`.
    fn n_slots(&self) -> usize;
    /// Where slot `slot` is on screen.
    fn slot_rect(&self, slot: usize) -> Rect;
    /// The element slot `slot` shows now, if any.
    fn slot_element(&self, slot: usize) -> Option<usize>;
    /// The interface action is `MultiDiscrete(interface_nvec())`.
    fn interface_nvec(&self) -> &[u32];
    /// Applies an interface action (already validated against [`Task::interface_nvec`]).
    fn apply_interface(&mut self, action: &[u32]);
    /// Number of attributes (the `n_attr` of `E_gd` and the curriculum's upper bound).
    fn n_attributes(&self) -> usize;
    /// Starts an episode. `n_diff = None`: the task's uniform initial state (never already
    /// solved); `Some(k)`: exactly `k` initial attribute differences (clamped to `[1, n_attr]`).
    fn reset(&mut self, rng: &mut Rng, n_diff: Option<usize>);
    /// The user clicked `element`.
    fn click(&mut self, element: usize);
    /// Number of mismatches between input and goal under `counting` (`E_gd = −this/n_attr`).
    fn mismatches(&self, counting: GoalErrorCounting) -> f64;
    /// Whether the input matches the goal.
    fn success(&self) -> bool;
    /// Whether the episode ended without success (e.g. "enter" on a wrong number).
    fn failed(&self) -> bool {
        false
    }
    /// Whether the current goal is in the training set of the task's goal split
    /// ([`attrs::GoalSplit`]; `None`: the task has no goal split).
    fn goal_in_training_set(&self) -> Option<bool> {
        None
    }
    /// Where an endpoint the motor model sampled ends up (e.g. limited by the arm's reach).
    fn clamp_endpoint(&self, p: [f64; 2]) -> [f64; 2] {
        p
    }
    /// Length of the input (and goal) encodings `x`, `g`.
    fn input_dim(&self) -> usize;
    /// Writes `x` (one-hot) into `out[..input_dim]`; `out` is zeroed by the caller.
    fn write_input(&self, out: &mut [f32]);
    /// Writes `g` into `out[..input_dim]`; `out` is zeroed by the caller.
    fn write_goal(&self, out: &mut [f32]);
    /// Length of the UI-state encoding `m`.
    fn ui_dim(&self) -> usize;
    /// Writes `m` into `out[..ui_dim]`; `out` is zeroed by the caller.
    fn write_ui(&self, out: &mut [f32]);
    /// The non-adaptive interface's action.
    fn static_interface(&self, out: &mut [u32]);
    /// The goal-oracle interface's action (it reads the goal, which a learned interface may
    /// not).
    fn oracle_interface(&self, out: &mut [u32]);
    /// The slot a user who knows the goal and acts optimally for the visible UI clicks next.
    fn scripted_user(&self) -> usize;
    /// Human-readable name of an element.
    fn element_label(&self, element: usize) -> String;
    /// One-line description of input, goal and UI state for text rendering.
    fn describe(&self) -> String;
    /// Default episode limit in user actions.
    fn default_max_steps(&self) -> usize;
}

/// Any of the implemented tasks.
#[derive(Debug, Clone)]
pub enum AnyTask {
    /// Character creation (thesis §"Task & Environment").
    Character(CharacterCreation),
    /// The 2D hierarchical photo menu (thesis §"2D Hierarchical Menu").
    Photo(PhotoMenu),
    /// Number entry (thesis §"Number Entry").
    Number(NumberEntry),
    /// Block building (thesis §"Block Building").
    Blocks(BlockBuilding),
    /// Out-of-reach object grabbing (thesis §"Out-of-reach Item Grabbing").
    Reach(OutOfReach),
}

macro_rules! dispatch {
    ($self:ident, $t:ident => $e:expr) => {
        match $self {
            AnyTask::Character($t) => $e,
            AnyTask::Photo($t) => $e,
            AnyTask::Number($t) => $e,
            AnyTask::Blocks($t) => $e,
            AnyTask::Reach($t) => $e,
        }
    };
}

impl Task for AnyTask {
    fn name(&self) -> &'static str {
        dispatch!(self, t => t.name())
    }
    fn n_elements(&self) -> usize {
        dispatch!(self, t => t.n_elements())
    }
    fn n_slots(&self) -> usize {
        dispatch!(self, t => t.n_slots())
    }
    fn slot_rect(&self, slot: usize) -> Rect {
        dispatch!(self, t => t.slot_rect(slot))
    }
    fn slot_element(&self, slot: usize) -> Option<usize> {
        dispatch!(self, t => t.slot_element(slot))
    }
    fn interface_nvec(&self) -> &[u32] {
        dispatch!(self, t => t.interface_nvec())
    }
    fn apply_interface(&mut self, action: &[u32]) {
        dispatch!(self, t => t.apply_interface(action))
    }
    fn n_attributes(&self) -> usize {
        dispatch!(self, t => t.n_attributes())
    }
    fn reset(&mut self, rng: &mut Rng, n_diff: Option<usize>) {
        dispatch!(self, t => t.reset(rng, n_diff))
    }
    fn click(&mut self, element: usize) {
        dispatch!(self, t => t.click(element))
    }
    fn mismatches(&self, counting: GoalErrorCounting) -> f64 {
        dispatch!(self, t => t.mismatches(counting))
    }
    fn success(&self) -> bool {
        dispatch!(self, t => t.success())
    }
    fn failed(&self) -> bool {
        dispatch!(self, t => t.failed())
    }
    fn goal_in_training_set(&self) -> Option<bool> {
        dispatch!(self, t => t.goal_in_training_set())
    }
    fn clamp_endpoint(&self, p: [f64; 2]) -> [f64; 2] {
        dispatch!(self, t => t.clamp_endpoint(p))
    }
    fn input_dim(&self) -> usize {
        dispatch!(self, t => t.input_dim())
    }
    fn write_input(&self, out: &mut [f32]) {
        dispatch!(self, t => t.write_input(out))
    }
    fn write_goal(&self, out: &mut [f32]) {
        dispatch!(self, t => t.write_goal(out))
    }
    fn ui_dim(&self) -> usize {
        dispatch!(self, t => t.ui_dim())
    }
    fn write_ui(&self, out: &mut [f32]) {
        dispatch!(self, t => t.write_ui(out))
    }
    fn static_interface(&self, out: &mut [u32]) {
        dispatch!(self, t => t.static_interface(out))
    }
    fn oracle_interface(&self, out: &mut [u32]) {
        dispatch!(self, t => t.oracle_interface(out))
    }
    fn scripted_user(&self) -> usize {
        dispatch!(self, t => t.scripted_user())
    }
    fn element_label(&self, element: usize) -> String {
        dispatch!(self, t => t.element_label(element))
    }
    fn describe(&self) -> String {
        dispatch!(self, t => t.describe())
    }
    fn default_max_steps(&self) -> usize {
        dispatch!(self, t => t.default_max_steps())
    }
}

/// Lays `n` equal square slots out in one horizontal row across the UI, vertically centred.
#[must_use]
pub fn row_slot(n: usize, slot: usize) -> Rect {
    let w = 1.0 / n.max(1) as f64;
    let x0 = slot as f64 * w;
    Rect {
        x0,
        y0: 0.5 - 0.5 * w,
        x1: x0 + w,
        y1: 0.5 + 0.5 * w,
    }
}

/// Draws `k` distinct indices of `0..n` (partial Fisher–Yates) into the front of `idx`.
pub(crate) fn choose_distinct(rng: &mut Rng, n: usize, k: usize, idx: &mut Vec<usize>) {
    idx.clear();
    idx.extend(0..n);
    for i in 0..k.min(n) {
        let j = i + rng.below(n - i);
        idx.swap(i, j);
    }
    idx.truncate(k.min(n));
}
