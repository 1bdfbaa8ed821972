"""Train the user and interface agents with RLlib multi-agent PPO (needs the train extra).

Two engines share the PPO configuration (independent policies, the thesis's networks, the
curriculum, RLlib's PPO learner and RL modules):

* ``vector`` (default): samples ``--num-envs`` environments at once through
  ``marlui.vector_env`` in this process and updates the RLlib PPO ``Learner`` from the
  batch (one forward pass per turn for all environments; GAE in numpy).
* ``env-runners``: the plain RLlib ``Algorithm`` (``PPO``) with ``MultiAgentEnv`` env runners
  (``marlui.rllib_env``); ``--address`` runs it on an existing Ray cluster.

RUN_DIR gets ``checkpoints/iter_NNNNNN/`` every ``--checkpoint-every`` iterations (and at the
end), ``progress.jsonl`` (one line per iteration), ``tb/`` (TensorBoard event files),
``config.json`` (the run's settings, read again by ``--resume``) and ``export/`` (the trained
policies as ONNX and numpy weights, see ``marlui.policy``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from marlui import _native
from marlui.cli import CliError, env_settings, layer_sizes, strict_json

#: the task names, as the native module defines them (`marlui-env`'s `TASKS`)
TASKS = tuple(_native.tasks())
ENGINES = ("vector", "env-runners")
CHECKPOINTS = "checkpoints"

#: every setting with its default; ``config.json`` holds the resolved values of a run
DEFAULTS: dict[str, Any] = {
    "task": "character_creation",
    "env_config": {},
    "engine": "vector",
    "seed": 0,
    # networks (thesis: user 3 x 512 ReLU, interface 2 x 256 ReLU)
    "user_hidden": [512, 512, 512],
    "interface_hidden": [256, 256],
    "motor_hidden": [256, 256],
    "activation": "relu",
    # the value function: its own network of the same sizes (RLlib 1.x's default) or a head
    # on the policy's layers (half the compute)
    "vf_share_layers": False,
    # PPO (RLlib names); see python/README.md "Training" for why each differs from RLlib's
    "gamma": 0.9,
    "lambda_": 0.95,
    "lr": 1e-3,
    "num_epochs": 8,
    "minibatch_size": 256,
    "clip_param": 0.2,
    "vf_clip_param": 10.0,
    "vf_loss_coeff": 0.5,
    "entropy_coeff": 0.02,
    # the interface's own (its entropy sums three heads of 16; at 0.02 the bonus outweighed
    # its credit signal and pulled it back to uniform)
    "interface_entropy_coeff": 0.001,
    "kl_coeff": 0.0,
    "grad_clip": 0.0,
    # sampling
    "num_envs": 512,
    "rollout_cycles": 8,
    "num_env_runners": 0,
    "train_batch_size": 4000,
    # curriculum (thesis appendix A): mean IAD +step when success > threshold and at least
    # `patience` iterations since the last raise
    "curriculum": True,
    "curriculum_start": 1.0,
    "curriculum_step": 0.01,
    "curriculum_threshold": 0.9,
    "curriculum_patience": 10,
    "torch_threads": 1,
    # initial policy of the interface: logit bias of action 0 per head ("keep the static
    # UI": the static page's item, no suggestion; 4 = 78 % per slot); 0 = RLlib's
    # initialisation (uniform)
    "interface_prior": 4.0,
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``marlui train`` options."""
    p.add_argument(
        "--task", choices=TASKS, default=None, help="task (default character_creation)"
    )
    p.add_argument(
        "--out", required=True, type=Path, metavar="RUN_DIR", help="run directory"
    )
    p.add_argument(
        "--iterations", type=int, default=None, help="stop after N iterations (total)"
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="MIN",
        help="stop after MIN minutes of wall time (checkpoint + export first)",
    )
    p.add_argument(
        "--stop-success",
        type=float,
        default=None,
        metavar="RATE",
        help="stop once the success rate at the final curriculum reaches RATE",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue RUN_DIR's last checkpoint"
    )
    p.add_argument("--engine", choices=ENGINES, default=None, help="default vector")
    p.add_argument(
        "--address", default=None, help="Ray cluster address (ray://host:10001)"
    )
    p.add_argument("--seed", type=int, default=None)
    p.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help="environments per batch (vector) or per env runner (env-runners)",
    )
    p.add_argument(
        "--num-env-runners",
        type=int,
        default=None,
        help="env-runners engine: remote env runners (0 = sample in the driver)",
    )
    p.add_argument(
        "--rollout-cycles",
        type=int,
        default=None,
        help="vector engine: cycles per environment per iteration",
    )
    p.add_argument(
        "--train-batch-size",
        type=int,
        default=None,
        help="env-runners engine: env steps per iteration",
    )
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--gamma", type=float, default=None)
    p.add_argument("--entropy-coeff", type=float, default=None)
    p.add_argument("--interface-entropy-coeff", type=float, default=None)
    p.add_argument("--num-epochs", type=int, default=None)
    p.add_argument(
        "--grad-clip", type=float, default=None, help="global-norm clip (0: none)"
    )
    p.add_argument("--minibatch-size", type=int, default=None)
    p.add_argument(
        "--user-hidden", type=layer_sizes, default=None, metavar="512,512,512"
    )
    p.add_argument(
        "--interface-hidden", type=layer_sizes, default=None, metavar="256,256"
    )
    p.add_argument(
        "--share-value-layers",
        action="store_true",
        help="value head on the policy network (default: a separate value network)",
    )
    p.add_argument(
        "--no-curriculum", action="store_true", help="uniform initial differences"
    )
    p.add_argument("--curriculum-start", type=float, default=None)
    p.add_argument("--curriculum-step", type=float, default=None)
    p.add_argument("--curriculum-patience", type=int, default=None)
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="environment setting (crates/marlui-env/README.md), repeatable",
    )
    p.add_argument("--checkpoint-every", type=int, default=10, metavar="K")
    p.add_argument("--torch-threads", type=int, default=None)
    p.add_argument(
        "--interface-prior",
        type=float,
        default=None,
        metavar="BIAS",
        help="initial logit bias of the interface's action 0 (keep the static UI)",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="log lines instead of a bar"
    )
    p.add_argument(
        "--export-only",
        action="store_true",
        help="write RUN_DIR/export from the last checkpoint and stop",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=1000,
        help="episodes per IAD for the final comparison with the static UI (0: none)",
    )


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """The run's settings: ``config.json`` when resuming, else defaults + options."""
    out: Path = args.out
    cfg_file = out / "config.json"
    if args.resume or args.export_only:
        if not cfg_file.is_file():
            raise CliError(f"{out}: nothing to resume (no config.json)")
        cfg = {**DEFAULTS, **json.loads(cfg_file.read_text())}
    else:
        if (out / CHECKPOINTS).exists():
            raise CliError(f"{out} already holds a run; use --resume or another --out")
        cfg = json.loads(json.dumps(DEFAULTS))
    over = {
        "task": args.task,
        "engine": args.engine,
        "seed": args.seed,
        "num_envs": args.num_envs,
        "num_env_runners": args.num_env_runners,
        "rollout_cycles": args.rollout_cycles,
        "train_batch_size": args.train_batch_size,
        "lr": args.lr,
        "gamma": args.gamma,
        "entropy_coeff": args.entropy_coeff,
        "interface_entropy_coeff": args.interface_entropy_coeff,
        "num_epochs": args.num_epochs,
        "grad_clip": args.grad_clip,
        "minibatch_size": args.minibatch_size,
        "user_hidden": args.user_hidden,
        "interface_hidden": args.interface_hidden,
        "curriculum_start": args.curriculum_start,
        "curriculum_step": args.curriculum_step,
        "curriculum_patience": args.curriculum_patience,
        "torch_threads": args.torch_threads,
        "interface_prior": args.interface_prior,
    }
    if (args.resume or args.export_only) and any(
        over[k] is not None
        for k in ("task", "engine", "user_hidden", "interface_hidden")
    ):
        raise CliError(
            "--task, --engine and the network sizes cannot change on --resume"
        )
    cfg.update({k: v for k, v in over.items() if v is not None})
    if args.no_curriculum:
        cfg["curriculum"] = False
    if args.share_value_layers:
        cfg["vf_share_layers"] = True
    env_cfg = dict(cfg["env_config"])
    env_cfg.update(env_settings(args.env))
    cfg["env_config"] = env_cfg
    for k in (
        "num_envs",
        "rollout_cycles",
        "train_batch_size",
        "num_epochs",
        "minibatch_size",
        "torch_threads",
        "curriculum_patience",
    ):
        if int(cfg[k]) < 1:
            raise CliError(f"--{k.replace('_', '-')} must be at least 1, got {cfg[k]}")
    if not 0 <= int(cfg["num_env_runners"]) <= 64:
        raise CliError(
            f"--num-env-runners must be in 0..64, got {cfg['num_env_runners']}"
        )
    if not (cfg["lr"] > 0 and 0 < cfg["gamma"] <= 1):
        raise CliError("--lr must be > 0 and --gamma in (0, 1]")
    if args.iterations is not None and args.iterations < 0:
        raise CliError(f"--iterations must be >= 0, got {args.iterations}")
    if args.checkpoint_every < 1:
        raise CliError(
            f"--checkpoint-every must be at least 1, got {args.checkpoint_every}"
        )
    # Validate the environment settings now (a typed ValueError naming the key).
    from marlui import _native

    _native.Env(cfg["task"], dict(env_cfg))
    return cfg


# --------------------------------------------------------------------------------------
# RLlib configuration shared by both engines


def _agents(task: str, env_config: dict[str, Any]) -> tuple[list[str], dict[str, Any]]:
    from marlui import _native
    from marlui._spaces import make_space, obs_space

    env = _native.Env(task, dict(env_config))
    agents = list(env.agents)
    spaces = {
        a: (obs_space(env.obs_dim(a)), make_space(env.action_space_spec(a)))
        for a in agents
    }
    return agents, spaces


def hidden_of(cfg: dict[str, Any], agent: str) -> list[int]:
    """The hidden layer sizes of ``agent``'s network."""
    return list(
        {"user": cfg["user_hidden"], "interface": cfg["interface_hidden"]}.get(
            agent, cfg["motor_hidden"]
        )
    )


def ppo_config(cfg: dict[str, Any], agents: list[str], spaces: dict[str, Any]) -> Any:
    """The RLlib ``PPOConfig`` of a run (independent policies, one per agent)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from marlui.rllib_env import MarluiMultiAgentEnv

    specs = {
        a: RLModuleSpec(
            observation_space=spaces[a][0],
            action_space=spaces[a][1],
            model_config={
                "fcnet_hiddens": hidden_of(cfg, a),
                "fcnet_activation": cfg["activation"],
                "vf_share_layers": bool(cfg["vf_share_layers"]),
            },
        )
        for a in agents
    }
    env_config = {"task": cfg["task"], **cfg["env_config"]}
    if cfg["curriculum"]:
        env_config["iad_mean"] = float(cfg["curriculum_start"])
    c = (
        PPOConfig()
        .environment(
            MarluiMultiAgentEnv, env_config=env_config, disable_env_checking=True
        )
        .framework("torch")
        .multi_agent(
            policies=set(agents),
            policy_mapping_fn=_same_id,
            policies_to_train=list(agents),
            algorithm_config_overrides_per_module={
                "interface": PPOConfig.overrides(
                    entropy_coeff=float(cfg["interface_entropy_coeff"])
                )
            },
        )
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=specs))
        .training(
            gamma=cfg["gamma"],
            lambda_=cfg["lambda_"],
            lr=cfg["lr"],
            num_epochs=cfg["num_epochs"],
            minibatch_size=cfg["minibatch_size"],
            clip_param=cfg["clip_param"],
            vf_clip_param=cfg["vf_clip_param"],
            vf_loss_coeff=cfg["vf_loss_coeff"],
            entropy_coeff=cfg["entropy_coeff"],
            kl_coeff=cfg["kl_coeff"],
            use_kl_loss=cfg["kl_coeff"] > 0,
            grad_clip=cfg["grad_clip"] or None,
            train_batch_size_per_learner=cfg["train_batch_size"],
        )
        .learners(num_learners=0)
        .debugging(seed=cfg["seed"], log_level="ERROR")
        .reporting(min_sample_timesteps_per_iteration=0)
    )
    return c


def _same_id(agent_id: str, *args: Any, **kwargs: Any) -> str:
    return agent_id


# --------------------------------------------------------------------------------------
# Curriculum


class Curriculum:
    """Mean initial attribute differences, raised by ``step`` when the success rate exceeds
    ``threshold`` and at least ``patience`` iterations passed since the last raise."""

    def __init__(
        self, cfg: dict[str, Any], n_max: int, state: dict[str, Any] | None = None
    ):
        self.enabled = bool(cfg["curriculum"])
        self.step = float(cfg["curriculum_step"])
        self.threshold = float(cfg["curriculum_threshold"])
        self.patience = int(cfg["curriculum_patience"])
        self.n_max = n_max
        st = state or {}
        self.mean = float(st.get("mean", cfg["curriculum_start"]))
        self.last_raise = int(st.get("last_raise", 0))

    def value(self) -> float | None:
        return self.mean if self.enabled else None

    def update(self, iteration: int, success: float) -> bool:
        """After ``iteration`` with ``success``; returns whether the mean rose."""
        if not self.enabled or not math.isfinite(success) or self.mean >= self.n_max:
            return False
        if success > self.threshold and iteration - self.last_raise >= self.patience:
            self.mean = min(self.n_max, round(self.mean + self.step, 6))
            self.last_raise = iteration
            return True
        return False

    def state(self) -> dict[str, Any]:
        return {"mean": self.mean, "last_raise": self.last_raise}


def _n_attributes(task: str, env_config: dict[str, Any]) -> int:
    from marlui import _native

    return int(_native.Env(task, dict(env_config)).n_attributes)


# --------------------------------------------------------------------------------------
# The vector engine: marlui.vector_env sampling + the RLlib PPO Learner


class _Dist:
    """Sampling and log-probabilities matching RLlib's action distributions for a space."""

    def __init__(self, space: Any) -> None:
        from gymnasium import spaces

        if isinstance(space, spaces.Discrete):
            self.kind, self.nvec = "discrete", [int(space.n)]
        elif isinstance(space, spaces.MultiDiscrete):
            self.kind, self.nvec = "multi", [int(n) for n in space.nvec]
        else:
            self.kind, self.nvec = "box", []
            self.dim = int(space.shape[0])
            self.low, self.high = space.low, space.high

    def sample(self, logits: Any, gen: Any) -> tuple[Any, Any]:
        """``(actions, logp)`` sampled from ``logits`` (torch tensors)."""
        import torch

        if self.kind == "box":
            mean, log_std = logits[:, : self.dim], logits[:, self.dim :]
            std = log_std.exp()
            a = mean + std * torch.randn(mean.shape, generator=gen)
            logp = (
                -((a - mean) ** 2) / (2 * std**2)
                - log_std
                - 0.5 * math.log(2 * math.pi)
            ).sum(-1)
            return a, logp
        acts, logp = [], 0
        for head in torch.split(logits, self.nvec, dim=1):
            lp = torch.log_softmax(head, dim=1)
            a = torch.multinomial(lp.exp(), 1, generator=gen)
            acts.append(a[:, 0])
            logp = logp + lp.gather(1, a)[:, 0]
        if self.kind == "discrete":
            return acts[0], logp
        return torch.stack(acts, dim=1), logp

    def env_action(self, a: Any) -> np.ndarray:
        x = a.numpy()
        if self.kind == "box":
            return np.clip(x, self.low, self.high).astype(np.float32)
        return x.astype(np.int64)


def _gae(
    rew: np.ndarray,
    val: np.ndarray,
    done: np.ndarray,
    last_val: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and value targets over ``(T, N)`` arrays; ``done[t]`` ends the episode
    after step ``t`` (no bootstrap across it)."""
    T = rew.shape[0]
    adv = np.zeros_like(rew)
    nxt_val, nxt_adv = last_val, np.zeros_like(last_val)
    for t in range(T - 1, -1, -1):
        nd = 1.0 - done[t]
        delta = rew[t] + gamma * nxt_val * nd - val[t]
        nxt_adv = delta + gamma * lam * nd * nxt_adv
        adv[t] = nxt_adv
        nxt_val = val[t]
    return adv, adv + val


def _apply_prior(modules: Any, bias: float) -> None:
    """Adds ``bias`` to the logit of action 0 of every interface head (a fresh run only:
    a resumed run restores the trained weights over it)."""
    import torch

    if not bias or "interface" not in modules:
        return
    mod = modules["interface"]
    last = [m for m in mod.pi.modules() if isinstance(m, torch.nn.Linear)][-1]
    space = mod.action_space
    nvec = [int(n) for n in getattr(space, "nvec", [getattr(space, "n", 0)])]
    with torch.no_grad():
        start = 0
        for n in nvec:
            last.bias[start] += bias
            start += n


class VectorEngine:
    """Samples ``num_envs`` environments in lockstep, one batched forward per turn, and
    updates RLlib's PPO ``Learner`` with the resulting ``MultiAgentBatch``."""

    def __init__(self, cfg: dict[str, Any], agents: list[str], spaces: dict[str, Any]):
        import torch

        import marlui

        self.cfg, self.agents, self.spaces = cfg, agents, spaces
        self.config = ppo_config(cfg, agents, spaces)
        self.learner = self.config.build_learner(spaces=spaces)
        _apply_prior(self.learner.module, float(cfg["interface_prior"]))
        self.venv = marlui.vector_env(
            cfg["task"], int(cfg["num_envs"]), **cfg["env_config"]
        )
        self.dists = {a: _Dist(spaces[a][1]) for a in agents}
        self.gen = torch.Generator().manual_seed(int(cfg["seed"]))
        self.obs, _ = self.venv.reset(seed=int(cfg["seed"]))
        self.env_steps = 0

    def set_curriculum(self, mean: float | None) -> None:
        self.venv.set_curriculum_mean(mean)

    def modules(self) -> dict[str, Any]:
        return {a: self.learner.module[a] for a in self.agents}

    def _sample(self) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
        import torch
        from ray.rllib.core.columns import Columns

        T, N = int(self.cfg["rollout_cycles"]), int(self.cfg["num_envs"])
        mods = self.modules()
        buf: dict[str, dict[str, list[Any]]] = {
            a: {k: [] for k in ("obs", "act", "logp", "logits", "val", "rew")}
            for a in self.agents
        }
        dones: list[np.ndarray] = []
        n_ep = n_succ = 0
        act_sum = act_succ_sum = 0.0
        with torch.no_grad():
            for _ in range(T):
                for a in self.agents:  # the turn order of a cycle
                    o = torch.from_numpy(self.obs[a])
                    batch = {Columns.OBS: o}
                    logits = mods[a].forward_exploration(batch)[
                        Columns.ACTION_DIST_INPUTS
                    ]
                    val = mods[a].compute_values(batch)
                    act, logp = self.dists[a].sample(logits, self.gen)
                    self.obs, rew, term, trunc, info = self.venv.step(
                        {a: self.dists[a].env_action(act)}
                    )
                    b = buf[a]
                    b["obs"].append(o.numpy())
                    b["act"].append(act.numpy())
                    b["logp"].append(logp.numpy())
                    b["logits"].append(logits.numpy())
                    b["val"].append(val.numpy())
                # the cycle's end: rewards for every agent, episode ends
                for a in self.agents:
                    buf[a]["rew"].append(rew[a].astype(np.float32))
                done = term["user"] | trunc["user"]
                dones.append(done.astype(np.float32))
                if done.any():
                    succ = info["success"][done]
                    na = info["n_actions"][done].astype(np.float64)
                    n_ep += int(done.sum())
                    n_succ += int(succ.sum())
                    act_sum += float(na.sum())
                    act_succ_sum += float(na[succ].sum())
            last = {
                a: mods[a]
                .compute_values({Columns.OBS: torch.from_numpy(self.venv.observe(a))})
                .numpy()
                for a in self.agents
            }
        self.env_steps += T * N * len(self.agents)
        done_arr = np.stack(dones)
        out: dict[str, dict[str, np.ndarray]] = {}
        for a in self.agents:
            b = {k: np.stack(v) for k, v in buf[a].items()}
            # The time limit ends an episode like success does: no bootstrap (the
            # observation holds no clock, so the value of the last state is not defined).
            adv, vt = _gae(
                b["rew"],
                b["val"],
                done_arr,
                last[a],
                float(self.cfg["gamma"]),
                float(self.cfg["lambda_"]),
            )
            adv = (adv - adv.mean()) / max(float(adv.std()), 1e-4)
            flat = lambda x: x.reshape(T * N, *x.shape[2:])
            out[a] = {
                "obs": flat(b["obs"]),
                "actions": flat(b["act"]),
                "logp": flat(b["logp"]),
                "logits": flat(b["logits"]),
                "vf_preds": flat(b["val"]),
                "advantages": flat(adv).astype(np.float32),
                "value_targets": flat(vt).astype(np.float32),
                "rewards": flat(b["rew"]),
            }
        stats = {
            "episodes": n_ep,
            "success_rate": n_succ / n_ep if n_ep else float("nan"),
            "actions_per_episode": act_sum / n_ep if n_ep else float("nan"),
            "actions_per_success": act_succ_sum / n_succ if n_succ else float("nan"),
            "reward_per_cycle": float(np.mean(out["user"]["rewards"])),
        }
        return out, stats

    def train(self) -> dict[str, Any]:
        from ray.rllib.core.columns import Columns
        from ray.rllib.evaluation.postprocessing import Postprocessing
        from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch
        from ray.rllib.utils.metrics import NUM_ENV_STEPS_SAMPLED_LIFETIME

        t0 = time.perf_counter()
        data, stats = self._sample()
        t1 = time.perf_counter()
        batches = {
            a: SampleBatch(
                {
                    Columns.OBS: d["obs"],
                    Columns.ACTIONS: d["actions"],
                    Columns.ACTION_LOGP: d["logp"],
                    Columns.ACTION_DIST_INPUTS: d["logits"],
                    Columns.VF_PREDS: d["vf_preds"],
                    Postprocessing.ADVANTAGES: d["advantages"],
                    Postprocessing.VALUE_TARGETS: d["value_targets"],
                }
            )
            for a, d in data.items()
        }
        n = len(batches["user"])
        res = self.learner.update(
            batch=MultiAgentBatch(batches, env_steps=n),
            timesteps={NUM_ENV_STEPS_SAMPLED_LIFETIME: self.env_steps},
            num_epochs=int(self.cfg["num_epochs"]),
            minibatch_size=int(self.cfg["minibatch_size"]),
            shuffle_batch_per_epoch=True,
        )
        t2 = time.perf_counter()
        stats.update(_learner_stats(res, self.agents))
        stats.update(
            {
                "env_steps": self.env_steps,
                "sample_s": t1 - t0,
                "learn_s": t2 - t1,
                "agent_steps_per_s": n * len(self.agents) / max(t2 - t0, 1e-9),
            }
        )
        return stats

    def save(self, path: Path) -> None:
        self.learner.save_to_path(str(path / "learner"))

    def restore(self, path: Path) -> None:
        self.learner.restore_from_path(str(path / "learner"))

    def stop(self) -> None:
        pass


def _scalar(v: Any) -> float:
    if hasattr(v, "peek"):
        v = v.peek()
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _learner_stats(res: Any, agents: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    if isinstance(res, list):
        res = res[0] if res else {}
    for a in agents:
        r = res.get(a, {}) if isinstance(res, dict) else {}
        for k, name in (
            ("total_loss", "loss"),
            ("policy_loss", "policy_loss"),
            ("vf_loss", "vf_loss"),
            ("entropy", "entropy"),
            ("mean_kl_loss", "kl"),
        ):
            if k in r:
                out[f"{a}/{name}"] = _scalar(r[k])
    return out


# --------------------------------------------------------------------------------------
# The env-runners engine: the plain RLlib Algorithm


class _CurriculumCallback:
    """Builds the RLlib callback class that records the episode metrics and applies the
    curriculum mean to every env runner's environments."""

    @staticmethod
    def make() -> type:
        from ray.rllib.callbacks.callbacks import RLlibCallback

        class MarluiCallback(RLlibCallback):  # type: ignore[misc]
            def on_episode_end(
                self, *, episode: Any, metrics_logger: Any = None, **kw: Any
            ):
                infos = episode.get_infos(-1) if hasattr(episode, "get_infos") else {}
                for info in (infos or {}).values():
                    ep = info.get("episode") if isinstance(info, dict) else None
                    if ep and metrics_logger is not None:
                        # sums per iteration; the engine divides (an EMA would start
                        # from the first episode)
                        n, ok = float(ep["n_actions"]), bool(ep["success"])
                        for key, v in (
                            ("marlui_episodes", 1.0),
                            ("marlui_successes", float(ok)),
                            ("marlui_actions", n),
                            ("marlui_actions_success", n if ok else 0.0),
                        ):
                            metrics_logger.log_value(key, v, reduce="sum")

        return MarluiCallback


def _set_env_mean(env_runner: Any, mean: float | None) -> None:
    env = getattr(env_runner, "env", None)
    for e in getattr(env, "envs", None) or []:
        u = getattr(e, "unwrapped", e)
        if hasattr(u, "set_curriculum_mean"):
            u.set_curriculum_mean(mean)


class EnvRunnerEngine:
    """RLlib's PPO ``Algorithm`` with ``MultiAgentEnv`` env runners."""

    def __init__(self, cfg: dict[str, Any], agents: list[str], spaces: dict[str, Any]):
        self.cfg, self.agents = cfg, agents
        c = ppo_config(cfg, agents, spaces)
        c = c.env_runners(
            num_env_runners=int(cfg["num_env_runners"]),
            num_envs_per_env_runner=max(1, min(int(cfg["num_envs"]), 64)),
            rollout_fragment_length="auto",
            num_cpus_per_env_runner=1,
        ).callbacks(_CurriculumCallback.make())
        self.algo = c.build_algo()
        self.env_steps = 0
        if cfg["interface_prior"]:
            lg = self.algo.learner_group
            lg.foreach_learner(
                lambda lr, b=float(cfg["interface_prior"]): _apply_prior(lr.module, b)
            )
            self.algo.env_runner_group.sync_weights(from_worker_or_learner_group=lg)

    def set_curriculum(self, mean: float | None) -> None:
        self.algo.env_runner_group.foreach_env_runner(
            lambda er: _set_env_mean(er, mean), local_env_runner=True
        )

    def modules(self) -> dict[str, Any]:
        return {a: self.algo.get_module(a) for a in self.agents}

    def train(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        r = self.algo.train()
        dt = time.perf_counter() - t0
        er = r.get("env_runners", {})
        self.env_steps = int(er.get("num_env_steps_sampled_lifetime", 0) or 0)
        n_ep = _scalar(er.get("marlui_episodes", 0.0))
        n_ok = _scalar(er.get("marlui_successes", 0.0))
        nan = float("nan")
        stats = {
            "episodes": int(n_ep) if math.isfinite(n_ep) else 0,
            "success_rate": n_ok / n_ep if n_ep > 0 else nan,
            "actions_per_episode": _scalar(er.get("marlui_actions", nan)) / n_ep
            if n_ep > 0
            else nan,
            "actions_per_success": _scalar(er.get("marlui_actions_success", nan)) / n_ok
            if n_ok > 0
            else nan,
            "env_steps": self.env_steps,
            "agent_steps_per_s": _scalar(er.get("num_env_steps_sampled", 0))
            / max(dt, 1e-9),
            "sample_s": _scalar(
                r.get("timers", {}).get("env_runner_sampling_timer", 0.0)
            ),
            "learn_s": _scalar(r.get("timers", {}).get("learner_update_timer", 0.0)),
        }
        stats.update(_learner_stats(r.get("learners", {}), self.agents))
        return stats

    def save(self, path: Path) -> None:
        self.algo.save_to_path(str(path / "algorithm"))

    def restore(self, path: Path) -> None:
        self.algo.restore_from_path(str(path / "algorithm"))

    def stop(self) -> None:
        self.algo.stop()


# --------------------------------------------------------------------------------------
# Export


def _actor(module: Any, cfg: dict[str, Any], agent: str, spaces: Any) -> Any:
    """An RLlib module's actor path (encoder, then the policy head) for the export."""
    from ray.rllib.core.columns import Columns

    from marlui.export import ActorExport, action_meta, linear_layers

    enc = module.encoder
    actor = getattr(enc, "actor_encoder", None) or enc.encoder
    return ActorExport(
        layers=linear_layers([actor, module.pi]),
        obs_dim=int(spaces[agent][0].shape[0]),
        action=action_meta(spaces[agent][1]),
        hidden=hidden_of(cfg, agent),
        activation=cfg["activation"],
        logits=lambda obs: module.forward_inference({Columns.OBS: obs})[
            Columns.ACTION_DIST_INPUTS
        ],
        module=module,
    )


def export(engine: Any, cfg: dict[str, Any], spaces: dict[str, Any], out: Path) -> Path:
    """Writes ``out/export`` (``marlui.export``): every agent's policy network."""
    from marlui.export import write_export

    actors = {a: _actor(m, cfg, a, spaces) for a, m in engine.modules().items()}
    return write_export(out, cfg["task"], cfg["env_config"], actors)


# --------------------------------------------------------------------------------------
# Quick comparison with the static interface (numpy policies on the vector env)


def compare_static(
    export_dir: Path, episodes: int, seed: int = 12345, max_iad: int | None = None
) -> dict[str, Any]:
    """Success rate and actions per episode by IAD: the trained user with the trained
    interface (``trained``) vs the trained user with the static interface (``static``),
    deterministic policies; and the static interface with the environment's scripted user
    (``static_scripted_user``, the reference counts)."""
    import marlui
    from marlui.policy import load_policy, read_meta

    _, meta = read_meta(export_dir)
    pols = {a: load_policy(export_dir, a) for a in meta["agents"]}
    n_attr = _n_attributes(meta["task"], meta["env_config"])
    res: dict[str, Any] = {}
    for iad in range(1, (max_iad or n_attr) + 1):
        row = {}
        for name in ("trained", "static"):
            v = marlui.vector_env(
                meta["task"], episodes, **{**meta["env_config"], "iad": iad}
            )
            obs, _ = v.reset(seed=seed + iad)
            done = np.zeros(episodes, bool)
            succ = np.zeros(episodes, bool)
            nact = np.zeros(episodes)
            while not done.all():
                for a in v.agents:
                    if a == "interface" and name == "static":
                        act = np.zeros((episodes, len(meta["action_nvec"])), np.int64)
                    else:
                        act = pols[a].act(obs[a])
                    obs, _, term, trunc, info = v.step({a: act})
                end = (term["user"] | trunc["user"]) & ~done
                succ[end] = info["success"][end]
                nact[end] = info["n_actions"][end]
                done |= end
            row[name] = {
                "success_rate": float(succ.mean()),
                "actions": float(nact.mean()),
                "actions_success": float(nact[succ].mean())
                if succ.any()
                else float("nan"),
            }
        row["static_scripted_user"] = _static_scripted(
            meta["task"], meta["env_config"], iad, episodes, seed
        )
        res[str(iad)] = row
    return res


def _static_scripted(
    task: str, env_config: dict[str, Any], iad: int, episodes: int, seed: int
) -> dict[str, float]:
    """The reference: the static interface with the environment's scripted user."""
    from marlui import _native

    env = _native.Env(task, dict(env_config))
    succ, acts = [], []
    for ep in range(episodes):
        env.reset(seed + 1000 * iad + ep, iad)
        while env.phase is not None:
            if env.phase == "interface":
                env.act("interface", env.static_interface())
            elif env.phase == "user":
                env.act("user", env.scripted_user())
            else:
                env.act("user_motor", env.scripted_motor())
        info = env.info()
        succ.append(bool(info["success"]))
        acts.append(float(info["n_actions"]))
    a, s = np.asarray(acts), np.asarray(succ)
    return {
        "success_rate": float(s.mean()),
        "actions": float(a.mean()),
        "actions_success": float(a[s].mean()) if s.any() else float("nan"),
    }


# --------------------------------------------------------------------------------------
# The run loop


def _checkpoints(out: Path) -> list[Path]:
    d = out / CHECKPOINTS
    if not d.is_dir():
        return []
    return sorted(
        p
        for p in d.iterdir()
        if p.name.startswith("iter_") and (p / "state.json").is_file()
    )


class _Log:
    def __init__(
        self, out: Path, progress: bool, total: int | None, start: int
    ) -> None:
        self.jsonl = (out / "progress.jsonl").open("a")
        self.tb = None
        try:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(str(out / "tb"), purge_step=start + 1)
        except ImportError:  # pragma: no cover - tensorboardX is in the train extra
            pass
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                initial=start,
                unit="it",
                dynamic_ncols=True,
                file=sys.stderr,
            )

    def write(self, it: int, row: dict[str, Any]) -> None:
        self.jsonl.write(json.dumps(strict_json(row)) + "\n")
        self.jsonl.flush()
        if self.tb is not None:
            for k, v in row.items():
                if (
                    isinstance(v, (int, float))
                    and k != "iteration"
                    and math.isfinite(v)
                ):
                    self.tb.add_scalar(k if "/" in k else f"marlui/{k}", v, it)
            self.tb.flush()
        msg = (
            f"success {row['success_rate']:.3f}  actions/ep {row['actions_per_episode']:.2f}"
            f"  curriculum {row['curriculum_mean']:.2f}  steps {row['env_steps']:,}"
        )
        if self.bar is not None:
            self.bar.set_postfix_str(msg, refresh=False)
            self.bar.update(1)
        else:
            print(f"iter {it}: {msg}  ({row['iteration_s']:.1f} s)", flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.tb is not None:
            self.tb.close()
        self.jsonl.close()


def run(args: argparse.Namespace) -> int:
    """``marlui train``."""
    cfg = _settings(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    if args.address and cfg["engine"] == "vector":
        return _run_remote(args, cfg)
    return _train(args, cfg)


def _run_remote(args: argparse.Namespace, cfg: dict[str, Any]) -> int:
    """The vector engine on a Ray cluster: the same loop inside one remote task (files are
    written on the node that runs it)."""
    import ray

    ray.init(address=args.address, log_to_driver=True)
    try:
        fn = ray.remote(num_cpus=1)(_train_remote)
        a = vars(args).copy()
        a["out"] = str(args.out)
        a["address"] = None
        a["no_progress"] = True
        return int(ray.get(fn.remote(a, cfg)))
    finally:
        # Leave the cluster: a driver still attached when the cluster goes away aborts
        # (Ray's GCS client gives up after 60 s and terminates the process).
        ray.shutdown()


def _train_remote(a: dict[str, Any], cfg: dict[str, Any]) -> int:
    args = argparse.Namespace(**a)
    args.out = Path(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    return _train(args, cfg)


def _train(args: argparse.Namespace, cfg: dict[str, Any]) -> int:
    import torch

    out: Path = args.out
    torch.set_num_threads(int(cfg["torch_threads"]))
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    import ray

    own_ray = cfg["engine"] == "env-runners" and not ray.is_initialized()
    if own_ray:
        ray.init(
            address=args.address,
            include_dashboard=False,
            log_to_driver=False,
            num_cpus=None if args.address else max(1, int(cfg["num_env_runners"]) + 1),
            runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}},
        )
    agents, spaces = _agents(cfg["task"], cfg["env_config"])
    engine: Any = (VectorEngine if cfg["engine"] == "vector" else EnvRunnerEngine)(
        cfg, agents, spaces
    )
    state: dict[str, Any] = {"iteration": 0, "wall_s": 0.0}
    cks = _checkpoints(out)
    if args.resume or args.export_only:
        if not cks:
            raise CliError(f"{out}: no checkpoint to resume from")
        engine.restore(cks[-1])
        state = json.loads((cks[-1] / "state.json").read_text())
        if hasattr(engine, "env_steps"):
            engine.env_steps = int(state.get("env_steps", 0))
    if args.export_only:
        d = export(engine, cfg, spaces, out)
        print(f"exported {d}")
        engine.stop()
        if own_ray:
            ray.shutdown()
        return 0
    (out / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
    cur = Curriculum(
        cfg, _n_attributes(cfg["task"], cfg["env_config"]), state.get("curriculum")
    )
    engine.set_curriculum(cur.value())
    it = int(state["iteration"])
    total = args.iterations
    log = _Log(out, not args.no_progress, total, it)
    t_start = time.perf_counter()
    wall0 = float(state.get("wall_s", 0.0))
    last_ck = it
    row: dict[str, Any] = {}

    def checkpoint() -> None:
        p = out / CHECKPOINTS / f"iter_{it:06d}"
        tmp = p.with_name(p.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        engine.save(tmp)
        st = {
            "iteration": it,
            "env_steps": int(getattr(engine, "env_steps", 0)),
            "wall_s": wall0 + time.perf_counter() - t_start,
            "curriculum": cur.state(),
        }
        (tmp / "state.json").write_text(json.dumps(st, indent=2) + "\n")
        shutil.rmtree(p, ignore_errors=True)
        tmp.rename(p)
        for old in _checkpoints(out)[:-3]:  # keep the last three
            shutil.rmtree(old, ignore_errors=True)

    try:
        for _ in _iterations(total, it):
            t0 = time.perf_counter()
            stats = engine.train()
            it += 1
            raised = cur.update(it, stats["success_rate"])
            if raised:
                engine.set_curriculum(cur.value())
            row = {
                "iteration": it,
                **stats,
                "curriculum_mean": cur.mean if cur.enabled else 0.0,
                "iteration_s": time.perf_counter() - t0,
                "wall_s": wall0 + time.perf_counter() - t_start,
            }
            log.write(it, row)
            if it - last_ck >= args.checkpoint_every:
                checkpoint()
                last_ck = it
            if (
                args.time_limit is not None
                and time.perf_counter() - t_start > 60 * args.time_limit
            ):
                break
            if (
                args.stop_success is not None
                and (not cur.enabled or cur.mean >= cur.n_max)
                and stats["success_rate"] >= args.stop_success
            ):
                break
    except KeyboardInterrupt:
        print("interrupted: writing a checkpoint", file=sys.stderr)
    finally:
        log.close()
    if it != last_ck or not _checkpoints(out):
        checkpoint()
    d = export(engine, cfg, spaces, out)
    engine.stop()
    if own_ray:
        ray.shutdown()
    summary = {
        "iterations": it,
        "env_steps": row.get("env_steps"),
        "success_rate": row.get("success_rate"),
        "export": str(d),
    }
    if args.eval_episodes > 0:
        summary["by_iad"] = compare_static(d, args.eval_episodes)
        (out / "eval.json").write_text(
            json.dumps(strict_json(summary["by_iad"]), indent=2) + "\n"
        )
    print(json.dumps(strict_json(summary)))
    return 0


def _iterations(total: int | None, start: int) -> Iterator[int]:
    i = start
    while total is None or i < total:
        yield i
        i += 1
