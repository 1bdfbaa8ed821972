"""Episodes a person plays: one :class:`Session` per browser tab, the interface policies, and
the interaction log (JSON Lines, one record per click and per episode).

A person's click on an item is the user's high-level action (the slot); the motor level is the
person's own hand, so the environment runs with ``endpoint_noise=False`` and the click lands in
the slot clicked. The interface agent acts after every click, in the environment's turn order
(interface → user → motor)."""

from __future__ import annotations

import json
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from marlui import _native

#: The tasks the page can show (the others need a different drawing).
TASKS = ("character_creation", "photo_menu")
#: The reference interfaces of the environment (no training needed).
REFERENCE_INTERFACES = ("static", "random", "oracle")
#: Environment settings for a person: the click lands where the person clicked, and the
#: person's hand is the motor level.
ENV_CONFIG: dict[str, Any] = {"endpoint_noise": False, "learned_motor": False}
#: Training settings that do not apply to a person (the curriculum, forced differences).
_DROPPED_KEYS = ("iad_mean", "iad", "render_mode", "render_size")


def person_config(config: dict[str, Any] | None = None) -> dict[str, Any]:
    """``config`` (e.g. a training run's ``env_config``) made fit for a person: the task
    sizes and user-model parameters stay, the motor model and the curriculum go."""
    out = {k: v for k, v in (config or {}).items() if k not in _DROPPED_KEYS}
    out.update(ENV_CONFIG)
    return out


#: Log format version (``"v"`` of every record).
LOG_VERSION = 1


#: Characters of a client's value an error message quotes at most (:func:`excerpt`).
EXCERPT_CHARS = 40


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (and "…"): what an error message quotes
    of a client's input, which may be as long as the body."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond sys.get_int_max_str_digits()
        text = f"<an integer of {value.bit_length()} bits>"
    return text if len(text) <= limit else text[:limit] + "…"


class RequestError(Exception):
    """A client error: becomes an HTTP status with a JSON ``{"error": message}`` body."""

    def __init__(self, message: str, status: int = 400) -> None:
        super().__init__(message)
        self.message = message
        self.status = status


# An interface policy: (env, interface observation, the session's generator) -> action.
PolicyFn = Callable[[Any, np.ndarray, np.random.Generator], np.ndarray]


@dataclass
class Interface:
    """A named interface policy and the tasks it can drive (``configs``: the environment
    settings it needs per task, e.g. a trained agent's task sizes)."""

    name: str
    act: PolicyFn
    tasks: tuple[str, ...] = TASKS
    description: str = ""
    configs: dict[str, dict[str, Any]] = field(default_factory=dict)


def reference_interface(name: str) -> Interface:
    """``static``, ``random`` or ``oracle``: the environment's reference policies."""
    if name == "static":
        return Interface(
            name,
            lambda env, obs, rng: env.static_interface(),
            description="the static UI",
        )
    if name == "oracle":
        return Interface(
            name,
            lambda env, obs, rng: env.oracle_interface(),
            description="the goal oracle (it reads the goal)",
        )
    if name == "random":

        def act(env: Any, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
            nvec = np.asarray(env.action_space_spec("interface")[1], dtype=np.int64)
            return rng.integers(0, nvec)

        return Interface(name, act, description="uniformly random adaptations")
    raise ValueError(
        f"unknown interface {name!r}; expected one of {REFERENCE_INTERFACES}"
    )


def trained_interface(run_dir: str, name: str = "trained") -> Interface:
    """The trained interface agent of ``run_dir`` (``marlui.policy.load_interface_policy``),
    offered for the task of its export (``meta["task"]``, with its ``env_config``), or else
    for the tasks whose observations and action space it fits (probed here)."""
    # the trainer's export, imported on demand
    from marlui import policy as policy_module

    pol = policy_module.load_interface_policy(run_dir)

    def act(env: Any, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = np.asarray(pol.act(obs[None, :].astype(np.float32)))
        return out.reshape(-1).astype(np.int64)

    meta = getattr(pol, "meta", None) or {}
    configs = {task: person_config() for task in TASKS}
    if meta.get("task") is not None:
        if meta["task"] not in TASKS:
            raise ValueError(
                f"the interface agent of {run_dir} is for the task {meta['task']!r}; "
                f"the web UI has {list(TASKS)}"
            )
        configs = {meta["task"]: person_config(meta.get("env_config"))}
    fits, misfits = [], []
    for task, config in configs.items():
        env = _native.Env(task, dict(config))
        env.reset(0)
        try:
            a = act(env, env.observe("interface"), np.random.default_rng(0))
            env.act("interface", a)
        except Exception as e:  # noqa: BLE001 - a policy for another task fails its own way
            misfits.append(f"{task}: {e}")
        else:
            fits.append(task)
    if not fits:
        raise ValueError(
            f"the interface policy of {run_dir} fits none of the tasks: {'; '.join(misfits)}"
        )
    return Interface(
        name,
        act,
        tuple(fits),
        description=f"trained agent from {run_dir}",
        configs={t: configs[t] for t in fits},
    )


class InteractionLog:
    """Appends JSON records, one per line, flushed after each (thread-safe)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._file: IO[str] | None = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("a", encoding="utf-8")

    def write(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, separators=(",", ":"), allow_nan=False)
        with self._lock:
            if self._file is not None:
                self._file.write(line + "\n")
                self._file.flush()

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


def _floats(a: np.ndarray) -> list[float]:
    return [round(float(v), 6) for v in np.asarray(a, dtype=np.float64)]


@dataclass
class Session:
    """One browser tab: its current episode and its counts."""

    id: str
    interface: Interface
    task: str
    config: dict[str, Any] = field(default_factory=person_config)
    env: Any = None
    rng: np.random.Generator = field(default_factory=np.random.default_rng)
    episode: int = 0
    seed: int = 0
    n_attr: int = 0
    n_per: int = 0
    obs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    action: list[int] = field(default_factory=list)
    shown_at: float = 0.0
    started_at: float = 0.0
    finished: bool = False
    tasks_done: int = 0
    successes: int = 0
    total_clicks: int = 0
    last_episode: dict[str, Any] | None = None
    last_seen: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)
    _env_key: tuple[str, str] = ("", "")

    # --- the task's layout -------------------------------------------------------------
    def _item_element(self, a: int, v: int) -> int:
        base = self.n_attr if self.task == "photo_menu" else 0
        return base + a * self.n_per + v

    def _values(self) -> tuple[list[int], list[int]]:
        x, g = self.env.input_goal()
        shape = (self.n_attr, self.n_per)
        xs = np.asarray(x).reshape(shape).argmax(axis=1)
        gs = np.asarray(g).reshape(shape).argmax(axis=1)
        return [int(v) for v in xs], [int(v) for v in gs]

    def _needed(self, inp: list[int], goal: list[int]) -> list[int]:
        return [
            self._item_element(a, g)
            for a, (x, g) in enumerate(zip(inp, goal))
            if x != g
        ]

    # --- the episode ---------------------------------------------------------------------
    def start(self, seed: int) -> None:
        """A new episode of ``self.task`` with ``seed``; the interface acts first."""
        key = (self.task, json.dumps(self.config, sort_keys=True))
        if self.env is None or self._env_key != key:
            self.env = _native.Env(self.task, dict(self.config))
            self._env_key = key
            self.n_attr = int(self.env.n_attributes)
            x, _ = self.env.input_goal()
            self.n_per = len(x) // self.n_attr
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.env.reset(seed)
        self.episode += 1
        self.finished = False
        self.started_at = time.monotonic()
        self._interface_turn()

    def _interface_turn(self) -> None:
        self.obs = np.asarray(self.env.observe("interface"), dtype=np.float32)
        a = np.asarray(self.interface.act(self.env, self.obs, self.rng), dtype=np.int64)
        self.env.act("interface", a)
        self.action = [int(v) for v in a.reshape(-1)]
        self.shown_at = time.monotonic()

    def _base(self) -> dict[str, Any]:
        return {
            "v": LOG_VERSION,
            "time": round(time.time(), 3),
            "session": self.id,
            "task": self.task,
            "interface": self.interface.name,
            "episode": self.episode,
            "seed": self.seed,
        }

    def episode_record(self, reason: str) -> dict[str, Any]:
        """The record of the current episode (``reason``: ``done``, ``skipped``, ``closed``)."""
        info = self.env.info()
        inp, goal = self._values()
        rec = self._base()
        rec.update(
            type="episode",
            end=reason,
            success=bool(info["success"]),
            truncated=bool(self.env.truncated),
            clicks=int(info["n_actions"]),
            wall_time=round(time.monotonic() - self.started_at, 3),
            model_time=round(float(info["task_time"]), 4),
            initial_differences=int(info["initial_differences"]),
            goal=goal,
            input=inp,
            config=self.config,
        )
        return rec

    def click(self, slot: Any, step: Any, log: InteractionLog) -> None:
        """The person clicked ``slot``; logs it, ends the episode or lets the interface act."""
        if self.finished or self.env.phase != "user":
            raise RequestError("this episode has ended; start the next task", 409)
        if isinstance(slot, bool) or not isinstance(slot, int):
            raise RequestError("slot must be an integer")
        n_slots = int(self.env.n_slots)
        if not 0 <= slot < n_slots:
            raise RequestError(
                f"slot {excerpt(slot)} is out of range; the UI has {n_slots} slots"
            )
        clicks = int(self.env.info()["n_actions"])
        if step is not None and (isinstance(step, bool) or step != clicks):
            raise RequestError(
                f"stale click: the page showed step {excerpt(step)}, "
                f"the episode is at step {clicks}",
                409,
            )
        slots = list(self.env.slot_elements())
        element = slots[slot]
        if element is None:
            raise RequestError(f"slot {slot} shows nothing")
        inp, goal = self._values()
        needed = self._needed(inp, goal)
        dt = time.monotonic() - self.shown_at
        self.env.act("user", slot)
        info = self.env.info()
        inp_after, _ = self._values()
        done = self.env.phase is None
        rec = self._base()
        rec.update(
            type="click",
            step=clicks + 1,
            obs=_floats(self.obs),
            interface_action=self.action,
            slots=slots,
            slot_labels=[
                None if e is None else self.env.element_label(e) for e in slots
            ],
            slot=slot,
            element=element,
            label=self.env.element_label(element),
            needed=needed,
            useful=element in needed,
            goal=goal,
            input=inp,
            input_after=inp_after,
            dt=round(dt, 3),
            success=bool(info["success"]),
            done=done,
        )
        log.write(rec)
        self.total_clicks += 1
        if done:
            self.finish("done", log)
        else:
            self._interface_turn()

    def finish(self, reason: str, log: InteractionLog) -> None:
        """Logs the episode record once and updates the counts."""
        if self.finished or self.env is None:
            return
        rec = self.episode_record(reason)
        log.write(rec)
        self.finished = True
        if reason == "done":
            self.tasks_done += 1
            self.successes += int(rec["success"])
        self.last_episode = {
            k: rec[k]
            for k in (
                "episode",
                "task",
                "success",
                "truncated",
                "clicks",
                "wall_time",
                "end",
            )
        }

    # --- what the page draws ---------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """The page's view: goal, current input, the UI's slots, counts."""
        env = self.env
        inp, goal = self._values()
        attrs = []
        for a in range(self.n_attr):
            gl = env.element_label(self._item_element(a, goal[a]))
            xl = env.element_label(self._item_element(a, inp[a]))
            attrs.append(
                {
                    "index": a,
                    "name": gl.split(":", 1)[0],
                    "goal": goal[a],
                    "goal_label": gl,
                    "current": inp[a],
                    "current_label": xl,
                    "match": goal[a] == inp[a],
                }
            )
        slots = []
        for s, e in enumerate(env.slot_elements()):
            slot: dict[str, Any] = {
                "slot": s,
                "element": e,
                "label": None,
                "kind": "empty",
            }
            if e is not None:
                label = env.element_label(e)
                slot["label"] = label
                if self.task == "character_creation":
                    slot["kind"] = "next" if e == self.n_attr * self.n_per else "item"
                elif e < self.n_attr:
                    slot["kind"] = "menu"
                else:
                    slot["kind"] = "state"
                if ":" in label:
                    i = e - (self.n_attr if self.task == "photo_menu" else 0)
                    slot["attribute"], slot["value"] = divmod(i, self.n_per)
            slots.append(slot)
        info = env.info()
        open_menu = None
        if self.task == "photo_menu" and slots[self.n_attr]["element"] is not None:
            open_menu = slots[self.n_attr]["attribute"]
        return {
            "session": self.id,
            "task": self.task,
            "interface": self.interface.name,
            "episode": self.episode,
            "seed": self.seed,
            "clicks": int(info["n_actions"]),
            "max_clicks": int(env.max_steps),
            "done": self.finished,
            "success": bool(info["success"]),
            "truncated": bool(env.truncated),
            "attributes": attrs,
            "slots": slots,
            "n_attr": self.n_attr,
            "open": open_menu,
            "counts": {
                "tasks_done": self.tasks_done,
                "successes": self.successes,
                "total_clicks": self.total_clicks,
            },
            "last_episode": self.last_episode,
        }


class SessionStore:
    """The sessions of one server, the episode seeds and the log."""

    def __init__(
        self,
        interfaces: list[Interface],
        log: InteractionLog,
        seed: int | None = None,
        max_sessions: int = 256,
    ) -> None:
        if not interfaces:
            raise ValueError("need at least one interface")
        self.interfaces = {i.name: i for i in interfaces}
        # One environment setting per task for every interface (a trained agent's sizes
        # apply to the static interface too, so that the two compare).
        self.configs = {t: person_config() for t in TASKS}
        for i in reversed(interfaces):
            self.configs.update(i.configs)
        self.default_interface = interfaces[0].name
        self.log = log
        self.max_sessions = max_sessions
        self._seeds = np.random.default_rng(seed)
        self._sessions: OrderedDict[str, Session] = OrderedDict()
        self._lock = threading.Lock()

    def config(self) -> dict[str, Any]:
        return {
            "tasks": list(TASKS),
            "interfaces": [
                {"name": i.name, "tasks": list(i.tasks), "description": i.description}
                for i in self.interfaces.values()
            ],
            "default_interface": self.default_interface,
        }

    def _next_seed(self) -> int:
        with self._lock:
            return int(self._seeds.integers(0, 2**53))  # exact in JavaScript too

    def _choose(
        self, task: Any, interface: Any, current: Session | None
    ) -> tuple[str, Interface]:
        if interface is None:
            iface = (
                current.interface
                if current
                else self.interfaces[self.default_interface]
            )
        elif isinstance(interface, str) and interface in self.interfaces:
            iface = self.interfaces[interface]
        else:
            raise RequestError(
                f"unknown interface {excerpt(interface)}; "
                f"this server has {list(self.interfaces)}"
            )
        if task is None:
            task = current.task if current else iface.tasks[0]
        if not isinstance(task, str) or task not in TASKS:
            raise RequestError(
                f"unknown task {excerpt(task)}; expected one of {list(TASKS)}"
            )
        if task not in iface.tasks:
            raise RequestError(
                f"the interface {iface.name!r} cannot drive the task {excerpt(task)}"
            )
        return task, iface

    def create(self, task: Any = None, interface: Any = None) -> Session:
        task, iface = self._choose(task, interface, None)
        s = Session(
            id=secrets.token_hex(12),
            interface=iface,
            task=task,
            config=self.configs[task],
        )
        with s.lock:
            s.start(self._next_seed())
        evicted = []
        with self._lock:
            self._sessions[s.id] = s
            s.last_seen = time.monotonic()
            while len(self._sessions) > self.max_sessions:
                evicted.append(self._sessions.popitem(last=False)[1])
        for old in evicted:
            with old.lock:
                old.finish("closed", self.log)
        return s

    def get(self, sid: Any) -> Session:
        if not isinstance(sid, str):
            raise RequestError("session must be a string")
        with self._lock:
            s = self._sessions.get(sid)
            if s is None:
                raise RequestError(f"unknown session {excerpt(sid)}")
            self._sessions.move_to_end(sid)
            s.last_seen = time.monotonic()
        return s

    def next_task(self, s: Session, task: Any = None, interface: Any = None) -> None:
        """Ends the current episode (logged as skipped when unfinished) and starts another."""
        task, iface = self._choose(task, interface, s)
        s.finish("skipped", self.log)
        s.task, s.interface, s.config = task, iface, self.configs[task]
        s.start(self._next_seed())

    def close(self) -> None:
        """Logs the unfinished episodes and closes the log."""
        with self._lock:
            sessions = list(self._sessions.values())
            self._sessions.clear()
        for s in sessions:
            with s.lock:
                s.finish("closed", self.log)
        self.log.close()
