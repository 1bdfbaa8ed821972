//! 2D hierarchical photo menu (thesis §"2D Hierarchical Menu", appendix C): `n_attr` attributes
//! with `n_per_attr` states each. Each attribute is a top-level entry in a menu bar; clicking it
//! opens its submenu (only one is open), which drops down below it; clicking a state sets the
//! attribute and closes the submenu. The interface agent chooses which submenu to open.
//!
//! * Elements: top-level entries `0..n_attr`, then states `n_attr + a * n_per_attr + v`.
//! * Slots: menu-bar entries `0..n_attr` (one row at the top), then the submenu rows
//!   `n_attr..n_attr + n_per_attr` in the column of the open entry (column 0 when closed).
//! * Interface action `MultiDiscrete([n_attr + 1])`: `0` leaves the menu as it is, `a + 1`
//!   opens attribute `a`'s submenu. All zeros is the static interface.
//! * `x`, `g`: one-hot per attribute; `m`: `n_items × n_per_attr` one-hot, which state shows
//!   in which submenu row.

use super::attrs::{AttrState, GoalSplit};
use super::{Rect, Task};
use crate::rng::Rng;
use crate::user::GoalErrorCounting;

/// Sizes of the photo-menu task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhotoConfig {
    /// Attributes (thesis: 5, filter/text/sticker/size/orientation).
    pub n_attr: usize,
    /// States per attribute (thesis: 3).
    pub n_per_attr: usize,
}

impl Default for PhotoConfig {
    fn default() -> Self {
        Self {
            n_attr: 5,
            n_per_attr: 3,
        }
    }
}

const THESIS_ATTRS: [&str; 5] = ["filter", "text", "sticker", "size", "orientation"];
const THESIS_STATES: [[&str; 3]; 5] = [
    ["color", "sepia", "gray"],
    ["none", "Lorem", "Ipsum"],
    ["none", "unicorn", "cactus"],
    ["small", "medium", "large"],
    ["original", "flipped horizontal", "flipped vertical"],
];

/// The photo-menu task state.
#[derive(Debug, Clone)]
pub struct PhotoMenu {
    cfg: PhotoConfig,
    attrs: AttrState,
    open: Option<usize>,
    nvec: Vec<u32>,
    cell: f64,
}

impl PhotoMenu {
    /// A task of the given sizes (`n_attr ≥ 1`, `n_per_attr ≥ 2`).
    pub fn new(cfg: PhotoConfig) -> Result<Self, String> {
        if cfg.n_attr == 0 || cfg.n_per_attr < 2 || cfg.n_attr * cfg.n_per_attr >= 1 << 20 {
            return Err(format!(
                "photo_menu needs n_attr >= 1 and n_per_attr >= 2 (got {cfg:?})"
            ));
        }
        let cell = (1.0 / cfg.n_attr as f64).min(1.0 / (cfg.n_per_attr + 1) as f64);
        Ok(Self {
            cfg,
            attrs: AttrState::new(cfg.n_attr, cfg.n_per_attr),
            open: None,
            nvec: vec![(cfg.n_attr + 1) as u32],
            cell,
        })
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

    /// The open submenu.
    #[must_use]
    pub fn open(&self) -> Option<usize> {
        self.open
    }

    fn n_items(&self) -> usize {
        self.cfg.n_attr * self.cfg.n_per_attr
    }
}

impl Task for PhotoMenu {
    fn name(&self) -> &'static str {
        "photo_menu"
    }
    fn n_elements(&self) -> usize {
        self.cfg.n_attr + self.n_items()
    }
    fn n_slots(&self) -> usize {
        self.cfg.n_attr + self.cfg.n_per_attr
    }
    fn slot_rect(&self, slot: usize) -> Rect {
        let w = 1.0 / self.cfg.n_attr as f64;
        let h = self.cell;
        let (col, row) = if slot < self.cfg.n_attr {
            (slot, 0)
        } else {
            (self.open.unwrap_or(0), slot - self.cfg.n_attr + 1)
        };
        let x0 = col as f64 * w;
        let y0 = row as f64 * h;
        Rect {
            x0,
            y0,
            x1: x0 + w,
            y1: y0 + h,
        }
    }
    fn slot_element(&self, slot: usize) -> Option<usize> {
        if slot < self.cfg.n_attr {
            Some(slot)
        } else {
            self.open
                .map(|a| self.cfg.n_attr + a * self.cfg.n_per_attr + (slot - self.cfg.n_attr))
        }
    }
    fn interface_nvec(&self) -> &[u32] {
        &self.nvec
    }
    fn apply_interface(&mut self, action: &[u32]) {
        if let Some(&a) = action.first()
            && a > 0
        {
            self.open = Some(a as usize - 1);
        }
    }
    fn n_attributes(&self) -> usize {
        self.cfg.n_attr
    }
    fn reset(&mut self, rng: &mut Rng, n_diff: Option<usize>) {
        self.attrs.reset(rng, n_diff);
        self.open = None;
    }
    fn click(&mut self, element: usize) {
        if element < self.cfg.n_attr {
            self.open = Some(element);
        } else {
            self.attrs.select(element - self.cfg.n_attr);
            self.open = None;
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
        self.n_items() * self.cfg.n_per_attr
    }
    fn write_ui(&self, out: &mut [f32]) {
        if let Some(a) = self.open {
            let n = self.cfg.n_per_attr;
            for v in 0..n {
                out[(a * n + v) * n + v] = 1.0;
            }
        }
    }
    fn static_interface(&self, out: &mut [u32]) {
        out.fill(0);
    }
    fn oracle_interface(&self, out: &mut [u32]) {
        out.fill(0);
        let first = (0..self.cfg.n_attr).find(|&a| self.attrs.goal[a] != self.attrs.input[a]);
        if let (Some(a), Some(o)) = (first, out.first_mut()) {
            *o = (a + 1) as u32;
        }
    }
    fn scripted_user(&self) -> usize {
        if let Some(a) = self.open {
            let item = a * self.cfg.n_per_attr + self.attrs.goal[a];
            if self.attrs.needed(item) {
                return self.cfg.n_attr + self.attrs.goal[a];
            }
        }
        (0..self.cfg.n_attr)
            .find(|&a| self.attrs.goal[a] != self.attrs.input[a])
            .unwrap_or(0)
    }
    fn element_label(&self, element: usize) -> String {
        let thesis = self.cfg.n_attr == 5 && self.cfg.n_per_attr == 3;
        if element < self.cfg.n_attr {
            return if thesis {
                THESIS_ATTRS[element % 5].into()
            } else {
                format!("attr{element}")
            };
        }
        let i = element - self.cfg.n_attr;
        let (a, v) = (i / self.cfg.n_per_attr, i % self.cfg.n_per_attr);
        if thesis {
            format!("{}:{}", THESIS_ATTRS[a % 5], THESIS_STATES[a % 5][v % 3])
        } else {
            format!("attr{a}:{v}")
        }
    }
    fn describe(&self) -> String {
        let vals = |v: &[usize]| -> String {
            v.iter()
                .enumerate()
                .map(|(a, &x)| self.element_label(self.cfg.n_attr + a * self.cfg.n_per_attr + x))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "open: {} | input: {} | goal: {}",
            self.open
                .map_or_else(|| "none".to_string(), |a| self.element_label(a)),
            vals(&self.attrs.input),
            vals(&self.attrs.goal)
        )
    }
    fn default_max_steps(&self) -> usize {
        2 * self.n_elements()
    }
}
