//! Character creation (thesis §"Task & Environment"): `n_attr` attributes with `n_per_attr`
//! items each; a toolbar of `n_toolbar` item slots plus a "Next" button. The static interface
//! shows one page per attribute (an attribute with more items than slots gets several pages);
//! "Next" cycles through the pages. The interface agent may put any item into any toolbar slot.
//!
//! * Elements: items `0..n_items` (item `i` is value `i % n_per_attr` of attribute
//!   `i / n_per_attr`), then "Next" = `n_items`.
//! * Slots: toolbar slots `0..n_toolbar`, then "Next" = `n_toolbar`, in one row.
//! * Interface action: `MultiDiscrete([n_items + 1; n_toolbar])`; per slot `0` keeps the static
//!   page's item, `i + 1` shows item `i`. All zeros is the static interface.
//! * `x`, `g`: one-hot per attribute (`n_items` entries); `m`: `n_items × n_toolbar` one-hot,
//!   row-major by item.

use super::attrs::{AttrState, GoalSplit};
use super::{Rect, Task, row_slot};
use crate::rng::Rng;
use crate::user::GoalErrorCounting;

/// Sizes of the character-creation task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CharacterConfig {
    /// Attributes (thesis: 5, shoes/shirt/glasses/backpack/dance).
    pub n_attr: usize,
    /// Items per attribute (thesis: 3).
    pub n_per_attr: usize,
    /// Toolbar item slots, "Next" not counted (thesis: 3).
    pub n_toolbar: usize,
}

impl Default for CharacterConfig {
    fn default() -> Self {
        Self {
            n_attr: 5,
            n_per_attr: 3,
            n_toolbar: 3,
        }
    }
}

const THESIS_ATTRS: [&str; 5] = ["shoes", "shirt", "glasses", "backpack", "dance"];
const THESIS_ITEMS: [[&str; 3]; 5] = [
    ["red", "blue", "white"],
    ["orange", "red", "blue"],
    ["reading", "goggles", "diving"],
    ["pink", "blue", "red"],
    ["hip hop", "break", "silly"],
];

/// The character-creation task state.
#[derive(Debug, Clone)]
pub struct CharacterCreation {
    cfg: CharacterConfig,
    /// Static pages: item ids per page.
    pages: Vec<Vec<usize>>,
    page: usize,
    display: Vec<Option<usize>>,
    attrs: AttrState,
    nvec: Vec<u32>,
}

impl CharacterCreation {
    /// A task of the given sizes. Errors unless `n_attr ≥ 1`, `n_per_attr ≥ 2`, `n_toolbar ≥ 1`
    /// and `n_attr · n_per_attr < 2^31`.
    pub fn new(cfg: CharacterConfig) -> Result<Self, String> {
        if cfg.n_attr == 0 || cfg.n_per_attr < 2 || cfg.n_toolbar == 0 {
            return Err(format!(
                "character_creation needs n_attr >= 1, n_per_attr >= 2, n_toolbar >= 1 (got {cfg:?})"
            ));
        }
        let n_items = cfg
            .n_attr
            .checked_mul(cfg.n_per_attr)
            .filter(|&n| n < (1 << 31))
            .ok_or_else(|| format!("character_creation is too large: {cfg:?}"))?;
        let mut pages = Vec::new();
        for a in 0..cfg.n_attr {
            let items: Vec<usize> = (0..cfg.n_per_attr)
                .map(|v| a * cfg.n_per_attr + v)
                .collect();
            for chunk in items.chunks(cfg.n_toolbar) {
                pages.push(chunk.to_vec());
            }
        }
        let mut t = Self {
            cfg,
            pages,
            page: 0,
            display: vec![None; cfg.n_toolbar],
            attrs: AttrState::new(cfg.n_attr, cfg.n_per_attr),
            nvec: vec![(n_items + 1) as u32; cfg.n_toolbar],
        };
        t.show_page();
        Ok(t)
    }

    /// Restricts the goals to `split`'s set; errors as [`GoalSplit::members`].
    pub fn with_goal_split(mut self, split: GoalSplit) -> Result<Self, String> {
        self.attrs.set_split(split)?;
        Ok(self)
    }

    /// The goal split.
    #[must_use]
    pub fn goal_split(&self) -> GoalSplit {
        self.attrs.split()
    }

    /// Mixed-radix index of the goal (see [`GoalSplit`]).
    #[must_use]
    pub fn goal_index(&self) -> u64 {
        self.attrs.goal_index()
    }

    /// The sizes.
    #[must_use]
    pub fn config(&self) -> CharacterConfig {
        self.cfg
    }

    /// Number of items.
    #[must_use]
    pub fn n_items(&self) -> usize {
        self.cfg.n_attr * self.cfg.n_per_attr
    }

    /// Index of the "Next" element (and of the "Next" slot is `n_toolbar`).
    #[must_use]
    pub fn next_element(&self) -> usize {
        self.n_items()
    }

    /// The static pages (item ids on each page, in slot order).
    #[must_use]
    pub fn pages(&self) -> &[Vec<usize>] {
        &self.pages
    }

    /// The current static page.
    #[must_use]
    pub fn page(&self) -> usize {
        self.page
    }

    /// Goal value per attribute.
    #[must_use]
    pub fn goal(&self) -> &[usize] {
        &self.attrs.goal
    }

    /// Current value per attribute.
    #[must_use]
    pub fn input(&self) -> &[usize] {
        &self.attrs.input
    }

    fn show_page(&mut self) {
        for (s, d) in self.display.iter_mut().enumerate() {
            *d = self.pages.get(self.page).and_then(|p| p.get(s)).copied();
        }
    }
}

impl Task for CharacterCreation {
    fn name(&self) -> &'static str {
        "character_creation"
    }
    fn n_elements(&self) -> usize {
        self.n_items() + 1
    }
    fn n_slots(&self) -> usize {
        self.cfg.n_toolbar + 1
    }
    fn slot_rect(&self, slot: usize) -> Rect {
        row_slot(self.n_slots(), slot)
    }
    fn slot_element(&self, slot: usize) -> Option<usize> {
        if slot == self.cfg.n_toolbar {
            Some(self.next_element())
        } else {
            self.display.get(slot).copied().flatten()
        }
    }
    fn interface_nvec(&self) -> &[u32] {
        &self.nvec
    }
    fn apply_interface(&mut self, action: &[u32]) {
        for (s, &a) in action.iter().enumerate().take(self.cfg.n_toolbar) {
            self.display[s] = if a == 0 {
                self.pages.get(self.page).and_then(|p| p.get(s)).copied()
            } else {
                Some(a as usize - 1)
            };
        }
    }
    fn n_attributes(&self) -> usize {
        self.cfg.n_attr
    }
    fn reset(&mut self, rng: &mut Rng, n_diff: Option<usize>) {
        self.attrs.reset(rng, n_diff);
        self.page = 0;
        self.show_page();
    }
    fn click(&mut self, element: usize) {
        if element == self.next_element() {
            self.page = (self.page + 1) % self.pages.len().max(1);
            self.show_page();
        } else if element < self.n_items() {
            self.attrs.select(element);
        }
    }
    fn mismatches(&self, counting: GoalErrorCounting) -> f64 {
        self.attrs.mismatches(counting)
    }
    fn success(&self) -> bool {
        self.attrs.success()
    }
    fn goal_in_training_set(&self) -> Option<bool> {
        Some(self.attrs.goal_in_training_set())
    }
    fn input_dim(&self) -> usize {
        self.n_items()
    }
    fn write_input(&self, out: &mut [f32]) {
        self.attrs.write(&self.attrs.input, out);
    }
    fn write_goal(&self, out: &mut [f32]) {
        self.attrs.write(&self.attrs.goal, out);
    }
    fn ui_dim(&self) -> usize {
        self.n_items() * self.cfg.n_toolbar
    }
    fn write_ui(&self, out: &mut [f32]) {
        for (s, d) in self.display.iter().enumerate() {
            if let Some(e) = d {
                out[e * self.cfg.n_toolbar + s] = 1.0;
            }
        }
    }
    fn static_interface(&self, out: &mut [u32]) {
        out.fill(0);
    }
    fn oracle_interface(&self, out: &mut [u32]) {
        out.fill(0);
        let n = self.cfg.n_per_attr;
        let mut s = 0;
        for (a, (&g, &x)) in self.attrs.goal.iter().zip(&self.attrs.input).enumerate() {
            if s == out.len() {
                break;
            }
            if g != x {
                out[s] = (a * n + g + 1) as u32;
                s += 1;
            }
        }
    }
    fn scripted_user(&self) -> usize {
        (0..self.cfg.n_toolbar)
            .find(|&s| self.display[s].is_some_and(|e| self.attrs.needed(e)))
            .unwrap_or(self.cfg.n_toolbar)
    }
    fn element_label(&self, element: usize) -> String {
        if element == self.next_element() {
            return "Next".into();
        }
        let a = element / self.cfg.n_per_attr;
        let v = element % self.cfg.n_per_attr;
        if self.cfg.n_attr == 5 && self.cfg.n_per_attr == 3 {
            format!("{}:{}", THESIS_ATTRS[a % 5], THESIS_ITEMS[a % 5][v % 3])
        } else {
            format!("attr{a}:{v}")
        }
    }
    fn describe(&self) -> String {
        let vals = |v: &[usize]| -> String {
            v.iter()
                .enumerate()
                .map(|(a, &x)| self.element_label(a * self.cfg.n_per_attr + x))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "page {}/{} | input: {} | goal: {}",
            self.page + 1,
            self.pages.len(),
            vals(&self.attrs.input),
            vals(&self.attrs.goal)
        )
    }
    fn default_max_steps(&self) -> usize {
        // The prototype environments end at 2 × the number of buttons (marlui.md §2).
        2 * self.n_items()
    }
}
