"""The supervised baseline of the thesis: an RBF-kernel SVM that predicts the item a user selects
next from the interface agent's features, and an interface that puts its three most likely
items into the toolbar (needs scikit-learn, in the train extra).

Thesis (§User Study, Baselines): scikit-learn SVM, RBF kernel, hyperparameters tuned; "the
feature vector of the baseline was identical to that of our framework"; it "learned the
probability with which a user will select a certain character attribute next" and "the three
attributes with the highest probability" went into the slots; "Next" is not an item. It was
trained on > 3000 logged interactions of people with the static interface (91 % top-3 accuracy
on a test set).

Data here (:class:`Interactions`): ``(features, item)`` pairs, the features being the interface
observation ``Env.observe("interface")`` when the interface set the UI and the item the user
selected next (then or after paging with "Next": a label of only the items on the page shown
would teach the SVM to repeat the static page), from

* :func:`simulate_static_interactions`: a simulated user (the scripted one, or a trained user
  policy) on the static interface, initial attribute differences uniform over ``1..n_attr``
  (as in the thesis's study);
* :func:`read_interaction_log`: ``marlui serve`` logs (``click`` records of the static
  interface whose element is an item), i.e. real people.

Only ``character_creation`` has items in toolbar slots, so the baseline is defined for it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from marlui import _native

TASK = "character_creation"
#: how many items go into the toolbar (the thesis's three slots)
TOP_K = 3
#: thesis: "over 3000 logged interactions"
DEFAULT_SAMPLES = 3000
#: the hyperparameter grid searched by 3-fold cross-validation on top-3 accuracy
GRID = {"C": [1.0, 10.0, 100.0], "gamma": [0.01, 0.1]}

# A user for simulated data: (env, user observation) -> target slot.
UserFn = Callable[[Any, np.ndarray], int]


class SvmDataError(ValueError):
    """Unusable training data (no items, a log of another task or size, bad records)."""


@dataclass
class Interactions:
    """Features ``x`` ``(n, obs_dim)`` float32 and the item selected next ``y`` ``(n,)``
    int64, with where they came from."""

    x: np.ndarray
    y: np.ndarray
    sources: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.y.shape[0])

    def __add__(self, other: Interactions) -> Interactions:
        if len(self) and len(other) and self.x.shape[1] != other.x.shape[1]:
            raise SvmDataError(
                f"features of length {self.x.shape[1]} and {other.x.shape[1]} do not mix "
                "(different task sizes)"
            )
        if not len(self):
            return Interactions(other.x, other.y, self.sources + other.sources)
        if not len(other):
            return Interactions(self.x, self.y, self.sources + other.sources)
        return Interactions(
            np.concatenate([self.x, other.x]),
            np.concatenate([self.y, other.y]),
            self.sources + other.sources,
        )


def _check_task(task: str) -> None:
    if task != TASK:
        raise SvmDataError(
            f"the SVM baseline puts items into toolbar slots, which only {TASK!r} has "
            f"(got {task!r})"
        )


def simulate_static_interactions(
    env_config: dict[str, Any],
    user: UserFn | None,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    task: str = TASK,
) -> Interactions:
    """``samples`` item selections of a simulated user on the static interface.

    ``user`` is ``None`` for the environment's scripted user, or a function of the
    environment and the user's observation that returns the target slot (a trained user
    policy). Episodes cycle through the initial attribute differences ``1..n_attr`` so that
    each is equally represented. The scripted motor level moves the pointer."""
    _check_task(task)
    if samples < 1:
        raise SvmDataError(f"need at least one sample, got {samples}")
    cfg = {k: v for k, v in env_config.items() if k not in ("iad", "iad_mean")}
    env = _native.Env(task, cfg)
    n_items = env.n_elements - 1  # the last element is "Next"
    n_attr = env.n_attributes
    xs: list[np.ndarray] = []
    ys: list[int] = []
    episode = 0
    while len(ys) < samples:
        iad = 1 + episode % n_attr
        env.reset(seed * 1_000_003 + episode, iad)
        episode += 1
        pending: list[np.ndarray] = []  # UIs set since the last item selection
        while env.phase is not None and len(ys) < samples:
            if env.phase == "interface":
                pending.append(np.asarray(env.observe("interface"), dtype=np.float32))
                env.act("interface", env.static_interface())
            elif env.phase == "user":
                slot = (
                    env.scripted_user()
                    if user is None
                    else int(user(env, env.observe("user")))
                )
                element = env.slot_elements()[slot]
                if element is not None and element < n_items:
                    xs += pending
                    ys += [int(element)] * len(pending)
                    pending = []
                env.act("user", slot)
            else:
                env.act("user_motor", env.scripted_motor())
        if episode > 100 * samples:  # a user that never selects an item
            raise SvmDataError(
                f"the simulated user selected {len(ys)} items in {episode} episodes"
            )
    who = "scripted user" if user is None else "trained user"
    del xs[samples:], ys[samples:]
    return Interactions(
        np.stack(xs).astype(np.float32),
        np.asarray(ys, dtype=np.int64),
        [f"{who}, static interface, {len(ys)} UIs labelled with an item, seed {seed}"],
    )


def read_interaction_log(
    path: str | Path, obs_dim: int, n_items: int, task: str = TASK
) -> Interactions:
    """The static interface's clicks from a ``marlui serve`` log (JSONL, format 1): each
    click's ``obs`` labelled with the item the person selected next in that episode (that
    click's, or a later one's after paging).

    Records of other types, interfaces or tasks are skipped; a click record of this task
    whose ``obs`` does not have ``obs_dim`` entries (another task size) is an error naming
    the line, as is a line that is not JSON."""
    _check_task(task)
    p = Path(path)
    xs: list[list[float]] = []
    ys: list[int] = []
    pending: dict[tuple[Any, Any], list[list[float]]] = {}  # per (session, episode)
    try:
        lines = p.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise SvmDataError(f"{p}: {e}") from None
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError as e:
            raise SvmDataError(f"{p}:{i}: not JSON ({e.msg})") from None
        if not isinstance(r, dict) or r.get("type") != "click":
            continue
        if r.get("task") != task or r.get("interface") != "static":
            continue
        obs, element = r.get("obs"), r.get("element")
        if not isinstance(obs, list) or len(obs) != obs_dim:
            raise SvmDataError(
                f"{p}:{i}: 'obs' must be a list of {obs_dim} numbers (this task's size), "
                f"got {type(obs).__name__} of length {len(obs) if isinstance(obs, list) else '-'}"
            )
        if not all(isinstance(v, (int, float)) for v in obs):
            raise SvmDataError(f"{p}:{i}: 'obs' holds a non-number")
        if isinstance(element, bool) or not isinstance(element, int):
            raise SvmDataError(f"{p}:{i}: 'element' must be an integer")
        waiting = pending.setdefault((r.get("session"), r.get("episode")), [])
        waiting.append([float(v) for v in obs])
        if 0 <= element < n_items:
            xs += waiting
            ys += [element] * len(waiting)
            waiting.clear()
    x = np.asarray(xs, dtype=np.float32).reshape(len(ys), obs_dim)
    return Interactions(
        x,
        np.asarray(ys, dtype=np.int64),
        [f"{p}: {len(ys)} clicks on the static interface labelled with an item"],
    )


def top_k_accuracy(
    scores: np.ndarray, classes: np.ndarray, y: np.ndarray, k: int
) -> float:
    """Share of rows whose true class is among the ``k`` highest scores."""
    top = classes[np.argsort(-scores, axis=1)[:, :k]]
    return float((top == y[:, None]).any(axis=1).mean())


class SvmInterface:
    """The SVM baseline as an interface policy: ``act(obs)`` puts the :data:`TOP_K` most
    probable next items into the toolbar slots, most probable first (slot action
    ``item + 1``; a slot keeps its static item, action 0, when there are fewer classes)."""

    def __init__(self, model: Any, n_slots: int, info: dict[str, Any]) -> None:
        self.model = model
        self.classes = np.asarray(model.classes_, dtype=np.int64)
        self.n_slots = n_slots
        self.info = info

    @classmethod
    def fit(
        cls, data: Interactions, n_slots: int = TOP_K, seed: int = 0
    ) -> SvmInterface:
        """Tunes ``C`` and ``gamma`` over :data:`GRID` (3-fold CV, top-3 accuracy), reports
        the top-3 accuracy on a held-out fifth, then fits the chosen model on all data.
        Items are ranked by the one-vs-rest decision values: the thesis ranked by
        probability, but scikit-learn 1.9 deprecates ``SVC(probability=True)`` (Platt
        scaling, itself a monotone map of those values fitted by 5 more fits)."""
        from sklearn.model_selection import GridSearchCV, train_test_split
        from sklearn.svm import SVC

        classes, counts = np.unique(data.y, return_counts=True)
        if len(data) < 30 or classes.size < 2:
            raise SvmDataError(
                f"need at least 30 selections of at least 2 items, got {len(data)} of "
                f"{classes.size}"
            )
        t0 = time.perf_counter()
        # Classes seen fewer than 3 times cannot be stratified; they still train the model.
        strat = data.y if counts.min() >= 3 else None
        x_tr, x_te, y_tr, y_te = train_test_split(
            data.x, data.y, test_size=0.2, random_state=seed, stratify=strat
        )

        def top3(est: Any, x: np.ndarray, y: np.ndarray) -> float:
            return top_k_accuracy(est.decision_function(x), est.classes_, y, TOP_K)

        search = GridSearchCV(
            SVC(kernel="rbf", decision_function_shape="ovr"),
            GRID,
            scoring=top3,
            cv=3,
            n_jobs=1,
        )
        search.fit(x_tr, y_tr)
        params = dict(search.best_params_)
        held = search.best_estimator_  # refitted on the training part
        test_acc = top_k_accuracy(
            held.decision_function(x_te), held.classes_, y_te, TOP_K
        )
        model = SVC(kernel="rbf", decision_function_shape="ovr", **params)
        model.fit(data.x, data.y)
        info = {
            "samples": len(data),
            "sources": data.sources,
            "params": params,
            "cv_top3_accuracy": float(search.best_score_),
            "test_top3_accuracy": test_acc,
            "support_vectors": int(model.support_vectors_.shape[0]),
            "fit_s": time.perf_counter() - t0,
        }
        return cls(model, n_slots, info)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Interface actions ``(N, n_slots)`` int64 for observations ``(N, obs_dim)``."""
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2:
            raise ValueError(f"observations must be (N, obs_dim), got {x.shape}")
        out = np.zeros((x.shape[0], self.n_slots), dtype=np.int64)
        if x.shape[0] == 0:
            return out
        scores = np.asarray(self.model.decision_function(x)).reshape(x.shape[0], -1)
        k = min(self.n_slots, self.classes.size)
        top = self.classes[np.argsort(-scores, axis=1)[:, :k]]
        out[:, :k] = top + 1
        return out


def from_sources(
    env_config: dict[str, Any],
    logs: Iterable[str | Path],
    user: UserFn | None,
    samples: int,
    seed: int,
) -> SvmInterface:
    """The baseline trained on the ``logs`` (people on the static interface) if any are
    given, else on ``samples`` simulated selections of ``user`` (``None``: scripted)."""
    env = _native.Env(TASK, {k: v for k, v in env_config.items() if k != "iad_mean"})
    obs_dim = int(env.obs_dim("interface"))
    n_items = int(env.n_elements) - 1
    n_slots = len(env.action_space_spec("interface")[1])  # the toolbar slots
    logs = list(logs)
    if logs:
        data = Interactions(np.zeros((0, obs_dim), np.float32), np.zeros(0, np.int64))
        for p in logs:
            data = data + read_interaction_log(p, obs_dim, n_items)
    else:
        data = simulate_static_interactions(env_config, user, samples, seed)
    return SvmInterface.fit(data, n_slots=n_slots, seed=seed)
