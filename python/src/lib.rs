//! `marlui._native`: the pyo3 layer over `marlui-env`.
//!
//! * [`PyEnv`] (`marlui._native.Env`): one environment, turn by turn or one parallel step per
//!   call; the PettingZoo and Gymnasium classes in `python/marlui/` wrap it.
//! * [`PyVecEnv`] (`marlui._native.VecEnv`): many environments per call, numpy in and out,
//!   with the GIL released while stepping.
//!
//! Every bad argument becomes a `ValueError` that names the agent and the expected space;
//! no Rust panic reaches Python (library code denies unwrap/expect/panic).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

use marlui_env::config::{self, Value};
use marlui_env::vec_env::BatchError;
use marlui_env::{
    ActionError, Agent, BatchOut, ConfigError, Env, InterfacePolicy, Phase, Space, Task, VecEnv,
};
use numpy::ndarray::Array3;
use numpy::{
    Element, IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods,
    PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArrayDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

fn value_err(e: impl core::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn config_err(e: ConfigError) -> PyErr {
    PyValueError::new_err(e.0)
}

fn batch_err(e: BatchError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Converts the `**config` dict into key/value pairs.
fn params(config: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(String, Value)>> {
    let mut out = Vec::new();
    let Some(d) = config else {
        return Ok(out);
    };
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| PyValueError::new_err("config keys must be strings"))?;
        let val = if v.is_none() {
            Value::None
        } else if v.is_instance_of::<PyBool>() {
            Value::Bool(v.extract()?)
        } else if v.is_instance_of::<PyInt>() {
            Value::Int(v.extract().map_err(|_| {
                PyValueError::new_err(format!("config {key}: integer out of range"))
            })?)
        } else if v.is_instance_of::<PyFloat>() {
            Value::Float(v.extract()?)
        } else if v.is_instance_of::<PyString>() {
            Value::Str(v.extract()?)
        } else if let Ok(i) = v.extract::<i64>() {
            Value::Int(i)
        } else if let Ok(f) = v.extract::<f64>() {
            Value::Float(f)
        } else {
            return Err(PyValueError::new_err(format!(
                "config {key}: unsupported value {}",
                v.repr().map(|r| r.to_string()).unwrap_or_default()
            )));
        };
        out.push((key, val));
    }
    Ok(out)
}

fn parse_seed(seed: Option<&Bound<'_, PyAny>>) -> PyResult<Option<u64>> {
    match seed {
        None => Ok(None),
        Some(s) if s.is_none() => Ok(None),
        Some(s) if s.is_instance_of::<PyBool>() => Err(PyValueError::new_err(
            "seed must be None or an integer in [0, 2**64)",
        )),
        Some(s) => s
            .extract::<u64>()
            .map(Some)
            .map_err(|_| PyValueError::new_err("seed must be None or an integer in [0, 2**64)")),
    }
}

fn parse_count(what: &str, v: Option<&Bound<'_, PyAny>>) -> PyResult<Option<usize>> {
    match v {
        None => Ok(None),
        Some(v) if v.is_none() => Ok(None),
        Some(v) if v.is_instance_of::<PyBool>() => Err(PyValueError::new_err(format!(
            "{what} must be None or a non-negative integer, got a bool"
        ))),
        Some(v) => v.extract::<usize>().map(Some).map_err(|_| {
            PyValueError::new_err(format!(
                "{what} must be None or a non-negative integer, got {}",
                v.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        }),
    }
}

fn parse_mean(mean: Option<&Bound<'_, PyAny>>) -> PyResult<Option<f64>> {
    match mean {
        None => Ok(None),
        Some(m) if m.is_none() => Ok(None),
        Some(m) => match m.extract::<f64>() {
            Ok(x) if x.is_finite() && !m.is_instance_of::<PyBool>() => Ok(Some(x)),
            _ => Err(PyValueError::new_err(format!(
                "the curriculum mean must be None or a finite number, got {}",
                m.repr().map(|r| r.to_string()).unwrap_or_default()
            ))),
        },
    }
}

fn agent_of(env: &Env, name: &str) -> PyResult<Agent> {
    env.agents()
        .iter()
        .copied()
        .find(|a| a.name() == name)
        .ok_or_else(|| {
            let names: Vec<&str> = env.agents().iter().map(|a| a.name()).collect();
            PyValueError::new_err(format!("unknown agent {name:?}; agents are {names:?}"))
        })
}

fn space_spec<'py>(py: Python<'py>, s: &Space) -> PyResult<Bound<'py, PyTuple>> {
    match s {
        Space::Discrete(n) => PyTuple::new(
            py,
            [
                ("discrete").into_pyobject(py)?.into_any(),
                n.into_pyobject(py)?.into_any(),
            ],
        ),
        Space::MultiDiscrete(v) => PyTuple::new(
            py,
            [
                "multi_discrete".into_pyobject(py)?.into_any(),
                PyList::new(py, v)?.into_any(),
            ],
        ),
        Space::Box { low, high, len } => PyTuple::new(
            py,
            [
                "box".into_pyobject(py)?.into_any(),
                low.into_pyobject(py)?.into_any(),
                high.into_pyobject(py)?.into_any(),
                len.into_pyobject(py)?.into_any(),
            ],
        ),
    }
}

fn bad_action(env: &Env, agent: Agent, got: &Bound<'_, PyAny>, why: &str) -> PyErr {
    let repr = got
        .repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "<unprintable>".into());
    let ty = got
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_default();
    value_err(ActionError {
        agent: agent.name(),
        expected: env.action_space(agent).to_string(),
        detail: format!("got {repr} of type {ty} ({why})"),
    })
}

fn discrete_action(env: &Env, agent: Agent, a: &Bound<'_, PyAny>) -> PyResult<i64> {
    if a.is_instance_of::<PyBool>() {
        return Err(bad_action(env, agent, a, "a bool is not an action"));
    }
    a.extract::<i64>()
        .map_err(|_| bad_action(env, agent, a, "need an integer"))
}

fn multi_discrete_action(env: &Env, agent: Agent, a: &Bound<'_, PyAny>) -> PyResult<Vec<u32>> {
    let mut v = Vec::new();
    multi_discrete_into(env, agent, a, &mut v)?;
    Ok(v)
}

/// Extracts a `MultiDiscrete` action into `out` (cleared first; no allocation once `out` has
/// grown to the action's length).
fn multi_discrete_into(
    env: &Env,
    agent: Agent,
    a: &Bound<'_, PyAny>,
    out: &mut Vec<u32>,
) -> PyResult<()> {
    out.clear();
    // Fast path: a 1-D int64 numpy array (what `MultiDiscrete.sample()` returns).
    if let Ok(arr) = a.cast::<PyArray1<i64>>() {
        for i in 0..arr.len() {
            let v = arr
                .get_owned(i)
                .and_then(|v| u32::try_from(v).ok())
                .ok_or_else(|| bad_action(env, agent, a, "negative or too large"))?;
            out.push(v);
        }
        return Ok(());
    }
    if a.is_instance_of::<PyString>() {
        return Err(bad_action(env, agent, a, "need a sequence of integers"));
    }
    let v: Vec<Bound<'_, PyAny>> = a
        .extract()
        .map_err(|_| bad_action(env, agent, a, "need a 1-D sequence of integers"))?;
    for x in &v {
        if x.is_instance_of::<PyBool>() {
            return Err(bad_action(env, agent, a, "bools are not actions"));
        }
        let i: i64 = x
            .extract()
            .map_err(|_| bad_action(env, agent, a, "need a 1-D sequence of integers"))?;
        let u = u32::try_from(i).map_err(|_| bad_action(env, agent, a, "negative or too large"))?;
        out.push(u);
    }
    Ok(())
}

fn box_action(env: &Env, agent: Agent, a: &Bound<'_, PyAny>) -> PyResult<Vec<f32>> {
    if a.is_instance_of::<PyString>() {
        return Err(bad_action(env, agent, a, "need a sequence of floats"));
    }
    let v: Vec<f64> = a
        .extract()
        .map_err(|_| bad_action(env, agent, a, "need a 1-D sequence of floats"))?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(bad_action(env, agent, a, "values must be finite"));
    }
    Ok(v.into_iter().map(|x| x as f32).collect())
}

fn info_dict<'py>(py: Python<'py>, env: &Env) -> PyResult<Bound<'py, PyDict>> {
    let i = env.info();
    let d = PyDict::new(py);
    d.set_item(intern!(py, "n_actions"), i.n_actions)?;
    d.set_item(intern!(py, "task_time"), i.task_time)?;
    d.set_item(intern!(py, "success"), i.success)?;
    d.set_item(intern!(py, "goal_error"), i.goal_error)?;
    d.set_item(intern!(py, "hit"), i.hit)?;
    d.set_item(intern!(py, "initial_differences"), i.initial_differences)?;
    Ok(d)
}

fn agent_key<'py>(py: Python<'py>, a: Agent) -> &'py Bound<'py, PyString> {
    match a {
        Agent::Interface => intern!(py, "interface"),
        Agent::User => intern!(py, "user"),
        Agent::UserMotor => intern!(py, "user_motor"),
    }
}

fn obs_array<'py>(py: Python<'py>, env: &Env, agent: Agent) -> Bound<'py, PyArray1<f32>> {
    let mut v = vec![0f32; env.obs_dim(agent)];
    env.write_obs(agent, &mut v);
    PyArray1::from_vec(py, v)
}

fn obs_array_with<'py>(
    py: Python<'py>,
    env: &Env,
    agent: Agent,
    scratch: &mut Vec<f32>,
) -> Bound<'py, PyArray1<f32>> {
    scratch.resize(env.obs_dim(agent), 0.0);
    env.write_obs(agent, scratch);
    PyArray1::from_slice(py, scratch)
}

/// One MARLUI environment.
#[pyclass(module = "marlui._native", name = "Env")]
pub struct PyEnv {
    env: Env,
    scratch: Vec<f32>,
    /// The Python env's `agents` list, emptied by `parallel_step` when the episode ends.
    agents_list: Option<Py<PyList>>,
    /// Reused buffer for the interface action.
    action_buf: Vec<u32>,
}

#[pymethods]
impl PyEnv {
    /// `Env(task, config=None)`; `config` is the `**config` dict.
    #[new]
    #[pyo3(signature = (task, config = None))]
    fn new(task: &str, config: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let (t, c) = config::build(task, &params(config)?).map_err(config_err)?;
        Ok(Self {
            env: Env::new(t, c).map_err(config_err)?,
            scratch: Vec::new(),
            agents_list: None,
            action_buf: Vec::new(),
        })
    }

    /// Task name.
    #[getter]
    fn task(&self) -> &'static str {
        self.env.task().name()
    }

    /// Agent names in turn order.
    #[getter]
    fn agents(&self) -> Vec<&'static str> {
        self.env.agents().iter().map(|a| a.name()).collect()
    }

    /// Episode limit in user actions.
    #[getter]
    fn max_steps(&self) -> usize {
        self.env.max_steps()
    }

    /// Number of slots (user actions).
    #[getter]
    fn n_slots(&self) -> usize {
        self.env.task().n_slots()
    }

    /// Number of clickable elements (items and controls).
    #[getter]
    fn n_elements(&self) -> usize {
        self.env.task().n_elements()
    }

    /// Number of attributes (`n_attr` of `E_gd`).
    #[getter]
    fn n_attributes(&self) -> usize {
        self.env.task().n_attributes()
    }

    /// The element each slot shows now (`None`: the slot is empty); what a UI draws.
    fn slot_elements(&self) -> Vec<Option<usize>> {
        let t = self.env.task();
        (0..t.n_slots()).map(|s| t.slot_element(s)).collect()
    }

    /// Human-readable name of an element, e.g. `"shoes:red"` or `"Next"`.
    fn element_label(&self, element: usize) -> PyResult<String> {
        let t = self.env.task();
        if element >= t.n_elements() {
            return Err(PyValueError::new_err(format!(
                "element {element} is out of range; the task has {} elements",
                t.n_elements()
            )));
        }
        Ok(t.element_label(element))
    }

    /// The input `x` and the goal `g` encodings (one-hot per attribute for the attribute
    /// tasks), as `(x, g)` float32 arrays.
    #[allow(clippy::type_complexity)]
    fn input_goal<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>) {
        let t = self.env.task();
        let mut x = vec![0f32; t.input_dim()];
        let mut g = vec![0f32; t.input_dim()];
        t.write_input(&mut x);
        t.write_goal(&mut g);
        (PyArray1::from_vec(py, x), PyArray1::from_vec(py, g))
    }

    /// `("discrete", n)`, `("multi_discrete", nvec)` or `("box", low, high, len)`.
    fn action_space_spec<'py>(
        &self,
        py: Python<'py>,
        agent: &str,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let a = agent_of(&self.env, agent)?;
        space_spec(py, &self.env.action_space(a))
    }

    /// Observation length of `agent` (a `Box(0, 1)` of float32).
    fn obs_dim(&self, agent: &str) -> PyResult<usize> {
        Ok(self.env.obs_dim(agent_of(&self.env, agent)?))
    }

    /// Starts an episode; `iad` forces the number of initial attribute differences.
    #[pyo3(signature = (seed = None, iad = None))]
    fn reset(
        &mut self,
        seed: Option<&Bound<'_, PyAny>>,
        iad: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let s = parse_seed(seed)?;
        let k = parse_count("iad", iad)?;
        self.env.reset(s, k);
        Ok(())
    }

    /// Sets (or with `None` clears) the curriculum mean of initial attribute differences.
    #[pyo3(signature = (mean))]
    fn set_curriculum_mean(&mut self, mean: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        self.env.set_curriculum_mean(parse_mean(mean)?);
        Ok(())
    }

    /// Whose turn it is: `"interface"`, `"user"`, `"user_motor"` or `None` when done.
    #[getter]
    fn phase(&self) -> Option<&'static str> {
        phase_agent(self.env.phase()).map(Agent::name)
    }

    /// The agent's current observation.
    fn observe<'py>(&self, py: Python<'py>, agent: &str) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(obs_array(py, &self.env, agent_of(&self.env, agent)?))
    }

    /// Every agent's observation.
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for &a in self.env.agents() {
            d.set_item(a.name(), obs_array(py, &self.env, a))?;
        }
        Ok(d)
    }

    /// Episode metrics: `n_actions`, `task_time`, `success`, `goal_error`, `hit`,
    /// `initial_differences`.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        info_dict(py, &self.env)
    }

    /// The agent's reward from the last motor step.
    fn reward(&self, agent: &str) -> PyResult<f64> {
        Ok(self.env.reward(agent_of(&self.env, agent)?))
    }

    /// The episode ended in success.
    #[getter]
    fn terminated(&self) -> bool {
        self.env.terminated()
    }

    /// The episode hit the time limit.
    #[getter]
    fn truncated(&self) -> bool {
        self.env.truncated()
    }

    /// Acts for the agent whose turn it is (`agent` must be that agent).
    fn act(&mut self, agent: &str, action: &Bound<'_, PyAny>) -> PyResult<()> {
        let a = agent_of(&self.env, agent)?;
        match a {
            Agent::Interface => {
                let v = multi_discrete_action(&self.env, a, action)?;
                self.env.step_interface(&v).map_err(value_err)
            }
            Agent::User => {
                let v = discrete_action(&self.env, a, action)?;
                self.env.step_user(v).map_err(value_err)
            }
            Agent::UserMotor => {
                let v = box_action(&self.env, a, action)?;
                self.env.step_motor(&v).map_err(value_err)
            }
        }
    }

    /// One parallel step = one turn, in the thesis's order: interface, then user (then
    /// user_motor with the learned level). Every live agent's action must be in the dict and
    /// valid; only the acting agent's (the `phase`) is applied. Rewards come on the turn that
    /// ends a cycle. The info dict (one object shared by all agents) holds the thesis's
    /// metrics `n_actions`, `task_time`, `success` and `turn`, the agent whose action the next
    /// step applies; `info()` has the rest.
    /// Returns `(observations, rewards, terminations, truncations, infos)`.
    #[allow(clippy::type_complexity)]
    fn parallel_step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyDict>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
    )> {
        let get = |a: Agent| -> PyResult<Bound<'py, PyAny>> {
            actions.get_item(agent_key(py, a))?.ok_or_else(|| {
                value_err(ActionError {
                    agent: a.name(),
                    expected: self.env.action_space(a).to_string(),
                    detail: "missing from the actions dict".into(),
                })
            })
        };
        if self.env.phase() == Phase::Done {
            return Err(PyValueError::new_err(
                "the episode has ended; call reset() before step()",
            ));
        }
        multi_discrete_into(
            &self.env,
            Agent::Interface,
            &get(Agent::Interface)?,
            &mut self.action_buf,
        )?;
        let iface = &self.action_buf;
        let user = discrete_action(&self.env, Agent::User, &get(Agent::User)?)?;
        let motor = if self.env.config().user.learned_motor.is_some() {
            Some(box_action(
                &self.env,
                Agent::UserMotor,
                &get(Agent::UserMotor)?,
            )?)
        } else {
            None
        };
        self.env.check_interface(iface).map_err(value_err)?;
        self.env.check_user(user).map_err(value_err)?;
        if let Some(m) = &motor {
            self.env.check_motor(m).map_err(value_err)?;
        }
        match (self.env.phase(), &motor) {
            (Phase::Interface, _) => self.env.step_interface(iface),
            (Phase::User, _) => self.env.step_user(user),
            (Phase::Motor, Some(m)) => self.env.step_motor(m),
            _ => Ok(()),
        }
        .map_err(value_err)?;
        let cycle_done = matches!(self.env.phase(), Phase::Interface | Phase::Done);
        if self.env.phase() == Phase::Done
            && let Some(l) = &self.agents_list
        {
            let l = l.bind(py);
            l.del_slice(0, l.len())?;
        }
        self.result_dicts(py, cycle_done)
    }

    /// Registers the list `parallel_step` empties when the episode ends (the PettingZoo
    /// `agents` attribute), so that the Python `step` can be this method itself.
    fn bind_agents(&mut self, agents: Bound<'_, PyList>) {
        self.agents_list = Some(agents.unbind());
    }

    /// Text rendering.
    fn render_text(&self) -> String {
        self.env.render_text()
    }

    /// RGB rendering, `size × size × 3` uint8.
    #[pyo3(signature = (size = None))]
    fn render_rgb<'py>(
        &self,
        py: Python<'py>,
        size: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let size = parse_count("render size", size)?.unwrap_or(256);
        if !(8..=4096).contains(&size) {
            return Err(PyValueError::new_err("render size must be in [8, 4096]"));
        }
        let v = self.env.render_rgb(size);
        let a = Array3::from_shape_vec((size, size, 3), v).map_err(value_err)?;
        Ok(a.into_pyarray(py))
    }

    /// The static interface's action now.
    fn static_interface<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self
            .env
            .static_interface_action()
            .iter()
            .map(|&x| i64::from(x))
            .collect();
        v.into_pyarray(py)
    }

    /// The goal-oracle interface's action now.
    fn oracle_interface<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self
            .env
            .oracle_interface_action()
            .iter()
            .map(|&x| i64::from(x))
            .collect();
        v.into_pyarray(py)
    }

    /// Whether the current goal is in the training set of the goal split (`goal_fraction`,
    /// `goal_split_seed`); `None` for tasks without goal splits.
    fn goal_in_training_set(&self) -> Option<bool> {
        self.env.goal_in_training_set()
    }

    /// The scripted user's target slot for the UI it sees now.
    fn scripted_user(&self) -> usize {
        self.env.scripted_user_action()
    }

    /// The scripted motor action (aim at the target's centre with the model's σ).
    fn scripted_motor<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.env.scripted_motor_action().to_vec().into_pyarray(py)
    }
}

impl PyEnv {
    fn step_info<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let i = self.env.info();
        d.set_item(intern!(py, "n_actions"), i.n_actions)?;
        d.set_item(intern!(py, "task_time"), i.task_time)?;
        d.set_item(intern!(py, "success"), i.success)?;
        let next = phase_agent(self.env.phase()).map(|a| agent_key(py, a));
        d.set_item(intern!(py, "turn"), next)?;
        Ok(d)
    }

    #[allow(clippy::type_complexity)]
    fn result_dicts<'py>(
        &mut self,
        py: Python<'py>,
        cycle_done: bool,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
    )> {
        let (obs, rew, term, trunc, infos) = (
            PyDict::new(py),
            PyDict::new(py),
            PyDict::new(py),
            PyDict::new(py),
            PyDict::new(py),
        );
        // One info dict shared by every agent (the metrics are the episode's, not an agent's).
        let info = self.step_info(py)?;
        let (term_v, trunc_v) = (self.env.terminated(), self.env.truncated());
        // The interface's reward is the user's (thesis Eq. ri): one float object for both.
        let shared = PyFloat::new(
            py,
            if cycle_done {
                self.env.reward(Agent::User)
            } else {
                0.0
            },
        );
        for &a in self.env.agents() {
            let n = agent_key(py, a);
            obs.set_item(n, obs_array_with(py, &self.env, a, &mut self.scratch))?;
            if a == Agent::UserMotor && cycle_done {
                rew.set_item(n, self.env.reward(a))?;
            } else if a == Agent::UserMotor || self.env.reward(a) == self.env.reward(Agent::User) {
                rew.set_item(n, &shared)?;
            } else {
                rew.set_item(n, if cycle_done { self.env.reward(a) } else { 0.0 })?;
            }
            term.set_item(n, term_v)?;
            trunc.set_item(n, trunc_v)?;
            infos.set_item(n, &info)?;
        }
        Ok((obs, rew, term, trunc, infos))
    }
}

fn phase_agent(p: Phase) -> Option<Agent> {
    match p {
        Phase::Interface => Some(Agent::Interface),
        Phase::User => Some(Agent::User),
        Phase::Motor => Some(Agent::UserMotor),
        Phase::Done => None,
    }
}

/// `{"interface": (n, l) int64, "user": (n,) int64[, "user_motor": (n, 3) float32]}` from
/// flat buffers (`user_motor` only when `motor` is not empty).
fn actions_dict(
    py: Python<'_>,
    (n, l): (usize, usize),
    interface: Vec<i64>,
    user: Vec<i64>,
    motor: Vec<f32>,
) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let ia = numpy::ndarray::Array2::from_shape_vec((n, l), interface).map_err(value_err)?;
    d.set_item("interface", ia.into_pyarray(py))?;
    d.set_item("user", user.into_pyarray(py))?;
    if !motor.is_empty() {
        let ma = numpy::ndarray::Array2::from_shape_vec((n, 3), motor).map_err(value_err)?;
        d.set_item("user_motor", ma.into_pyarray(py))?;
    }
    Ok(d)
}

/// A caller-owned output buffer, checked: a writeable C-contiguous numpy array of `T`
/// (`dtype` names it) and shape `shape`. Wrong type or dtype → `TypeError`, wrong shape,
/// layout, a read-only array or one that aliases another buffer of the call → `ValueError`;
/// each names the buffer and what it must be.
fn out_buffer<'py, T: Element>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    shape: &[usize],
    dtype: &str,
) -> PyResult<PyReadwriteArrayDyn<'py, T>> {
    let want = || format!("a writeable C-contiguous {dtype} numpy array of shape {shape:?}");
    let Ok(untyped) = obj.cast::<PyUntypedArray>() else {
        let ty = obj
            .get_type()
            .name()
            .map_or_else(|_| "?".to_string(), |n| n.to_string());
        return Err(PyTypeError::new_err(format!(
            "buffer '{name}': got {ty}, need {}",
            want()
        )));
    };
    let Ok(arr) = obj.cast::<PyArrayDyn<T>>() else {
        return Err(PyTypeError::new_err(format!(
            "buffer '{name}': dtype {}, need {}",
            untyped.dtype(),
            want()
        )));
    };
    if arr.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "buffer '{name}': shape {:?}, need {}",
            arr.shape(),
            want()
        )));
    }
    if !arr.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "buffer '{name}': not C-contiguous, need {}",
            want()
        )));
    }
    arr.try_readwrite().map_err(|e| {
        PyValueError::new_err(format!(
            "buffer '{name}': {}, need {} not shared with another buffer of the call",
            match e {
                numpy::BorrowError::NotWriteable => "read-only",
                _ => "aliases another buffer",
            },
            want()
        ))
    })
}

/// The slice of a checked (C-contiguous) buffer.
fn slice_of<'a, T: Element>(a: &'a mut PyReadwriteArrayDyn<'_, T>) -> PyResult<&'a mut [T]> {
    a.as_slice_mut().map_err(value_err)
}

/// Many environments stepped in one call.
#[pyclass(module = "marlui._native", name = "VecEnv")]
pub struct PyVecEnv {
    venv: VecEnv,
}

struct Outs<'py> {
    obs_agent: Agent,
    obs: Bound<'py, PyArray2<f32>>,
    ri: Bound<'py, PyArray1<f32>>,
    ru: Bound<'py, PyArray1<f32>>,
    rm: Bound<'py, PyArray1<f32>>,
    te: Bound<'py, PyArray1<bool>>,
    tr: Bound<'py, PyArray1<bool>>,
    na: Bound<'py, PyArray1<u32>>,
    tt: Bound<'py, PyArray1<f32>>,
    su: Bound<'py, PyArray1<bool>>,
}

impl<'py> Outs<'py> {
    /// Fresh (zeroed) output arrays for a call that writes `obs_agent`'s observations.
    fn new(py: Python<'py>, v: &VecEnv, obs_agent: Agent) -> Self {
        let n = v.len();
        let d = v.obs_dims()[obs_agent.index()];
        let m = if v.learned_motor() { n } else { 0 };
        Self {
            obs_agent,
            obs: PyArray2::zeros(py, [n, d], false),
            ri: PyArray1::zeros(py, n, false),
            ru: PyArray1::zeros(py, n, false),
            rm: PyArray1::zeros(py, m, false),
            te: PyArray1::zeros(py, n, false),
            tr: PyArray1::zeros(py, n, false),
            na: PyArray1::zeros(py, n, false),
            tt: PyArray1::zeros(py, n, false),
            su: PyArray1::zeros(py, n, false),
        }
    }

    /// Runs `f` on the buffers with the GIL released.
    fn with<R: Send>(
        &self,
        py: Python<'py>,
        f: impl FnOnce(&mut BatchOut<'_>) -> R + Send,
    ) -> PyResult<R> {
        let mut obs = self.obs.readwrite();
        let (mut ri, mut ru, mut rm) = (
            self.ri.readwrite(),
            self.ru.readwrite(),
            self.rm.readwrite(),
        );
        let (mut te, mut tr, mut na) = (
            self.te.readwrite(),
            self.tr.readwrite(),
            self.na.readwrite(),
        );
        let (mut tt, mut su) = (self.tt.readwrite(), self.su.readwrite());
        let mut out = BatchOut {
            obs: obs.as_slice_mut().map_err(value_err)?,
            obs_zeroed: true,
            reward_interface: ri.as_slice_mut().map_err(value_err)?,
            reward_user: ru.as_slice_mut().map_err(value_err)?,
            reward_motor: rm.as_slice_mut().map_err(value_err)?,
            terminated: te.as_slice_mut().map_err(value_err)?,
            truncated: tr.as_slice_mut().map_err(value_err)?,
            n_actions: na.as_slice_mut().map_err(value_err)?,
            task_time: tt.as_slice_mut().map_err(value_err)?,
            success: su.as_slice_mut().map_err(value_err)?,
        };
        Ok(py.detach(move || f(&mut out)))
    }

    fn obs_dict(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item(agent_key(py, self.obs_agent), &self.obs)?;
        Ok(d)
    }

    fn info_dict(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item(intern!(py, "n_actions"), &self.na)?;
        d.set_item(intern!(py, "task_time"), &self.tt)?;
        d.set_item(intern!(py, "success"), &self.su)?;
        Ok(d)
    }
}

impl PyVecEnv {
    /// The acting agent's actions as slices (the others empty), shape-checked.
    fn action_slices<'a>(
        &self,
        interface: &'a Option<PyReadonlyArray2<'_, i64>>,
        user: &'a Option<PyReadonlyArray1<'_, i64>>,
        motor: &'a Option<PyReadonlyArray2<'_, f32>>,
    ) -> PyResult<(&'a [i64], &'a [i64], &'a [f32])> {
        let n = self.venv.len();
        let l = self.venv.interface_len();
        let turn = self.venv.turn();
        let e0 = &self.venv.envs()[0];
        let shape_err = |got: &[usize], want: String| {
            value_err(ActionError {
                agent: turn.name(),
                expected: e0.action_space(turn).to_string(),
                detail: format!("array of shape {got:?}, need {want}"),
            })
        };
        let missing = || {
            value_err(ActionError {
                agent: turn.name(),
                expected: e0.action_space(turn).to_string(),
                detail: "missing: it is this agent's turn".into(),
            })
        };
        let (mut ia, mut ua, mut ma): (&[i64], &[i64], &[f32]) = (&[], &[], &[]);
        match turn {
            Agent::Interface => {
                let a = interface.as_ref().ok_or_else(missing)?;
                if a.shape() != [n, l] {
                    return Err(shape_err(a.shape(), format!("({n}, {l})")));
                }
                ia = a.as_slice().map_err(value_err)?;
            }
            Agent::User => {
                let a = user.as_ref().ok_or_else(missing)?;
                if a.shape() != [n] {
                    return Err(shape_err(a.shape(), format!("({n},)")));
                }
                ua = a.as_slice().map_err(value_err)?;
            }
            Agent::UserMotor => {
                let a = motor.as_ref().ok_or_else(missing)?;
                if a.shape() != [n, 3] {
                    return Err(shape_err(a.shape(), format!("({n}, 3)")));
                }
                ma = a.as_slice().map_err(value_err)?;
            }
        }
        Ok((ia, ua, ma))
    }

    /// Runs `f` with the GIL released on the caller's buffers (checked by [`out_buffer`]):
    /// `obs` for `obs_agent`, and `final_obs` for `final_agent` when given.
    fn with_buffers<R: Send>(
        &mut self,
        py: Python<'_>,
        obs_agent: Agent,
        bufs: &OutArgs<'_, '_>,
        final_obs: Option<(Agent, &Bound<'_, PyAny>)>,
        f: impl FnOnce(&mut VecEnv, &mut BatchOut<'_>, Option<(Agent, &mut [f32])>) -> R + Send,
    ) -> PyResult<R> {
        let n = self.venv.len();
        let m = if self.venv.learned_motor() { n } else { 0 };
        let d = self.venv.obs_dims()[obs_agent.index()];
        let obs_name = format!("obs['{}']", obs_agent.name());
        let mut obs = out_buffer::<f32>(&obs_name, bufs.obs, &[n, d], "float32")?;
        let mut ri = out_buffer::<f32>("rewards['interface']", bufs.ri, &[n], "float32")?;
        let mut ru = out_buffer::<f32>("rewards['user']", bufs.ru, &[n], "float32")?;
        let mut rm = match bufs.rm {
            Some(a) => Some(out_buffer::<f32>(
                "rewards['user_motor']",
                a,
                &[m],
                "float32",
            )?),
            None if m == 0 => None,
            None => {
                return Err(PyValueError::new_err(format!(
                    "buffer 'rewards['user_motor']': missing, need a float32 array of shape \
                     [{m}] (learned_motor is on)"
                )));
            }
        };
        let mut te = out_buffer::<bool>("terminations", bufs.te, &[n], "bool")?;
        let mut tr = out_buffer::<bool>("truncations", bufs.tr, &[n], "bool")?;
        let mut na = out_buffer::<u32>("n_actions", bufs.na, &[n], "uint32")?;
        let mut tt = out_buffer::<f32>("task_time", bufs.tt, &[n], "float32")?;
        let mut su = out_buffer::<bool>("success", bufs.su, &[n], "bool")?;
        let mut fin = match final_obs {
            Some((a, obj)) => {
                let fd = self.venv.obs_dims()[a.index()];
                let name = format!("final_obs['{}']", a.name());
                Some((a, out_buffer::<f32>(&name, obj, &[n, fd], "float32")?))
            }
            None => None,
        };
        let mut empty: [f32; 0] = [];
        let mut out = BatchOut {
            obs: slice_of(&mut obs)?,
            obs_zeroed: false,
            reward_interface: slice_of(&mut ri)?,
            reward_user: slice_of(&mut ru)?,
            reward_motor: match rm.as_mut() {
                Some(a) => slice_of(a)?,
                None => &mut empty,
            },
            terminated: slice_of(&mut te)?,
            truncated: slice_of(&mut tr)?,
            n_actions: slice_of(&mut na)?,
            task_time: slice_of(&mut tt)?,
            success: slice_of(&mut su)?,
        };
        let fin = match fin.as_mut() {
            Some((a, buf)) => Some((*a, slice_of(buf)?)),
            None => None,
        };
        let venv = &mut self.venv;
        Ok(py.detach(move || f(venv, &mut out, fin)))
    }
}

/// The caller's output buffers of one `step_into` / `reset_into` call.
struct OutArgs<'a, 'py> {
    obs: &'a Bound<'py, PyAny>,
    ri: &'a Bound<'py, PyAny>,
    ru: &'a Bound<'py, PyAny>,
    rm: Option<&'a Bound<'py, PyAny>>,
    te: &'a Bound<'py, PyAny>,
    tr: &'a Bound<'py, PyAny>,
    na: &'a Bound<'py, PyAny>,
    tt: &'a Bound<'py, PyAny>,
    su: &'a Bound<'py, PyAny>,
}

#[pymethods]
impl PyVecEnv {
    /// `VecEnv(task, num_envs, config=None)`.
    #[new]
    #[pyo3(signature = (task, num_envs, config = None))]
    fn new(task: &str, num_envs: usize, config: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let (t, c) = config::build(task, &params(config)?).map_err(config_err)?;
        Ok(Self {
            venv: VecEnv::new(t, c, num_envs).map_err(config_err)?,
        })
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.venv.len()
    }

    /// Agent names in turn order.
    #[getter]
    fn agents(&self) -> Vec<&'static str> {
        self.venv.envs()[0]
            .agents()
            .iter()
            .map(|a| a.name())
            .collect()
    }

    /// The agent whose actions the next `step` applies.
    #[getter]
    fn turn(&self) -> &'static str {
        self.venv.turn().name()
    }

    /// Per-environment action space of `agent` (see `Env.action_space_spec`).
    fn action_space_spec<'py>(
        &self,
        py: Python<'py>,
        agent: &str,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let e = &self.venv.envs()[0];
        space_spec(py, &e.action_space(agent_of(e, agent)?))
    }

    /// Per-environment observation length of `agent`.
    fn obs_dim(&self, agent: &str) -> PyResult<usize> {
        let e = &self.venv.envs()[0];
        Ok(e.obs_dim(agent_of(e, agent)?))
    }

    /// Sets (or clears) the curriculum mean of every environment.
    #[pyo3(signature = (mean))]
    fn set_curriculum_mean(&mut self, mean: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        self.venv.set_curriculum_mean(parse_mean(mean)?);
        Ok(())
    }

    /// `agent`'s current observation of every environment, `(n, d)` float32.
    fn observe<'py>(&self, py: Python<'py>, agent: &str) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let e = &self.venv.envs()[0];
        let a = agent_of(e, agent)?;
        let d = e.obs_dim(a);
        let mut v = vec![0f32; self.venv.len() * d];
        self.venv.write_obs(a, &mut v).map_err(config_err)?;
        let arr =
            numpy::ndarray::Array2::from_shape_vec((self.venv.len(), d), v).map_err(value_err)?;
        Ok(arr.into_pyarray(py))
    }

    /// Resets every environment; returns `(observations, infos)`.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let s = parse_seed(seed)?;
        let outs = Outs::new(py, &self.venv, Agent::Interface);
        let venv = &mut self.venv;
        outs.with(py, |o| venv.reset(s, o))?.map_err(config_err)?;
        Ok((outs.obs_dict(py)?, outs.info_dict(py)?))
    }

    /// One turn of every environment: only the acting agent's array ([`VecEnv::turn`]) is
    /// needed and read. `interface`: int64 `(n, L)`, `user`: int64 `(n,)`, `motor`: float32
    /// `(n, 3)`. Returns `(observations, rewards, terminations, truncations, infos)`, the
    /// middle three keyed by every agent, `observations` by the agent whose turn is next.
    #[pyo3(signature = (interface = None, user = None, motor = None))]
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        interface: Option<PyReadonlyArray2<'py, i64>>,
        user: Option<PyReadonlyArray1<'py, i64>>,
        motor: Option<PyReadonlyArray2<'py, f32>>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
        Bound<'py, PyDict>,
    )> {
        let (ia, ua, ma) = self.action_slices(&interface, &user, &motor)?;
        let learned = self.venv.learned_motor();
        let outs = Outs::new(py, &self.venv, self.venv.next_turn());
        let venv = &mut self.venv;
        outs.with(py, |o| venv.step(ia, ua, ma, o))?
            .map_err(batch_err)?;
        let rew = PyDict::new(py);
        rew.set_item("interface", &outs.ri)?;
        rew.set_item("user", &outs.ru)?;
        let term = PyDict::new(py);
        let trunc = PyDict::new(py);
        for a in ["interface", "user"] {
            term.set_item(a, &outs.te)?;
            trunc.set_item(a, &outs.tr)?;
        }
        if learned {
            rew.set_item("user_motor", &outs.rm)?;
            term.set_item("user_motor", &outs.te)?;
            trunc.set_item("user_motor", &outs.tr)?;
        }
        Ok((outs.obs_dict(py)?, rew, term, trunc, outs.info_dict(py)?))
    }

    /// `reset`, writing into the caller's buffers (zero-copy, GIL released): `obs` is the
    /// interface's `(n, d)` float32 array; the others as in `step_into`. Rewards and flags
    /// are set to 0 / false.
    #[pyo3(signature = (obs, rewards_interface, rewards_user, terminations, truncations,
        n_actions, task_time, success, rewards_motor = None, seed = None))]
    #[allow(clippy::too_many_arguments)]
    fn reset_into<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        rewards_interface: &Bound<'py, PyAny>,
        rewards_user: &Bound<'py, PyAny>,
        terminations: &Bound<'py, PyAny>,
        truncations: &Bound<'py, PyAny>,
        n_actions: &Bound<'py, PyAny>,
        task_time: &Bound<'py, PyAny>,
        success: &Bound<'py, PyAny>,
        rewards_motor: Option<&Bound<'py, PyAny>>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<()> {
        let s = parse_seed(seed)?;
        let bufs = OutArgs {
            obs,
            ri: rewards_interface,
            ru: rewards_user,
            rm: rewards_motor,
            te: terminations,
            tr: truncations,
            na: n_actions,
            tt: task_time,
            su: success,
        };
        self.with_buffers(py, Agent::Interface, &bufs, None, |v, o, _| v.reset(s, o))?
            .map_err(config_err)
    }

    /// `step`, writing into the caller's buffers (zero-copy, GIL released) instead of new
    /// arrays: `obs` `(n, d)` float32 for the agent whose turn is next (`next_turn`),
    /// `rewards_*`, `task_time` `(n,)` float32, `terminations`, `truncations`, `success`
    /// `(n,)` bool, `n_actions` `(n,)` uint32, `rewards_motor` only with the learned motor
    /// level. With `final_agent` and `final_obs` (`(n, obs_dim(final_agent))` float32), the
    /// rows of environments whose episode this step ended get `final_agent`'s observation of
    /// the final state (before the reset); other rows are left as they are. A bad buffer is
    /// a `TypeError` (type, dtype) or `ValueError` (shape, layout, read-only, aliasing)
    /// naming it; then nothing has moved.
    #[pyo3(signature = (obs, rewards_interface, rewards_user, terminations, truncations,
        n_actions, task_time, success, rewards_motor = None, interface = None, user = None,
        motor = None, final_agent = None, final_obs = None))]
    #[allow(clippy::too_many_arguments)]
    fn step_into<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        rewards_interface: &Bound<'py, PyAny>,
        rewards_user: &Bound<'py, PyAny>,
        terminations: &Bound<'py, PyAny>,
        truncations: &Bound<'py, PyAny>,
        n_actions: &Bound<'py, PyAny>,
        task_time: &Bound<'py, PyAny>,
        success: &Bound<'py, PyAny>,
        rewards_motor: Option<&Bound<'py, PyAny>>,
        interface: Option<PyReadonlyArray2<'py, i64>>,
        user: Option<PyReadonlyArray1<'py, i64>>,
        motor: Option<PyReadonlyArray2<'py, f32>>,
        final_agent: Option<&str>,
        final_obs: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<()> {
        let fin = match (final_agent, final_obs) {
            (Some(a), Some(buf)) => Some((agent_of(&self.venv.envs()[0], a)?, buf)),
            (None, None) => None,
            _ => {
                return Err(PyValueError::new_err(
                    "final_agent and final_obs go together: give both or neither",
                ));
            }
        };
        let (ia, ua, ma) = self.action_slices(&interface, &user, &motor)?;
        let bufs = OutArgs {
            obs,
            ri: rewards_interface,
            ru: rewards_user,
            rm: rewards_motor,
            te: terminations,
            tr: truncations,
            na: n_actions,
            tt: task_time,
            su: success,
        };
        let next = self.venv.next_turn();
        self.with_buffers(py, next, &bufs, fin, |v, o, f| {
            v.step_with_final(ia, ua, ma, o, f)
        })?
        .map_err(batch_err)
    }

    /// The agent whose observations the next `step` writes.
    #[getter]
    fn next_turn(&self) -> &'static str {
        self.venv.next_turn().name()
    }

    /// The reference policies' actions for every environment from its current state:
    /// `"interface"` `(n, L)` int64 from `interface` (`"static"`, `"random"` — drawn from the
    /// vector env's own generator — or `"oracle"`), `"user"` `(n,)` int64 the scripted user,
    /// and with the learned motor level `"user_motor"` `(n, 3)` float32 the scripted motor.
    /// Only the acting agent's (`turn`) array is meaningful: the scripted user reads the UI
    /// as it is now. An unknown policy name is a `ValueError` naming the choices.
    #[pyo3(signature = (interface = "static"))]
    fn reference_actions<'py>(
        &mut self,
        py: Python<'py>,
        interface: &str,
    ) -> PyResult<Bound<'py, PyDict>> {
        let policy = InterfacePolicy::from_name(interface).map_err(PyValueError::new_err)?;
        let (n, l) = (self.venv.len(), self.venv.interface_len());
        let (mut ia, mut ua, mut ma) = action_buffers(&self.venv);
        let venv = &mut self.venv;
        py.detach(|| venv.reference_actions(policy, &mut ia, &mut ua, &mut ma))
            .map_err(config_err)?;
        actions_dict(py, (n, l), ia, ua, ma)
    }

    /// Valid uniformly random actions for every agent and environment (from the vector env's
    /// own seeded generator).
    fn sample_actions<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (n, l) = (self.venv.len(), self.venv.interface_len());
        let (mut ia, mut ua, mut ma) = action_buffers(&self.venv);
        self.venv.sample_actions(&mut ia, &mut ua, &mut ma);
        actions_dict(py, (n, l), ia, ua, ma)
    }
}

/// Zeroed action buffers for every agent of `venv`: interface `(n·L)`, user `(n)`, and the
/// motor level's `(3n)` when it is learned (empty otherwise).
fn action_buffers(venv: &VecEnv) -> (Vec<i64>, Vec<i64>, Vec<f32>) {
    let n = venv.len();
    let motor = if venv.learned_motor() { 3 * n } else { 0 };
    (
        vec![0; n * venv.interface_len()],
        vec![0; n],
        vec![0.0; motor],
    )
}

/// The task names.
#[pyfunction]
fn tasks() -> Vec<&'static str> {
    config::TASKS.to_vec()
}

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnv>()?;
    m.add_class::<PyVecEnv>()?;
    m.add_function(wrap_pyfunction!(tasks, m)?)?;
    Ok(())
}
