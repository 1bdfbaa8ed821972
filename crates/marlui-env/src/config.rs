//! Building an environment from a task name and `key = value` pairs (what Python's
//! `**config` becomes). Unknown keys and values of the wrong type are errors.

use crate::env::{ConfigError, EnvConfig, InitialState};
use crate::task::{
    AnyTask, BlockBuilding, BlockConfig, CharacterConfig, CharacterCreation, GoalSplit,
    NumberEntry, OutOfReach, PhotoConfig, PhotoMenu, ReachConfig,
};
use crate::user::{GoalErrorCounting, LearnedMotorConfig};

/// A configuration value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// An integer.
    Int(i64),
    /// A float.
    Float(f64),
    /// A boolean.
    Bool(bool),
    /// A string.
    Str(String),
    /// Python `None`.
    None,
}

/// The task names.
pub const TASKS: &[&str] = &[
    "character_creation",
    "number_entry",
    "block_building",
    "out_of_reach",
    "photo_menu",
];

/// Keys every task accepts.
pub const COMMON_KEYS: &[&str] = &[
    "alpha",
    "goal_error",
    "a_vs",
    "b_vs",
    "a_hh",
    "b_hh",
    "expertise_persists",
    "sigma_fraction",
    "k",
    "beta",
    "y0",
    "t0",
    "min_distance",
    "endpoint_noise",
    "learned_motor",
    "sigma_min",
    "sigma_max",
    "motor_lambda",
    "motor_distance_weight",
    "stack_size",
    "max_steps",
    "iad_mean",
    "iad",
];

fn task_keys(task: &str) -> &'static [&'static str] {
    match task {
        "character_creation" => &[
            "n_attr",
            "n_per_attr",
            "n_toolbar",
            "goal_fraction",
            "goal_split_seed",
            "goal_holdout",
        ],
        "photo_menu" => &[
            "n_attr",
            "n_per_attr",
            "goal_fraction",
            "goal_split_seed",
            "goal_holdout",
        ],
        "block_building" => &["n_columns", "n_levels"],
        "out_of_reach" => &["n_objects"],
        _ => &[],
    }
}

struct Params<'a> {
    items: &'a [(String, Value)],
}

impl Params<'_> {
    fn get(&self, key: &str) -> Option<&Value> {
        self.items.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }
    fn float(&self, key: &str, default: f64) -> Result<f64, ConfigError> {
        match self.get(key) {
            None | Some(Value::None) => Ok(default),
            Some(Value::Float(f)) => Ok(*f),
            Some(Value::Int(i)) => Ok(*i as f64),
            Some(v) => Err(ConfigError(format!("{key} must be a number, got {v:?}"))),
        }
    }
    fn size(&self, key: &str, default: usize) -> Result<usize, ConfigError> {
        match self.get(key) {
            None | Some(Value::None) => Ok(default),
            Some(Value::Int(i)) if *i >= 0 && *i <= 1 << 20 => Ok(*i as usize),
            Some(v) => Err(ConfigError(format!(
                "{key} must be an integer in [0, 2^20], got {v:?}"
            ))),
        }
    }
    fn opt_size(&self, key: &str) -> Result<Option<usize>, ConfigError> {
        match self.get(key) {
            None | Some(Value::None) => Ok(None),
            _ => self.size(key, 0).map(Some),
        }
    }
    fn seed(&self, key: &str, default: u64) -> Result<u64, ConfigError> {
        match self.get(key) {
            None | Some(Value::None) => Ok(default),
            Some(Value::Int(i)) if *i >= 0 => Ok(*i as u64),
            Some(v) => Err(ConfigError(format!(
                "{key} must be a non-negative integer, got {v:?}"
            ))),
        }
    }
    /// The goal split of the attribute tasks (`goal_fraction`, `goal_split_seed`,
    /// `goal_holdout`); validated when the task applies it.
    fn goal_split(&self) -> Result<GoalSplit, ConfigError> {
        let d = GoalSplit::default();
        Ok(GoalSplit {
            fraction: self.float("goal_fraction", d.fraction)?,
            seed: self.seed("goal_split_seed", d.seed)?,
            holdout: self.flag("goal_holdout", d.holdout)?,
        })
    }
    fn flag(&self, key: &str, default: bool) -> Result<bool, ConfigError> {
        match self.get(key) {
            None | Some(Value::None) => Ok(default),
            Some(Value::Bool(b)) => Ok(*b),
            Some(v) => Err(ConfigError(format!("{key} must be a bool, got {v:?}"))),
        }
    }
}

/// Builds the task and environment configuration. `params` are `(key, value)` pairs.
pub fn build(task: &str, params: &[(String, Value)]) -> Result<(AnyTask, EnvConfig), ConfigError> {
    if !TASKS.contains(&task) {
        return Err(ConfigError(format!(
            "unknown task {task:?}; expected one of {TASKS:?}"
        )));
    }
    let tk = task_keys(task);
    if let Some((k, _)) = params
        .iter()
        .find(|(k, _)| !COMMON_KEYS.contains(&k.as_str()) && !tk.contains(&k.as_str()))
    {
        return Err(ConfigError(format!(
            "unknown config key {k:?} for task {task:?}; expected one of {COMMON_KEYS:?} or {tk:?}"
        )));
    }
    let p = Params { items: params };
    let mut cfg = EnvConfig::default();
    let u = &mut cfg.user;
    u.alpha = p.float("alpha", u.alpha)?;
    u.goal_error = match p.get("goal_error") {
        None | Some(Value::None) => u.goal_error,
        Some(Value::Str(s)) if s == "attributes" => GoalErrorCounting::Attributes,
        Some(Value::Str(s)) if s == "entries" => GoalErrorCounting::Entries,
        Some(v) => {
            return Err(ConfigError(format!(
                "goal_error must be 'attributes' or 'entries', got {v:?}"
            )));
        }
    };
    let d = &mut u.decision;
    d.a_vs = p.float("a_vs", d.a_vs)?;
    d.b_vs = p.float("b_vs", d.b_vs)?;
    d.a_hh = p.float("a_hh", d.a_hh)?;
    d.b_hh = p.float("b_hh", d.b_hh)?;
    d.expertise_persists = p.flag("expertise_persists", d.expertise_persists)?;
    let m = &mut u.motor;
    m.sigma_fraction = p.float("sigma_fraction", m.sigma_fraction)?;
    m.k = p.float("k", m.k)?;
    m.beta = p.float("beta", m.beta)?;
    m.y0 = p.float("y0", m.y0)?;
    m.t0 = p.float("t0", m.t0)?;
    m.min_distance = p.float("min_distance", m.min_distance)?;
    m.endpoint_noise = p.flag("endpoint_noise", m.endpoint_noise)?;
    // The thesis runs out-of-reach grabbing with the learned lower level.
    if p.flag("learned_motor", task == "out_of_reach")? {
        let l = LearnedMotorConfig::default();
        u.learned_motor = Some(LearnedMotorConfig {
            sigma_min: p.float("sigma_min", l.sigma_min)?,
            sigma_max: p.float("sigma_max", l.sigma_max)?,
            lambda: p.float("motor_lambda", l.lambda)?,
            distance_weight: p.float("motor_distance_weight", l.distance_weight)?,
        });
    }
    cfg.stack_size = p.size("stack_size", cfg.stack_size)?;
    cfg.max_steps = p.opt_size("max_steps")?;
    if let Some(k) = p.opt_size("iad")? {
        cfg.initial = InitialState::Fixed(k);
    } else if let Some(Value::Float(_) | Value::Int(_)) = p.get("iad_mean") {
        cfg.initial = InitialState::Curriculum {
            mean: p.float("iad_mean", 1.0)?,
        };
    } else if let Some(v) = p.get("iad_mean").filter(|v| **v != Value::None) {
        return Err(ConfigError(format!("iad_mean must be a number, got {v:?}")));
    }
    let task = match task {
        "character_creation" => {
            let split = p.goal_split()?;
            let c = CharacterConfig::default();
            let c = CharacterConfig {
                n_attr: p.size("n_attr", c.n_attr)?,
                n_per_attr: p.size("n_per_attr", c.n_per_attr)?,
                n_toolbar: p.size("n_toolbar", c.n_toolbar)?,
            };
            AnyTask::Character(
                CharacterCreation::new(c)
                    .and_then(|t| t.with_goal_split(split))
                    .map_err(ConfigError)?,
            )
        }
        "photo_menu" => {
            let split = p.goal_split()?;
            let c = PhotoConfig::default();
            let c = PhotoConfig {
                n_attr: p.size("n_attr", c.n_attr)?,
                n_per_attr: p.size("n_per_attr", c.n_per_attr)?,
            };
            AnyTask::Photo(
                PhotoMenu::new(c)
                    .and_then(|t| t.with_goal_split(split))
                    .map_err(ConfigError)?,
            )
        }
        "number_entry" => AnyTask::Number(NumberEntry::new()),
        "block_building" => {
            let c = BlockConfig::default();
            let c = BlockConfig {
                n_columns: p.size("n_columns", c.n_columns)?,
                n_levels: p.size("n_levels", c.n_levels)?,
            };
            AnyTask::Blocks(BlockBuilding::new(c).map_err(ConfigError)?)
        }
        "out_of_reach" => {
            let c = ReachConfig::default();
            let c = ReachConfig {
                n_objects: p.size("n_objects", c.n_objects)?,
            };
            AnyTask::Reach(OutOfReach::new(c).map_err(ConfigError)?)
        }
        other => return Err(ConfigError(format!("unknown task {other:?}"))),
    };
    Ok((task, cfg))
}
