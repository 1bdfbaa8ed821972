"""Train one agent with Stable-Baselines3 PPO against a fixed partner (needs stable-baselines3).

A second, lighter training path next to ``marlui train`` (RLlib, both agents at once): one
agent learns on a Gymnasium single-agent view of the same environments, the other is fixed.

* ``--agent interface``: ``marlui.interface_env``, the interface learns with the
  environment's scripted user (optimal for the UI it sees).
* ``--agent user``: ``marlui.user_env``, the user learns against a fixed interface
  (``--interface-policy`` static, random or oracle).

SB3's ``PPO("MlpPolicy")`` over ``--num-envs`` copies, by default in
``marlui.sb3_vecenv.BatchedVecEnv`` (``--vec batched``: every environment in a few batched
Rust calls per step, the fixed partner's turns included) or, with ``--vec dummy``, in SB3's
``DummyVecEnv`` of single-agent Gymnasium views with ``Monitor`` (one Python env per copy),
ReLU networks with separate policy and value nets of ``--hidden`` sizes (the thesis's by
default), gamma 0.9 as the RLlib path, torch at one thread. RUN_DIR gets ``config.json``
(the settings; ``--resume`` reads them back), ``sb3/model.zip`` (the SB3 model; ``--resume``
continues it), ``progress.jsonl`` (one line per rollout: success rate and actions per episode
from the environments' info at episode end, SB3's losses), ``tb/`` (the same as TensorBoard
scalars, through tensorboardX) and ``export/`` in the format of ``marlui train`` (see
``marlui.policy``), so ``marlui suggest``, ``marlui serve`` and ``marlui evaluate`` read it
(``--export-only`` rewrites it from ``model.zip``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from marlui import _native
from marlui.cli import CliError, env_settings, layer_sizes

AGENTS = ("interface", "user")
#: the task names, as the native module defines them (`marlui-env`'s `TASKS`)
TASKS = tuple(_native.tasks())
INTERFACE_POLICIES = ("static", "random", "oracle")
VEC_KINDS = ("batched", "dummy")
MODEL = "sb3/model.zip"

#: the thesis's network sizes (interface 2 x 256 ReLU, user 3 x 512 ReLU)
HIDDEN = {"interface": [256, 256], "user": [512, 512, 512]}

#: every setting with its default; ``config.json`` holds the resolved values of a run
DEFAULTS: dict[str, Any] = {
    "agent": None,
    "task": "character_creation",
    "interface_policy": "static",
    "env_config": {},
    "seed": 0,
    "num_envs": 8,
    "vec": "batched",  # batched (marlui.sb3_vecenv.BatchedVecEnv) or dummy (DummyVecEnv)
    "hidden": None,  # HIDDEN[agent]
    "activation": "relu",
    # PPO (SB3 names); gamma and lambda as the RLlib path (python/README.md "Training")
    "gamma": 0.9,
    "gae_lambda": 0.95,
    "learning_rate": 1e-3,
    "n_steps": 256,  # per environment: 8 x 256 = 2048 samples per rollout
    "batch_size": 256,
    "n_epochs": 8,
    "clip_range": 0.2,
    "vf_coef": 0.5,
    "ent_coef": None,  # interface 0.001, user 0.02 (the RLlib path's)
    "max_grad_norm": 10.0,
    # initial logit bias of the interface's action 0 per head (start near the static UI,
    # as the RLlib path's --interface-prior)
    "interface_prior": 4.0,
    "torch_threads": 1,
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``marlui sb3`` options."""
    p.add_argument(
        "--agent",
        choices=AGENTS,
        default=None,
        help="the agent that learns (required for a new run)",
    )
    p.add_argument(
        "--out", required=True, type=Path, metavar="RUN_DIR", help="run directory"
    )
    p.add_argument(
        "--task", choices=TASKS, default=None, help="task (default character_creation)"
    )
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        metavar="N",
        help="train N environment steps (more on --resume)",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="MIN",
        help="stop after MIN minutes of wall time (save + export first)",
    )
    p.add_argument(
        "--interface-policy",
        choices=INTERFACE_POLICIES,
        default=None,
        help="--agent user: the fixed interface (default static)",
    )
    p.add_argument(
        "--num-envs", type=int, default=None, metavar="K", help="environments (8)"
    )
    p.add_argument(
        "--vec",
        choices=VEC_KINDS,
        default=None,
        help="vectorisation: batched (one batched Rust call per turn, default) or dummy "
        "(SB3's DummyVecEnv of single-agent views, for comparison)",
    )
    p.add_argument("--seed", type=int, default=None, help="seed (default 0)")
    p.add_argument(
        "--hidden",
        type=layer_sizes,
        default=None,
        metavar="256,256",
        help="hidden layers of the policy and of the value net "
        "(default interface 256,256, user 512,512,512)",
    )
    p.add_argument("--lr", type=float, default=None, help="learning rate (1e-3)")
    p.add_argument(
        "--n-steps", type=int, default=None, help="steps per env per rollout (256)"
    )
    p.add_argument("--batch-size", type=int, default=None, help="minibatch (256)")
    p.add_argument("--n-epochs", type=int, default=None, help="epochs per update (8)")
    p.add_argument(
        "--ent-coef",
        type=float,
        default=None,
        help="entropy coefficient (interface 0.001, user 0.02)",
    )
    p.add_argument(
        "--interface-prior",
        type=float,
        default=None,
        metavar="BIAS",
        help="initial logit bias of the interface's action 0 (4; 0 = uniform)",
    )
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="environment setting (crates/marlui-env/README.md), repeatable",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue RUN_DIR/sb3/model.zip"
    )
    p.add_argument(
        "--export-only",
        action="store_true",
        help="write RUN_DIR/export from RUN_DIR/sb3/model.zip and stop",
    )


def settings(args: argparse.Namespace) -> dict[str, Any]:
    """The run's settings: ``config.json`` when resuming, else defaults + options;
    validated (a ``CliError`` names the bad option)."""
    out: Path = args.out
    cfg_file = out / "config.json"
    if args.resume or args.export_only:
        if not cfg_file.is_file() or not (out / MODEL).is_file():
            raise CliError(f"{out}: nothing to resume (no config.json or {MODEL})")
        cfg = {**DEFAULTS, **json.loads(cfg_file.read_text())}
        fixed = {
            "agent": args.agent,
            "task": args.task,
            "hidden": args.hidden,
            "interface_policy": args.interface_policy,
        }
        changed = [k for k, v in fixed.items() if v is not None and v != cfg[k]]
        if changed:
            raise CliError(
                f"--{', --'.join(k.replace('_', '-') for k in changed)} cannot change on "
                f"--resume (the run has {', '.join(f'{k}={cfg[k]}' for k in changed)})"
            )
    else:
        if (out / MODEL).exists():
            raise CliError(f"{out} already holds a run; use --resume or another --out")
        if args.agent is None:
            raise CliError("--agent is required (interface or user)")
        cfg = json.loads(json.dumps(DEFAULTS))
        cfg["agent"] = args.agent
        if args.interface_policy is not None and args.agent != "user":
            raise CliError("--interface-policy applies to --agent user only")
        over0 = {
            "task": args.task,
            "hidden": args.hidden,
            "interface_policy": args.interface_policy,
        }
        cfg.update({k: v for k, v in over0.items() if v is not None})
        if cfg["hidden"] is None:
            cfg["hidden"] = list(HIDDEN[cfg["agent"]])
        if cfg["ent_coef"] is None:
            cfg["ent_coef"] = 0.001 if cfg["agent"] == "interface" else 0.02
        if cfg["agent"] != "user":
            cfg["interface_policy"] = None
    over = {
        "seed": args.seed,
        "num_envs": args.num_envs,
        "vec": args.vec,
        "learning_rate": args.lr,
        "n_steps": args.n_steps,
        "batch_size": args.batch_size,
        "n_epochs": args.n_epochs,
        "ent_coef": args.ent_coef,
        "interface_prior": args.interface_prior,
    }
    cfg.update({k: v for k, v in over.items() if v is not None})
    env_cfg = dict(cfg["env_config"])
    env_cfg.update(env_settings(args.env))
    cfg["env_config"] = env_cfg
    if args.timesteps is not None and args.timesteps < 1:
        raise CliError(f"--timesteps must be at least 1, got {args.timesteps}")
    if args.time_limit is not None and not args.time_limit > 0:
        raise CliError(f"--time-limit must be > 0 minutes, got {args.time_limit}")
    if not 1 <= int(cfg["num_envs"]) <= 1024:
        raise CliError(f"--num-envs must be in 1..1024, got {cfg['num_envs']}")
    for k in ("n_steps", "n_epochs"):
        if int(cfg[k]) < 1:
            raise CliError(f"--{k.replace('_', '-')} must be at least 1, got {cfg[k]}")
    if int(cfg["batch_size"]) < 2:
        raise CliError(f"--batch-size must be at least 2, got {cfg['batch_size']}")
    if int(cfg["n_steps"]) * int(cfg["num_envs"]) < 2:
        raise CliError("--n-steps × --num-envs must be at least 2 (SB3's PPO)")
    if not cfg["learning_rate"] > 0:
        raise CliError(f"--lr must be > 0, got {cfg['learning_rate']}")
    if not cfg["ent_coef"] >= 0:
        raise CliError(f"--ent-coef must be >= 0, got {cfg['ent_coef']}")
    if not math.isfinite(float(cfg["interface_prior"])):
        raise CliError("--interface-prior must be a finite number")
    reserved = {"render_mode", "render_size", "task", "interface_policy"} & set(env_cfg)
    if reserved:
        raise CliError(f"--env: {', '.join(sorted(reserved))} is not an env setting")
    # Validate the environment settings now (a typed ValueError naming the key).
    from marlui import _native

    _native.Env(cfg["task"], dict(env_cfg))
    return cfg


# --------------------------------------------------------------------------------------
# Environments and model


def make_env(cfg: dict[str, Any], n: int, seed: int) -> Any:
    """``n`` copies of the agent's single-agent view: with ``cfg["vec"] == "batched"`` a
    ``marlui.sb3_vecenv.BatchedVecEnv`` seeded ``seed`` (environment ``i`` from ``(seed,
    i)``), with ``"dummy"`` SB3's ``DummyVecEnv`` (with SB3's ``Monitor``), seeded ``seed,
    seed + 1, …``."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    import marlui

    if cfg.get("vec", "batched") == "batched":
        from marlui.sb3_vecenv import batched_env

        return batched_env(
            cfg["agent"],
            cfg["task"],
            n,
            cfg.get("interface_policy") or "static",
            seed=seed,
            config=dict(cfg["env_config"]),
        )

    if cfg["agent"] == "interface":
        fn: Any = marlui.interface_env
        kwargs = {"task": cfg["task"], **cfg["env_config"]}
    else:
        fn = marlui.user_env
        kwargs = {
            "task": cfg["task"],
            "interface_policy": cfg["interface_policy"],
            **cfg["env_config"],
        }
    return make_vec_env(
        fn, n_envs=n, seed=seed, env_kwargs=kwargs, vec_env_cls=DummyVecEnv
    )


def new_model(cfg: dict[str, Any], venv: Any) -> Any:
    """A fresh SB3 ``PPO("MlpPolicy")`` with the run's settings."""
    import torch
    from stable_baselines3 import PPO

    hidden = [int(h) for h in cfg["hidden"]]
    model = PPO(
        "MlpPolicy",
        venv,
        learning_rate=float(cfg["learning_rate"]),
        n_steps=int(cfg["n_steps"]),
        batch_size=int(cfg["batch_size"]),
        n_epochs=int(cfg["n_epochs"]),
        gamma=float(cfg["gamma"]),
        gae_lambda=float(cfg["gae_lambda"]),
        clip_range=float(cfg["clip_range"]),
        ent_coef=float(cfg["ent_coef"]),
        vf_coef=float(cfg["vf_coef"]),
        max_grad_norm=float(cfg["max_grad_norm"]),
        policy_kwargs={
            "net_arch": {"pi": hidden, "vf": hidden},
            "activation_fn": torch.nn.ReLU,
        },
        seed=int(cfg["seed"]),
        device="cpu",
        verbose=0,
    )
    if cfg["agent"] == "interface" and float(cfg["interface_prior"]):
        nvec = [int(n) for n in venv.action_space.nvec]
        with torch.no_grad():
            start = 0
            for n in nvec:
                model.policy.action_net.bias[start] += float(cfg["interface_prior"])
                start += n
    return model


def actor_logits(policy: Any, obs: Any) -> Any:
    """The raw logits of an SB3 ``ActorCriticPolicy`` (the action distribution's inputs):
    features → ``mlp_extractor`` policy net → ``action_net``."""
    feats = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(feats))


# --------------------------------------------------------------------------------------
# Logging: SB3's logger with one writer for progress.jsonl, TensorBoard and a line


def _writer(out: Path, start_wall: float, t0: float, rollouts: int) -> Any:
    from stable_baselines3.common.logger import KVWriter

    class Writer(KVWriter):
        """SB3 key/values per rollout → ``progress.jsonl``, ``tb/`` and one stdout line."""

        def __init__(self) -> None:
            self.rollouts = rollouts
            self.jsonl = (out / "progress.jsonl").open("a")
            self.tb: Any = None
            try:
                from tensorboardX import SummaryWriter

                self.tb = SummaryWriter(str(out / "tb"))
            except ImportError:  # pragma: no cover - tensorboardX is in the train extra
                pass

        def write(
            self,
            key_values: dict[str, Any],
            key_excluded: dict[str, Any],
            step: int = 0,
        ) -> None:
            row: dict[str, Any] = {
                "env_steps": int(step),
                "wall_s": start_wall + time.perf_counter() - t0,
            }
            for k, v in sorted(key_values.items()):
                if isinstance(v, (bool, np.bool_)):
                    v = bool(v)
                elif isinstance(v, (int, np.integer)):
                    v = int(v)
                elif isinstance(v, (float, np.floating)):
                    v = float(v) if math.isfinite(float(v)) else None
                else:
                    continue
                row[k] = v
                if self.tb is not None and v is not None:
                    self.tb.add_scalar(k, v, step)
            for short in ("success_rate", "actions_per_episode", "episodes"):
                row[short] = row.get(f"marlui/{short}")
            self.rollouts += 1
            row["iteration"] = self.rollouts
            self.jsonl.write(json.dumps(row) + "\n")
            self.jsonl.flush()
            if self.tb is not None:
                self.tb.flush()
            s, a = row["success_rate"], row["actions_per_episode"]
            print(
                f"rollout {row['iteration']}: success "
                f"{'-' if s is None else f'{s:.3f}'}  actions/ep "
                f"{'-' if a is None else f'{a:.2f}'}  episodes {row['episodes'] or 0}"
                f"  steps {step:,}  ({row['wall_s']:.0f} s)",
                flush=True,
            )

        def close(self) -> None:
            self.jsonl.close()
            if self.tb is not None:
                self.tb.close()

    return Writer()


def _callback(time_limit_s: float | None) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class Stats(BaseCallback):
        """Success rate and actions per episode from the info at episode end; stops the
        rollout once the time limit is up."""

        def __init__(self) -> None:
            super().__init__()
            self.t0 = time.perf_counter()
            self.success: list[float] = []
            self.actions: list[float] = []

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done:
                    self.success.append(float(bool(info.get("success", False))))
                    self.actions.append(float(info.get("n_actions", math.nan)))
            return time_limit_s is None or time.perf_counter() - self.t0 < time_limit_s

        def _on_rollout_end(self) -> None:
            n = len(self.success)
            self.logger.record("marlui/episodes", n)
            self.logger.record(
                "marlui/success_rate", float(np.mean(self.success)) if n else math.nan
            )
            self.logger.record(
                "marlui/actions_per_episode",
                float(np.mean(self.actions)) if n else math.nan,
            )
            self.success.clear()
            self.actions.clear()

    return Stats()


# --------------------------------------------------------------------------------------
# Export (the format of `marlui train`, see marlui.policy)


def export(model: Any, cfg: dict[str, Any], out: Path) -> Path:
    """Writes ``out/export`` (``marlui.export``): the trained agent's actor, the
    ``mlp_extractor`` policy net then ``action_net``."""
    from marlui.export import ActorExport, action_meta, linear_layers, write_export

    agent = str(cfg["agent"])
    policy = model.policy
    policy.set_training_mode(False)
    actor = ActorExport(
        layers=linear_layers([policy.mlp_extractor.policy_net, policy.action_net]),
        obs_dim=int(model.observation_space.shape[0]),
        action=action_meta(model.action_space),
        hidden=[int(h) for h in cfg["hidden"]],
        activation=cfg["activation"],
        logits=lambda obs: actor_logits(policy, obs),
        module=policy,
    )
    trainer = {
        "name": "stable-baselines3",
        "agent": agent,
        "interface_policy": cfg.get("interface_policy"),
        "timesteps": int(model.num_timesteps),
    }
    return write_export(
        out, cfg["task"], cfg["env_config"], {agent: actor}, {"trainer": trainer}
    )


# --------------------------------------------------------------------------------------
# The run


def run(args: argparse.Namespace) -> int:
    """``marlui sb3``."""
    cfg = settings(args)
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.logger import Logger
    except ModuleNotFoundError as e:
        raise CliError(
            f"needs the Python package '{e.name}'; install it with: "
            'pip install "./python[train]"'
        ) from None

    torch.set_num_threads(int(cfg["torch_threads"]))
    out: Path = args.out
    if args.export_only:
        d = export(PPO.load(str(out / MODEL), device="cpu"), cfg, out)
        print(f"exported {d}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    state_file = out / "sb3" / "state.json"
    state: dict[str, Any] = {"wall_s": 0.0}
    if args.resume:
        if state_file.is_file():
            state = json.loads(state_file.read_text())
        # Loading with the new environments rebuilds the rollout buffer for their number;
        # the keyword arguments replace the saved hyperparameters with the settings.
        seed = int(cfg["seed"]) + int(state.get("timesteps", 0))  # fresh episodes
        model = PPO.load(
            str(out / MODEL),
            env=make_env(cfg, int(cfg["num_envs"]), seed),
            device="cpu",
            learning_rate=float(cfg["learning_rate"]),
            n_steps=int(cfg["n_steps"]),
            batch_size=int(cfg["batch_size"]),
            n_epochs=int(cfg["n_epochs"]),
            ent_coef=float(cfg["ent_coef"]),
        )
    else:
        venv = make_env(cfg, int(cfg["num_envs"]), int(cfg["seed"]))
        model = new_model(cfg, venv)
    (out / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
    t0 = time.perf_counter()
    wall0 = float(state.get("wall_s", 0.0))
    writer = _writer(out, wall0, t0, int(state.get("rollouts", 0)))
    model.set_logger(Logger(folder=str(out), output_formats=[writer]))
    limit_s = None if args.time_limit is None else 60 * float(args.time_limit)
    steps = args.timesteps if args.timesteps is not None else 2**62
    start_steps = int(model.num_timesteps)
    try:
        model.learn(
            total_timesteps=int(steps),
            callback=_callback(limit_s),
            log_interval=1,
            reset_num_timesteps=False,
            progress_bar=False,
        )
    except KeyboardInterrupt:
        print("interrupted: saving the model", file=sys.stderr)
    finally:
        writer.close()
    wall = wall0 + time.perf_counter() - t0
    (out / "sb3").mkdir(exist_ok=True)
    model.save(str(out / MODEL))
    state = {
        "timesteps": int(model.num_timesteps),
        "rollouts": writer.rollouts,
        "wall_s": wall,
    }
    state_file.write_text(json.dumps(state, indent=2) + "\n")
    d = export(model, cfg, out)
    model.get_env().close()
    print(
        json.dumps(
            {
                "agent": cfg["agent"],
                "timesteps": int(model.num_timesteps),
                "this_run": int(model.num_timesteps) - start_steps,
                "wall_s": round(wall, 1),
                "model": str(out / MODEL),
                "export": str(d),
            }
        )
    )
    return 0
