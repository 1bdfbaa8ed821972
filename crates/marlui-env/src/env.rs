//! One MARLUI environment: the turn structure shared by every task.
//!
//! A cycle is (1) the interface agent's action, (2) the user's high-level decision (a target
//! slot), (3) the motor step (the WHo model, or the `user_motor` agent when the learned lower
//! level is enabled); rewards are computed after the motor step.

use crate::rng::Rng;
use crate::task::{AnyTask, Task};
use crate::user::{DecisionConfig, UserConfig};

/// The agents, in turn order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Agent {
    /// The interface agent: adapts the UI without seeing the goal.
    Interface,
    /// The user's high-level decision policy: picks a target slot.
    User,
    /// The learned lower level (only when [`UserConfig::learned_motor`] is set).
    UserMotor,
}

impl Agent {
    /// The agent's name in Python (`"interface"`, `"user"`, `"user_motor"`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Agent::Interface => "interface",
            Agent::User => "user",
            Agent::UserMotor => "user_motor",
        }
    }

    /// Index into per-agent arrays (turn order).
    #[must_use]
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Whose turn it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The interface acts next.
    Interface,
    /// The user's high-level policy acts next.
    User,
    /// The learned motor level acts next.
    Motor,
    /// The episode has ended; call `reset`.
    Done,
}

/// An action or observation space.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// `{0, …, n−1}`.
    Discrete(u32),
    /// One `{0, …, n_i−1}` per entry.
    MultiDiscrete(Vec<u32>),
    /// Reals in `[low, high]` of the given length.
    Box {
        /// Lower bound of every entry.
        low: f32,
        /// Upper bound of every entry.
        high: f32,
        /// Number of entries.
        len: usize,
    },
}

impl core::fmt::Display for Space {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Space::Discrete(n) => write!(f, "Discrete({n})"),
            Space::MultiDiscrete(v) => write!(f, "MultiDiscrete({v:?})"),
            Space::Box { low, high, len } => write!(f, "Box({low}, {high}, ({len},), float32)"),
        }
    }
}

/// A rejected action: names the agent and the space it should come from.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionError {
    /// Agent name.
    pub agent: &'static str,
    /// The expected space.
    pub expected: String,
    /// What was wrong.
    pub detail: String,
}

impl core::fmt::Display for ActionError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "invalid action for agent '{}': {}; expected an element of {}",
            self.agent, self.detail, self.expected
        )
    }
}

impl std::error::Error for ActionError {}

/// How episodes start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InitialState {
    /// The task's uniform initial state (goal and input uniform, never already solved).
    Uniform,
    /// Curriculum (thesis appendix A): the number of initial attribute differences is
    /// `round(clip(N(mean, 1), 1, n_attr))`.
    Curriculum {
        /// The mean, set by the trainer.
        mean: f64,
    },
    /// Exactly this many initial attribute differences.
    Fixed(usize),
}

/// Environment settings that are not task sizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvConfig {
    /// The simulated user.
    pub user: UserConfig,
    /// Length `k` of the interface agent's history of touched elements. 5: our choice (the
    /// thesis does not give it), one per character attribute.
    pub stack_size: usize,
    /// Episode limit in user actions (truncation); `None`: the task's default.
    pub max_steps: Option<usize>,
    /// How episodes start.
    pub initial: InitialState,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            user: UserConfig::default(),
            stack_size: 5,
            max_steps: None,
            initial: InitialState::Uniform,
        }
    }
}

/// The metrics the thesis reports, for the current (or just finished) episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeInfo {
    /// User actions (clicks) so far.
    pub n_actions: u32,
    /// Summed decision and movement time (s).
    pub task_time: f64,
    /// Whether the goal was reached.
    pub success: bool,
    /// `E_gd` after the last step.
    pub goal_error: f64,
    /// Whether the last click landed in the chosen slot.
    pub hit: bool,
    /// Initial attribute differences of this episode.
    pub initial_differences: u32,
}

/// Largest observation length [`Env::new`] accepts.
pub const MAX_OBS_DIM: usize = 1 << 20;

/// One environment.
#[derive(Debug, Clone)]
pub struct Env {
    task: AnyTask,
    cfg: EnvConfig,
    rng: Rng,
    pos: [f64; 2],
    phase: Phase,
    stack: Vec<usize>,
    stack_len: usize,
    exposures: Vec<u32>,
    target: usize,
    decision_time: f64,
    rewards: [f64; 3],
    terminated: bool,
    truncated: bool,
    info: EpisodeInfo,
    max_steps: usize,
    iface_buf: Vec<u32>,
}

/// A configuration error (bad task sizes or parameters).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError(pub String);

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ConfigError {}

impl Env {
    /// An environment; call [`Env::reset`] before stepping.
    pub fn new(task: AnyTask, cfg: EnvConfig) -> Result<Self, ConfigError> {
        let u = &cfg.user;
        let finite = [
            u.alpha,
            u.decision.a_vs,
            u.decision.b_vs,
            u.decision.a_hh,
            u.decision.b_hh,
            u.motor.sigma_fraction,
            u.motor.k,
            u.motor.beta,
            u.motor.y0,
            u.motor.t0,
            u.motor.min_distance,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err(ConfigError("every user parameter must be finite".into()));
        }
        if !(0.0..=1.0).contains(&u.alpha) {
            return Err(ConfigError(format!(
                "alpha must be in [0, 1], got {}",
                u.alpha
            )));
        }
        if !(u.motor.beta > 0.0 && u.motor.beta < 1.0) {
            return Err(ConfigError(format!(
                "beta must be in (0, 1), got {}",
                u.motor.beta
            )));
        }
        if u.motor.k <= 0.0 || u.motor.sigma_fraction <= 0.0 || u.motor.min_distance <= 0.0 {
            return Err(ConfigError(
                "k, sigma_fraction and min_distance must be positive".into(),
            ));
        }
        if let Some(l) = u.learned_motor
            && !(l.sigma_min > 0.0
                && l.sigma_max >= l.sigma_min
                && (0.0..=1.0).contains(&l.lambda)
                && l.distance_weight >= 0.0
                && l.sigma_max.is_finite()
                && l.distance_weight.is_finite())
        {
            return Err(ConfigError(format!(
                "learned motor needs 0 < sigma_min <= sigma_max, lambda in [0, 1], distance_weight >= 0 (got {l:?})"
            )));
        }
        if let InitialState::Curriculum { mean } = cfg.initial
            && !mean.is_finite()
        {
            return Err(ConfigError("curriculum mean must be finite".into()));
        }
        if cfg.max_steps == Some(0) {
            return Err(ConfigError("max_steps must be at least 1".into()));
        }
        // Observation sizes are products of user-chosen sizes: bound them so that a typo
        // becomes an error, not an allocation failure.
        let dims = [
            2u128 + task.ui_dim() as u128 + 2 * task.input_dim() as u128,
            2u128
                + task.input_dim() as u128
                + task.ui_dim() as u128
                + cfg.stack_size as u128 * task.n_elements() as u128,
        ];
        if dims.iter().any(|&d| d > MAX_OBS_DIM as u128) {
            return Err(ConfigError(format!(
                "observations would have {dims:?} entries; the limit is {MAX_OBS_DIM} (smaller task sizes or stack_size)"
            )));
        }
        let max_steps = cfg.max_steps.unwrap_or_else(|| task.default_max_steps());
        let n_ex = task.n_elements() * task.n_slots();
        let n_if = task.interface_nvec().len();
        Ok(Self {
            stack: vec![0; cfg.stack_size],
            stack_len: 0,
            exposures: vec![0; n_ex],
            task,
            cfg,
            rng: Rng::new(0),
            pos: [0.5, 0.5],
            phase: Phase::Done,
            target: 0,
            decision_time: 0.0,
            rewards: [0.0; 3],
            terminated: false,
            truncated: false,
            info: EpisodeInfo::default(),
            max_steps,
            iface_buf: vec![0; n_if],
        })
    }

    /// The task.
    #[must_use]
    pub fn task(&self) -> &AnyTask {
        &self.task
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// Sets the curriculum mean (`None`: back to the uniform initial state). Takes effect at
    /// the next reset.
    pub fn set_curriculum_mean(&mut self, mean: Option<f64>) {
        self.cfg.initial = match mean {
            Some(m) if m.is_finite() => InitialState::Curriculum { mean: m },
            _ => InitialState::Uniform,
        };
    }

    /// The agents of this environment, in turn order.
    #[must_use]
    pub fn agents(&self) -> &'static [Agent] {
        if self.cfg.user.learned_motor.is_some() {
            &[Agent::Interface, Agent::User, Agent::UserMotor]
        } else {
            &[Agent::Interface, Agent::User]
        }
    }

    /// Episode limit in user actions.
    #[must_use]
    pub fn max_steps(&self) -> usize {
        self.max_steps
    }

    /// The agent's action space.
    #[must_use]
    pub fn action_space(&self, agent: Agent) -> Space {
        match agent {
            Agent::Interface => Space::MultiDiscrete(self.task.interface_nvec().to_vec()),
            Agent::User => Space::Discrete(self.task.n_slots() as u32),
            Agent::UserMotor => Space::Box {
                low: 0.0,
                high: 1.0,
                len: 3,
            },
        }
    }

    /// Length of the agent's observation (a `Box(0, 1)` of `f32`).
    ///
    /// * user: `p (2) | m | x | g` (thesis Eq. sd)
    /// * interface: `p (2) | x | m | o`, `o` = the last `k` touched elements, one-hot each,
    ///   most recent first (thesis Eq. si)
    /// * user_motor: `p (2) | t` one-hot target slot (appendix "Learned Lower Level")
    #[must_use]
    pub fn obs_dim(&self, agent: Agent) -> usize {
        let t = &self.task;
        match agent {
            Agent::User => 2 + t.ui_dim() + 2 * t.input_dim(),
            Agent::Interface => {
                2 + t.input_dim() + t.ui_dim() + self.cfg.stack_size * t.n_elements()
            }
            Agent::UserMotor => 2 + t.n_slots(),
        }
    }

    /// Writes the agent's observation into `out` (length [`Env::obs_dim`]).
    pub fn write_obs(&self, agent: Agent, out: &mut [f32]) {
        out.fill(0.0);
        self.write_obs_zeroed(agent, out);
    }

    /// [`Env::write_obs`] into a buffer the caller guarantees is all zeros (the result is
    /// wrong otherwise; used for fresh zeroed batch buffers).
    pub fn write_obs_zeroed(&self, agent: Agent, out: &mut [f32]) {
        if out.len() < self.obs_dim(agent) {
            return;
        }
        out[0] = self.pos[0] as f32;
        out[1] = self.pos[1] as f32;
        let t = &self.task;
        let (ni, nu) = (t.input_dim(), t.ui_dim());
        match agent {
            Agent::User => {
                t.write_ui(&mut out[2..2 + nu]);
                t.write_input(&mut out[2 + nu..2 + nu + ni]);
                t.write_goal(&mut out[2 + nu + ni..2 + nu + 2 * ni]);
            }
            Agent::Interface => {
                t.write_input(&mut out[2..2 + ni]);
                t.write_ui(&mut out[2 + ni..2 + ni + nu]);
                let base = 2 + ni + nu;
                let ne = t.n_elements();
                for (j, &e) in self.stack[..self.stack_len].iter().enumerate() {
                    out[base + j * ne + e] = 1.0;
                }
            }
            Agent::UserMotor => {
                if self.phase == Phase::Motor {
                    out[2 + self.target] = 1.0;
                }
            }
        }
    }

    /// Starts an episode. `seed` re-seeds the environment (and clears the user's expertise);
    /// `n_diff` overrides the initial-state distribution for this episode.
    pub fn reset(&mut self, seed: Option<u64>, n_diff: Option<usize>) {
        if let Some(s) = seed {
            self.rng = Rng::new(s);
            self.exposures.fill(0);
        } else if !self.cfg.user.decision.expertise_persists {
            self.exposures.fill(0);
        }
        let n_attr = self.task.n_attributes();
        let k = n_diff.or(match self.cfg.initial {
            InitialState::Uniform => None,
            InitialState::Fixed(k) => Some(k),
            InitialState::Curriculum { mean } => {
                let x = mean + self.rng.normal();
                Some(x.clamp(1.0, n_attr.max(1) as f64).round() as usize)
            }
        });
        self.task.reset(&mut self.rng, k);
        self.pos = [self.rng.uniform(), self.rng.uniform()];
        self.phase = Phase::Interface;
        self.stack_len = 0;
        self.rewards = [0.0; 3];
        self.terminated = false;
        self.truncated = false;
        let mismatched = self
            .task
            .mismatches(crate::user::GoalErrorCounting::Attributes);
        self.info = EpisodeInfo {
            goal_error: -self.task.mismatches(self.cfg.user.goal_error) / n_attr.max(1) as f64,
            initial_differences: mismatched as u32,
            ..EpisodeInfo::default()
        };
    }

    /// Whose turn it is.
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.phase
    }

    fn wrong_phase(&self, agent: Agent) -> ActionError {
        ActionError {
            agent: agent.name(),
            expected: self.action_space(agent).to_string(),
            detail: format!("it is not this agent's turn (phase {:?})", self.phase),
        }
    }

    /// Checks an interface action without applying it.
    pub fn check_interface(&self, action: &[u32]) -> Result<(), ActionError> {
        let nvec = self.task.interface_nvec();
        let err = |detail: String| ActionError {
            agent: Agent::Interface.name(),
            expected: Space::MultiDiscrete(nvec.to_vec()).to_string(),
            detail,
        };
        if action.len() != nvec.len() {
            return Err(err(format!(
                "got {} entries, need {}",
                action.len(),
                nvec.len()
            )));
        }
        if let Some((i, (&a, &n))) = action
            .iter()
            .zip(nvec)
            .enumerate()
            .find(|(_, (a, n))| a >= n)
        {
            return Err(err(format!("entry {i} is {a}, must be below {n}")));
        }
        Ok(())
    }

    /// Checks a user (high-level) action without applying it.
    pub fn check_user(&self, slot: i64) -> Result<(), ActionError> {
        let n = self.task.n_slots();
        if slot < 0 || slot as u64 >= n as u64 {
            return Err(ActionError {
                agent: Agent::User.name(),
                expected: Space::Discrete(n as u32).to_string(),
                detail: format!("{slot} is out of range"),
            });
        }
        Ok(())
    }

    /// Checks a learned-motor action without applying it.
    pub fn check_motor(&self, action: &[f32]) -> Result<(), ActionError> {
        let err = |detail: String| ActionError {
            agent: Agent::UserMotor.name(),
            expected: self.action_space(Agent::UserMotor).to_string(),
            detail,
        };
        if self.cfg.user.learned_motor.is_none() {
            return Err(err("the learned motor level is not enabled".into()));
        }
        if action.len() != 3 {
            return Err(err(format!("got {} entries, need 3", action.len())));
        }
        if let Some(v) = action.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return Err(err(format!("{v} is outside [0, 1]")));
        }
        Ok(())
    }

    /// The interface agent acts.
    pub fn step_interface(&mut self, action: &[u32]) -> Result<(), ActionError> {
        if self.phase != Phase::Interface {
            return Err(self.wrong_phase(Agent::Interface));
        }
        self.check_interface(action)?;
        self.apply_interface_checked(action);
        Ok(())
    }

    /// `step_interface` for an action [`Env::check_interface`] accepted in this phase.
    pub(crate) fn apply_interface_checked(&mut self, action: &[u32]) {
        self.task.apply_interface(action);
        self.phase = Phase::User;
    }

    /// The user's high-level policy picks a target slot. Without the learned motor level the
    /// motor step follows at once and the cycle ends.
    pub fn step_user(&mut self, slot: i64) -> Result<(), ActionError> {
        if self.phase != Phase::User {
            return Err(self.wrong_phase(Agent::User));
        }
        self.check_user(slot)?;
        self.apply_user_checked(slot as usize);
        Ok(())
    }

    /// `step_user` for a slot [`Env::check_user`] accepted in this phase.
    pub(crate) fn apply_user_checked(&mut self, slot: usize) {
        self.target = slot;
        let n_slots = self.task.n_slots();
        let n_visible = (0..n_slots)
            .filter(|&s| self.task.slot_element(s).is_some())
            .count();
        let expertise = match self.task.slot_element(slot) {
            Some(e) => {
                let c = &mut self.exposures[e * n_slots + slot];
                let x = DecisionConfig::expertise(*c);
                *c = c.saturating_add(1);
                x
            }
            None => 0.0,
        };
        self.decision_time = self.cfg.user.decision.decision_time(n_visible, expertise);
        if self.cfg.user.learned_motor.is_some() {
            self.phase = Phase::Motor;
        } else {
            let rect = self.task.slot_rect(slot);
            if rect.width() > 0.0 {
                let sigma = self.cfg.user.motor.sigma_fraction * rect.width();
                self.motor(Some(rect.centre()), sigma, None);
            } else {
                // A slot the current UI does not show: the user waits (decision time only).
                self.motor(None, 0.0, None);
            }
        }
    }

    /// The learned motor level acts: `action = (μx, μy, σ) ∈ [0, 1]³`, σ mapped linearly onto
    /// `[sigma_min, sigma_max]`.
    pub fn step_motor(&mut self, action: &[f32]) -> Result<(), ActionError> {
        if self.phase != Phase::Motor {
            return Err(self.wrong_phase(Agent::UserMotor));
        }
        self.check_motor(action)?;
        let Some(l) = self.cfg.user.learned_motor else {
            return Err(self.wrong_phase(Agent::UserMotor));
        };
        let sigma = l.sigma_min + f64::from(action[2]) * (l.sigma_max - l.sigma_min);
        self.motor(
            Some([f64::from(action[0]), f64::from(action[1])]),
            sigma,
            Some(l),
        );
        Ok(())
    }

    /// The motor step toward `mu` (`None`: no movement) and the end of the cycle.
    fn motor(
        &mut self,
        mu: Option<[f64; 2]>,
        sigma: f64,
        learned: Option<crate::user::LearnedMotorConfig>,
    ) {
        let m = &self.cfg.user.motor;
        let (t_m, landed, mu) = match mu {
            Some(mu) => {
                let d = ((mu[0] - self.pos[0]).powi(2) + (mu[1] - self.pos[1]).powi(2)).sqrt();
                let t_m = m.movement_time(sigma, d);
                let end = if m.endpoint_noise {
                    let [zx, zy] = self.rng.normal_pair();
                    [
                        (mu[0] + sigma * zx).clamp(0.0, 1.0),
                        (mu[1] + sigma * zy).clamp(0.0, 1.0),
                    ]
                } else {
                    mu
                };
                let end = self.task.clamp_endpoint(end);
                self.pos = end;
                let n_slots = self.task.n_slots();
                let landed = (0..n_slots).find(|&s| self.task.slot_rect(s).contains(end));
                (t_m, landed, mu)
            }
            None => (0.0, None, self.pos),
        };
        let hit = landed == Some(self.target);
        if let Some(e) = landed.and_then(|s| self.task.slot_element(s)) {
            self.task.click(e);
            if self.cfg.stack_size > 0 {
                let k = self.cfg.stack_size;
                self.stack.copy_within(0..k - 1, 1);
                self.stack[0] = e;
                self.stack_len = (self.stack_len + 1).min(k);
            }
        }
        let u = &self.cfg.user;
        let n_attr = self.task.n_attributes().max(1) as f64;
        let e_gd = -self.task.mismatches(u.goal_error) / n_attr;
        let success = self.task.success();
        let step_time = self.decision_time + t_m;
        let r_d = u.alpha * e_gd - (1.0 - u.alpha) * step_time + if success { 1.0 } else { 0.0 };
        self.rewards = [r_d, r_d, 0.0];
        if let Some(l) = learned {
            let c = self.task.slot_rect(self.target).centre();
            let dist2 = (mu[0] - c[0]).powi(2) + (mu[1] - c[1]).powi(2);
            let miss = if hit { 0.0 } else { -1.0 };
            self.rewards[2] = l.lambda * miss - (1.0 - l.lambda) * t_m - l.distance_weight * dist2;
        }
        self.info.n_actions += 1;
        self.info.task_time += step_time;
        self.info.success = success;
        self.info.goal_error = e_gd;
        self.info.hit = hit;
        self.terminated = success || self.task.failed();
        self.truncated = !self.terminated && self.info.n_actions as usize >= self.max_steps;
        self.phase = if self.terminated || self.truncated {
            Phase::Done
        } else {
            Phase::Interface
        };
    }

    /// One full cycle: interface, user and (when learned) motor actions. On error nothing
    /// changes.
    pub fn step(
        &mut self,
        interface: &[u32],
        user: i64,
        motor: Option<&[f32]>,
    ) -> Result<(), ActionError> {
        if self.phase != Phase::Interface {
            return Err(self.wrong_phase(Agent::Interface));
        }
        self.check_interface(interface)?;
        self.check_user(user)?;
        if self.cfg.user.learned_motor.is_some() {
            self.check_motor(motor.unwrap_or(&[]))?;
        }
        self.step_interface(interface)?;
        self.step_user(user)?;
        if let Some(m) = motor
            && self.phase == Phase::Motor
        {
            self.step_motor(m)?;
        }
        Ok(())
    }

    /// The agent's reward from the last motor step (0 before the first one of an episode).
    #[must_use]
    pub fn reward(&self, agent: Agent) -> f64 {
        self.rewards[agent.index()]
    }

    /// The episode ended in success.
    #[must_use]
    pub fn terminated(&self) -> bool {
        self.terminated
    }

    /// The episode hit the time limit.
    #[must_use]
    pub fn truncated(&self) -> bool {
        self.truncated
    }

    /// Metrics of the current episode.
    #[must_use]
    pub fn info(&self) -> EpisodeInfo {
        self.info
    }

    /// End-effector position (normalised).
    #[must_use]
    pub fn position(&self) -> [f64; 2] {
        self.pos
    }

    /// The target slot of the current cycle.
    #[must_use]
    pub fn target(&self) -> usize {
        self.target
    }

    /// The task's static interface action (in a reusable buffer).
    #[must_use]
    pub fn static_interface_action(&mut self) -> &[u32] {
        let mut b = core::mem::take(&mut self.iface_buf);
        self.task.static_interface(&mut b);
        self.iface_buf = b;
        &self.iface_buf
    }

    /// The goal-oracle interface action.
    #[must_use]
    pub fn oracle_interface_action(&mut self) -> &[u32] {
        let mut b = core::mem::take(&mut self.iface_buf);
        self.task.oracle_interface(&mut b);
        self.iface_buf = b;
        &self.iface_buf
    }

    /// Whether the current goal is in the training set of the task's goal split
    /// (`goal_fraction`, `goal_split_seed`; `None` for tasks without one).
    #[must_use]
    pub fn goal_in_training_set(&self) -> Option<bool> {
        self.task.goal_in_training_set()
    }

    /// The scripted user's target slot for the UI it sees now.
    #[must_use]
    pub fn scripted_user_action(&self) -> usize {
        self.task.scripted_user()
    }

    /// The scripted motor action: aim at the target's centre with the model's σ.
    #[must_use]
    pub fn scripted_motor_action(&self) -> [f32; 3] {
        let rect = self.task.slot_rect(self.target);
        let c = rect.centre();
        let sigma = self.cfg.user.motor.sigma_fraction * rect.width();
        let s = match self.cfg.user.learned_motor {
            Some(l) if l.sigma_max > l.sigma_min => {
                ((sigma - l.sigma_min) / (l.sigma_max - l.sigma_min)).clamp(0.0, 1.0)
            }
            _ => 0.0,
        };
        [c[0] as f32, c[1] as f32, s as f32]
    }

    /// Text rendering: slots, input, goal, position.
    #[must_use]
    pub fn render_text(&self) -> String {
        let t = &self.task;
        let slots: Vec<String> = (0..t.n_slots())
            .map(|s| match t.slot_element(s) {
                Some(e) => format!("[{}] {}", s, t.element_label(e)),
                None => format!("[{s}] -"),
            })
            .collect();
        format!(
            "{} | {} | {} | pos ({:.3}, {:.3}) | actions {} time {:.2}s",
            t.name(),
            slots.join("  "),
            t.describe(),
            self.pos[0],
            self.pos[1],
            self.info.n_actions,
            self.info.task_time
        )
    }

    /// RGB rendering of the UI, `size × size × 3` bytes, row-major: grey background, one
    /// coloured square per occupied slot (colour by element), empty slots outlined, the chosen
    /// element of the input marked white, the end effector a black dot.
    #[must_use]
    pub fn render_rgb(&self, size: usize) -> Vec<u8> {
        if size < 8 {
            return vec![200u8; size * size * 3];
        }
        let mut img = vec![200u8; size * size * 3];
        let t = &self.task;
        let px = |v: f64| ((v * size as f64) as isize).clamp(0, size as isize - 1) as usize;
        let mut input = vec![0f32; t.input_dim()];
        t.write_input(&mut input);
        for s in 0..t.n_slots() {
            let r = t.slot_rect(s);
            let (x0, x1, y0, y1) = (px(r.x0), px(r.x1), px(r.y0), px(r.y1));
            let colour = match t.slot_element(s) {
                Some(e) => palette(e),
                None => [120, 120, 120],
            };
            let selected = t
                .slot_element(s)
                .is_some_and(|e| input.get(e).is_some_and(|&v| v > 0.5));
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let edge = x <= x0 + 1 || x + 1 >= x1 || y <= y0 + 1 || y + 1 >= y1;
                    let c = if edge {
                        if selected {
                            [255, 255, 255]
                        } else {
                            [40, 40, 40]
                        }
                    } else if t.slot_element(s).is_some() {
                        colour
                    } else {
                        [200, 200, 200]
                    };
                    let i = (y * size + x) * 3;
                    img[i..i + 3].copy_from_slice(&c);
                }
            }
        }
        let (cx, cy) = (px(self.pos[0]), px(self.pos[1]));
        let rad = (size / 64).max(1);
        for y in cy.saturating_sub(rad)..=(cy + rad).min(size - 1) {
            for x in cx.saturating_sub(rad)..=(cx + rad).min(size - 1) {
                let i = (y * size + x) * 3;
                img[i..i + 3].copy_from_slice(&[0, 0, 0]);
            }
        }
        img
    }
}

fn palette(e: usize) -> [u8; 3] {
    let h = (e as u32).wrapping_mul(2_654_435_761);
    [
        64 + (h >> 24) as u8 % 160,
        64 + (h >> 16) as u8 % 160,
        64 + (h >> 8) as u8 % 160,
    ]
}
