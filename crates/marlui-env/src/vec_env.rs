//! Batched stepping: `n` environments in one call over flat, structure-of-arrays buffers.
//!
//! * Actions: interface `n × L` (`L` = length of the interface nvec), user `n`, motor `n × 3`
//!   (only with the learned motor level), all row-major.
//! * Observations are returned for the agent whose turn is next only (the turn-based
//!   multi-agent convention of RLlib); [`VecEnv::write_obs`] gives any agent's on demand.
//! * Finished environments reset at once: the returned observation is the first of the new
//!   episode, while rewards, `terminated`, `truncated` and the metrics describe the step that
//!   finished the old one.
//! * Turn-based, as the thesis orders a cycle: each call is one agent's turn in every
//!   environment (interface, then user, then user_motor when the learned level is on), so the
//!   user always acts on the UI the interface has just set. [`VecEnv::turn`] names the agent
//!   whose actions the next call reads; rewards come on the turn that ends a cycle.
//! * Every action is checked before any environment moves: on error nothing changes.

use crate::env::{ActionError, Agent, ConfigError, Env, EnvConfig, Phase};
use crate::policies::InterfacePolicy;
use crate::rng::{Rng, splitmix64};
use crate::task::{AnyTask, Task};

/// Largest number of environments in one [`VecEnv`].
pub const MAX_ENVS: usize = 1 << 22;
/// Largest `num_envs × observation length` (one output array, 1 GiB of `f32`).
pub const MAX_BATCH_FLOATS: usize = 1 << 28;

/// Output buffers of [`VecEnv::step`] / [`VecEnv::reset`]; every slice has `n` rows.
#[derive(Debug)]
pub struct BatchOut<'a> {
    /// Observations of the agent whose turn is next (after `step`: [`VecEnv::turn`] once it
    /// returns, i.e. [`VecEnv::next_turn`] before; after `reset`: the interface),
    /// `n × obs_dim(that agent)`.
    pub obs: &'a mut [f32],
    /// `obs` is all zeros on entry (fresh zeroed memory): rows are not cleared again.
    pub obs_zeroed: bool,
    /// Interface rewards.
    pub reward_interface: &'a mut [f32],
    /// User rewards.
    pub reward_user: &'a mut [f32],
    /// Motor rewards (empty without the learned level).
    pub reward_motor: &'a mut [f32],
    /// The step ended the episode in success.
    pub terminated: &'a mut [bool],
    /// The step hit the time limit.
    pub truncated: &'a mut [bool],
    /// User actions in the episode so far (of the finished one when it just ended).
    pub n_actions: &'a mut [u32],
    /// Task time (s) so far.
    pub task_time: &'a mut [f32],
    /// Success so far.
    pub success: &'a mut [bool],
}

/// A batch error: which environment and what was wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchError {
    /// Index of the environment whose action was rejected.
    pub env: usize,
    /// The rejection.
    pub error: ActionError,
}

impl core::fmt::Display for BatchError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "environment {}: {}", self.env, self.error)
    }
}

impl std::error::Error for BatchError {}

/// Many environments of one task and configuration.
#[derive(Debug, Clone)]
pub struct VecEnv {
    envs: Vec<Env>,
    sampler: Rng,
    iface_len: usize,
    dims: [usize; 3],
    buf: Vec<u32>,
    learned: bool,
    turn: Agent,
}

impl VecEnv {
    /// `n` copies of the environment. Call [`VecEnv::reset`] before stepping.
    pub fn new(task: AnyTask, cfg: EnvConfig, n: usize) -> Result<Self, ConfigError> {
        if n == 0 || n > MAX_ENVS {
            return Err(ConfigError(format!(
                "num_envs must be in [1, {MAX_ENVS}], got {n}"
            )));
        }
        let proto = Env::new(task, cfg)?;
        let [di, du] = [proto.obs_dim(Agent::Interface), proto.obs_dim(Agent::User)];
        if n.saturating_mul(di.max(du)) > MAX_BATCH_FLOATS {
            return Err(ConfigError(format!(
                "num_envs × observation length = {n} × {} exceeds {MAX_BATCH_FLOATS}",
                di.max(du)
            )));
        }
        let iface_len = proto.task().interface_nvec().len();
        let learned = cfg.user.learned_motor.is_some();
        let dims = [
            proto.obs_dim(Agent::Interface),
            proto.obs_dim(Agent::User),
            if learned {
                proto.obs_dim(Agent::UserMotor)
            } else {
                0
            },
        ];
        Ok(Self {
            envs: vec![proto; n],
            sampler: Rng::new(0),
            iface_len,
            dims,
            buf: vec![0; iface_len],
            learned,
            turn: Agent::Interface,
        })
    }

    /// Number of environments.
    #[must_use]
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false (a `VecEnv` has at least one environment).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The environments.
    #[must_use]
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Observation lengths `[interface, user, user_motor]` (0 when the agent is absent).
    #[must_use]
    pub fn obs_dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Length of one interface action.
    #[must_use]
    pub fn interface_len(&self) -> usize {
        self.iface_len
    }

    /// Whether the learned motor level is an agent.
    #[must_use]
    pub fn learned_motor(&self) -> bool {
        self.learned
    }

    /// Sets the curriculum mean of every environment (next resets).
    pub fn set_curriculum_mean(&mut self, mean: Option<f64>) {
        for e in &mut self.envs {
            e.set_curriculum_mean(mean);
        }
    }

    /// Resets every environment. With a seed, environment `i` gets a seed derived from
    /// `(seed, i)` and the action sampler is re-seeded; without, each continues its stream.
    pub fn reset(&mut self, seed: Option<u64>, out: &mut BatchOut<'_>) -> Result<(), ConfigError> {
        self.check_out(out, Agent::Interface)?;
        if let Some(s) = seed {
            let mut sm = s;
            self.sampler = Rng::new(splitmix64(&mut sm));
            for e in &mut self.envs {
                e.reset(Some(splitmix64(&mut sm)), None);
            }
        } else {
            for e in &mut self.envs {
                e.reset(None, None);
            }
        }
        self.turn = Agent::Interface;
        for i in 0..self.envs.len() {
            self.write_row(i, Agent::Interface, out);
            out.reward_interface[i] = 0.0;
            out.reward_user[i] = 0.0;
            if self.learned {
                out.reward_motor[i] = 0.0;
            }
            out.terminated[i] = false;
            out.truncated[i] = false;
        }
        Ok(())
    }

    fn check_out(&self, out: &BatchOut<'_>, obs_agent: Agent) -> Result<(), ConfigError> {
        let n = self.envs.len();
        let m = if self.learned { n } else { 0 };
        let ok = out.obs.len() == n * self.dims[obs_agent.index()]
            && out.reward_interface.len() == n
            && out.reward_user.len() == n
            && out.reward_motor.len() == m
            && out.terminated.len() == n
            && out.truncated.len() == n
            && out.n_actions.len() == n
            && out.task_time.len() == n
            && out.success.len() == n;
        if ok {
            Ok(())
        } else {
            Err(ConfigError("output buffers have the wrong lengths".into()))
        }
    }

    fn write_row(&self, i: usize, agent: Agent, out: &mut BatchOut<'_>) {
        let e = &self.envs[i];
        let d = self.dims[agent.index()];
        let row = &mut out.obs[i * d..(i + 1) * d];
        if out.obs_zeroed {
            e.write_obs_zeroed(agent, row);
        } else {
            e.write_obs(agent, row);
        }
        let info = e.info();
        out.n_actions[i] = info.n_actions;
        out.task_time[i] = info.task_time as f32;
        out.success[i] = info.success;
    }

    /// Writes `agent`'s observation of every environment into `out` (`n × obs_dim(agent)`).
    pub fn write_obs(&self, agent: Agent, out: &mut [f32]) -> Result<(), ConfigError> {
        let d = self.dims[agent.index()];
        if d == 0 || out.len() != self.envs.len() * d {
            return Err(ConfigError(format!(
                "need a buffer of num_envs × {d} for agent {}",
                agent.name()
            )));
        }
        for (e, row) in self.envs.iter().zip(out.chunks_mut(d)) {
            e.write_obs(agent, row);
        }
        Ok(())
    }

    /// The agent whose turn it is after the next [`VecEnv::step`] (whose observations that
    /// step writes).
    #[must_use]
    pub fn next_turn(&self) -> Agent {
        match (self.turn, self.learned) {
            (Agent::Interface, _) => Agent::User,
            (Agent::User, true) => Agent::UserMotor,
            _ => Agent::Interface,
        }
    }

    /// The agent whose actions the next [`VecEnv::step`] consumes (all environments move in
    /// lockstep: interface, user, then user_motor when the learned level is on).
    #[must_use]
    pub fn turn(&self) -> Agent {
        self.turn
    }

    /// Validates the acting agent's batch of actions (see the module docs for shapes).
    pub fn check_actions(
        &self,
        interface: &[i64],
        user: &[i64],
        motor: &[f32],
    ) -> Result<(), BatchError> {
        let n = self.envs.len();
        let agent = self.turn;
        let (got, per) = match agent {
            Agent::Interface => (interface.len(), self.iface_len),
            Agent::User => (user.len(), 1),
            Agent::UserMotor => (motor.len(), 3),
        };
        if got != n * per {
            return Err(BatchError {
                env: 0,
                error: ActionError {
                    agent: agent.name(),
                    expected: self.envs[0].action_space(agent).to_string(),
                    detail: format!("got {got} values, need num_envs × {per} = {}", n * per),
                },
            });
        }
        let mut buf = vec![0u32; self.iface_len];
        for (i, e) in self.envs.iter().enumerate() {
            let wrap = |error| BatchError { env: i, error };
            match agent {
                Agent::Interface => {
                    let row = &interface[i * per..(i + 1) * per];
                    if let Some(v) = row.iter().find(|&&v| v < 0 || v > i64::from(u32::MAX)) {
                        return Err(wrap(ActionError {
                            agent: agent.name(),
                            expected: e.action_space(agent).to_string(),
                            detail: format!("{v} is out of range"),
                        }));
                    }
                    for (b, &v) in buf.iter_mut().zip(row) {
                        *b = v as u32;
                    }
                    e.check_interface(&buf).map_err(wrap)?;
                }
                Agent::User => e.check_user(user[i]).map_err(wrap)?,
                Agent::UserMotor => e.check_motor(&motor[3 * i..3 * i + 3]).map_err(wrap)?,
            }
        }
        Ok(())
    }

    /// One turn of every environment: the acting agent's ([`VecEnv::turn`]) actions are read,
    /// the others' slices may be empty. Rewards are non-zero only on the turn that ends a
    /// cycle (the user's, or the motor level's when learned). On error nothing changes.
    pub fn step(
        &mut self,
        interface: &[i64],
        user: &[i64],
        motor: &[f32],
        out: &mut BatchOut<'_>,
    ) -> Result<(), BatchError> {
        self.step_with_final(interface, user, motor, out, None)
    }

    /// [`VecEnv::step`], and with `final_obs = Some((agent, buf))` (`buf`: `n ×
    /// obs_dim(agent)`) the row of every environment whose episode this step ended gets
    /// `agent`'s observation of the final state, taken before the environment resets (what
    /// single-environment APIs call the terminal observation); other rows are not written.
    pub fn step_with_final(
        &mut self,
        interface: &[i64],
        user: &[i64],
        motor: &[f32],
        out: &mut BatchOut<'_>,
        mut final_obs: Option<(Agent, &mut [f32])>,
    ) -> Result<(), BatchError> {
        let next = self.next_turn();
        let out_err = |detail: String| BatchError {
            env: 0,
            error: ActionError {
                agent: self.turn.name(),
                expected: String::new(),
                detail,
            },
        };
        self.check_out(out, next).map_err(|e| out_err(e.0))?;
        if let Some((agent, buf)) = &final_obs {
            let d = self.dims[agent.index()];
            if d == 0 || buf.len() != self.envs.len() * d {
                return Err(out_err(format!(
                    "final observations: need a buffer of num_envs × {d} for agent {}, got {}",
                    agent.name(),
                    buf.len()
                )));
            }
        }
        self.check_actions(interface, user, motor)?;
        let turn = self.turn;
        let l = self.iface_len;
        for i in 0..self.envs.len() {
            let env = &mut self.envs[i];
            // Every action was validated by check_actions, and all envs are in `turn`'s phase.
            match turn {
                Agent::Interface => {
                    for (b, &v) in self.buf.iter_mut().zip(&interface[i * l..(i + 1) * l]) {
                        *b = v as u32;
                    }
                    env.apply_interface_checked(&self.buf);
                }
                Agent::User => env.apply_user_checked(user[i] as usize),
                Agent::UserMotor => {
                    if let Err(error) = env.step_motor(&motor[3 * i..3 * i + 3]) {
                        return Err(BatchError { env: i, error });
                    }
                }
            }
            let cycle_done = matches!(env.phase(), Phase::Interface | Phase::Done);
            let (ri, ru, rm) = if cycle_done {
                (
                    env.reward(Agent::Interface),
                    env.reward(Agent::User),
                    env.reward(Agent::UserMotor),
                )
            } else {
                (0.0, 0.0, 0.0)
            };
            out.reward_interface[i] = ri as f32;
            out.reward_user[i] = ru as f32;
            if self.learned {
                out.reward_motor[i] = rm as f32;
            }
            let (term, trunc) = (env.terminated(), env.truncated());
            out.terminated[i] = term;
            out.truncated[i] = trunc;
            if term || trunc {
                if let Some((agent, buf)) = final_obs.as_mut() {
                    let d = self.dims[agent.index()];
                    env.write_obs(*agent, &mut buf[i * d..(i + 1) * d]);
                }
                let info = env.info();
                env.reset(None, None);
                self.write_row(i, next, out);
                out.n_actions[i] = info.n_actions;
                out.task_time[i] = info.task_time as f32;
                out.success[i] = info.success;
            } else {
                self.write_row(i, next, out);
            }
        }
        self.turn = next;
        Ok(())
    }

    /// The reference policies' actions for every environment, from its current state:
    /// `interface` (`n × L`) = `policy`'s action ([`InterfacePolicy::Static`] →
    /// [`Env::static_interface_action`], [`InterfacePolicy::Oracle`] →
    /// [`Env::oracle_interface_action`], [`InterfacePolicy::Random`] → uniform per entry from
    /// this `VecEnv`'s own sampler, as [`VecEnv::sample_actions`]), `user` (`n`) =
    /// [`Env::scripted_user_action`], `motor` (`n × 3`, empty without the learned motor level)
    /// = [`Env::scripted_motor_action`].
    ///
    /// Only the acting agent's ([`VecEnv::turn`]) array is meaningful: the scripted user reads
    /// the UI as it is now (before the interface's action of this cycle), and the scripted
    /// motor aims at the target of the current cycle. Calling this once per turn and passing
    /// the result to [`VecEnv::step`] plays, in every environment, the episode
    /// [`crate::policies::run_episode`] plays (for `Random` with other draws). Wrong buffer lengths → [`ConfigError`], nothing written.
    pub fn reference_actions(
        &mut self,
        policy: InterfacePolicy,
        interface: &mut [i64],
        user: &mut [i64],
        motor: &mut [f32],
    ) -> Result<(), ConfigError> {
        let n = self.envs.len();
        let l = self.iface_len;
        let m = if self.learned { 3 * n } else { 0 };
        if interface.len() != n * l || user.len() != n || motor.len() != m {
            return Err(ConfigError(format!(
                "reference_actions needs buffers of num_envs × {l}, num_envs and {} values \
                 (num_envs = {n}), got {}, {} and {}",
                if self.learned { "num_envs × 3" } else { "0" },
                interface.len(),
                user.len(),
                motor.len()
            )));
        }
        for (i, env) in self.envs.iter_mut().enumerate() {
            policy.act(env, &mut self.sampler, &mut self.buf);
            for (o, &b) in interface[i * l..(i + 1) * l].iter_mut().zip(&self.buf) {
                *o = i64::from(b);
            }
            user[i] = env.scripted_user_action() as i64;
            if self.learned {
                motor[3 * i..3 * i + 3].copy_from_slice(&env.scripted_motor_action());
            }
        }
        Ok(())
    }

    /// Uniformly random valid actions for every agent and environment.
    pub fn sample_actions(&mut self, interface: &mut [i64], user: &mut [i64], motor: &mut [f32]) {
        let nvec = self.envs[0].task().interface_nvec();
        let n_slots = self.envs[0].task().n_slots();
        for row in interface.chunks_mut(self.iface_len.max(1)) {
            for (a, &k) in row.iter_mut().zip(nvec) {
                *a = self.sampler.below(k as usize) as i64;
            }
        }
        for u in user.iter_mut() {
            *u = self.sampler.below(n_slots) as i64;
        }
        for m in motor.iter_mut() {
            *m = self.sampler.uniform() as f32;
        }
    }
}
