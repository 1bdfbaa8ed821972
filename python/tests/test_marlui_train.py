"""`marlui train` / `marlui suggest` / `marlui.policy`: a short training smoke test (loss and
metrics move, checkpoint, resume, export), the exported policy against the torch module, and
bad command-line input (typed errors, no tracebacks).

The training tests need the train extra (``scripts/setup`` installs it); without it they skip,
except under CI (``CI=true``), where a missing dependency is a failure."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import marlui
import numpy as np
import pytest
from marlui import cli
from marlui.policy import MlpPolicy, PolicyLoadError, load_interface_policy, load_policy


def _need(module: str) -> None:
    if os.environ.get("CI") == "true":
        __import__(module)
    else:
        pytest.importorskip(module)


# A small network and batch: the smoke test is about the machinery, not the result.
SMALL = [
    "--num-envs", "64", "--rollout-cycles", "8", "--minibatch-size", "128",
    "--num-epochs", "2",
    "--user-hidden", "64,64", "--interface-hidden", "32,32", "--lr", "1e-3",
    "--no-progress", "--eval-episodes", "20",
]  # fmt: skip


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    _need("ray.rllib")
    _need("torch")
    out = tmp_path_factory.mktemp("train") / "run"
    rc = cli.main(["train", "--out", str(out), "--iterations", "3",
                   "--checkpoint-every", "2", "--seed", "3", *SMALL])  # fmt: skip
    assert rc == 0
    return out


def _rows(out: Path) -> list[dict]:
    return [
        json.loads(line) for line in (out / "progress.jsonl").read_text().splitlines()
    ]


def test_train_smoke_loss_and_metrics_move(run_dir: Path) -> None:
    rows = _rows(run_dir)
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    for agent in ("user", "interface"):
        losses = [r[f"{agent}/loss"] for r in rows]
        assert all(np.isfinite(losses)), losses
        assert len(set(losses)) == len(losses), f"{agent} loss did not change: {losses}"
    assert [r["env_steps"] for r in rows] == [1024, 2048, 3072]
    assert sum(r["episodes"] for r in rows) > 0
    rates = [r["success_rate"] for r in rows if r["success_rate"] is not None]
    assert rates and all(0 <= s <= 1 for s in rates)
    assert len({r["actions_per_episode"] for r in rows}) > 1
    assert all(r["curriculum_mean"] >= 1.0 for r in rows)
    cks = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert cks == ["iter_000002", "iter_000003"]
    assert (
        json.loads((run_dir / "checkpoints/iter_000003/state.json").read_text())[
            "iteration"
        ]
        == 3
    )
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["user_hidden"] == [64, 64] and cfg["gamma"] == 0.9
    ev = json.loads((run_dir / "eval.json").read_text())
    assert set(ev) == {"1", "2", "3", "4", "5"}
    assert set(ev["1"]) == {"trained", "static", "static_scripted_user"}
    assert ev["1"]["static_scripted_user"]["success_rate"] > 0.9


def test_export_matches_torch_and_onnx(run_dir: Path) -> None:
    _need("onnxruntime")
    import onnxruntime as ort
    import torch
    from ray.rllib.core.rl_module.rl_module import RLModule

    d = run_dir / "export"
    meta = json.loads((d / "meta.json").read_text())
    assert meta["task"] == "character_creation"
    assert meta["obs_dim"] == 142 and meta["action_nvec"] == [16, 16, 16]
    assert meta["network"]["interface"] == {"hidden": [32, 32], "activation": "relu"}
    pol = load_interface_policy(run_dir)
    env = marlui.vector_env("character_creation", 200)
    obs, _ = env.reset(seed=5)
    x = obs["interface"]
    acts = pol.act(x)
    assert acts.shape == (200, 3) and acts.dtype == np.int64
    assert env.single_action_spaces["interface"].contains(acts[0])
    assert ((acts >= 0) & (acts < 16)).all()
    # the same actions as the torch module of the last checkpoint (argmax per head)
    mod = RLModule.from_checkpoint(
        run_dir / "checkpoints/iter_000003/learner/rl_module/interface"
    )
    with torch.no_grad():
        logits = mod.forward_inference({"obs": torch.from_numpy(x)})[
            "action_dist_inputs"
        ]
    want = np.stack([h.argmax(1).numpy() for h in torch.split(logits, 16, dim=1)], 1)
    np.testing.assert_array_equal(acts, want)
    np.testing.assert_allclose(pol.logits(x), logits.numpy(), atol=1e-4)
    sess = ort.InferenceSession(str(d / "interface.onnx"))
    assert [i.name for i in sess.get_inputs()] == ["obs"]
    assert [o.name for o in sess.get_outputs()] == ["logits"]
    (onnx_logits,) = sess.run(None, {"obs": x})
    np.testing.assert_allclose(onnx_logits, logits.numpy(), atol=1e-4)
    # one observation → one action; the user policy too
    assert pol.act(x[0]).shape == (3,)
    user = load_policy(run_dir, "user")
    env.step({"interface": acts})
    ua = user.act(env.observe("user"))
    assert ua.shape == (200,) and ((ua >= 0) & (ua < 4)).all()


def test_resume_continues_the_iteration_count(run_dir: Path, tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "run"
    shutil.copytree(run_dir, out)
    assert cli.main(["train", "--out", str(out), "--resume", "--iterations", "5",
                     "--no-progress", "--eval-episodes", "0"]) == 0  # fmt: skip
    rows = _rows(out)
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4, 5]
    assert rows[3]["env_steps"] == 4096  # the step count carried on
    assert (out / "checkpoints/iter_000005/state.json").is_file()
    # the resumed policy is the checkpoint's, trained further: its weights changed
    a = np.load(run_dir / "export/interface.npz")
    b = np.load(out / "export/interface.npz")
    assert a["w0"].shape == b["w0"].shape and not np.array_equal(a["w0"], b["w0"])


def test_suggest_prints_the_slot_assignment(
    run_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import io

    env = marlui.parallel_env("character_creation")
    obs, _ = env.reset(seed=1)
    state = json.dumps({"obs": obs["interface"].tolist()})
    assert cli.main(["suggest", str(run_dir), "--state", state]) == 0
    ans = json.loads(capsys.readouterr().out)
    assert (
        ans["action"] == load_interface_policy(run_dir).act(obs["interface"]).tolist()
    )
    assert len(ans["slots"]) == 3
    for s, v in zip(ans["slots"], ans["action"], strict=True):
        assert (s["element"] is None) == (v == 0)
        assert isinstance(s["label"], str)
    monkeypatch.setattr("sys.stdin", io.StringIO(f"{state}\n[1, 2]\n\n{state}\n"))
    assert cli.main(["suggest", str(run_dir)]) == 1  # one bad line
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) == 3 and lines[0] == ans == lines[2]
    assert "142 values" in lines[1]["error"]


# ---------------------------------------------------------------------------------------
# bad input: typed errors, exit codes, no tracebacks (no training dependencies needed)


def _fails(
    argv: list[str], capsys: pytest.CaptureFixture[str], code: int, text: str
) -> None:
    assert cli.main(argv) == code
    err = capsys.readouterr().err
    assert text in err, err
    assert "Traceback" not in err


def test_cli_usage_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    _fails(["nonsense"], capsys, 2, "invalid choice")
    assert cli.main([]) == 2
    assert cli.main(["--help"]) == 0
    _fails(["suggest"], capsys, 2, "required")
    _fails(
        ["suggest", str(tmp_path / "none"), "--state", "[]"], capsys, 1, "no such run"
    )
    _fails(["suggest", str(tmp_path), "--state", "[]"], capsys, 1, "no exported policy")


def test_cli_missing_module_is_a_clear_error(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(cli.SUBCOMMANDS, "ghost", "marlui.no_such_module")
    _fails(["ghost"], capsys, 1, "not available in this install")


def test_train_bad_input(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    _need("ray.rllib")
    out = str(tmp_path / "r")
    _fails(["train"], capsys, 2, "--out")
    _fails(["train", "--out", out, "--task", "chess"], capsys, 2, "invalid choice")
    _fails(["train", "--out", out, "--iterations", "x"], capsys, 2, "invalid int")
    _fails(["train", "--out", out, "--iterations", "-1"], capsys, 1, "--iterations")
    _fails(["train", "--out", out, "--num-envs", "0"], capsys, 1, "--num-envs")
    _fails(["train", "--out", out, "--user-hidden", "5,a"], capsys, 2, "sizes")
    _fails(["train", "--out", out, "--env", "nope"], capsys, 1, "KEY=VALUE")
    _fails(["train", "--out", out, "--env", "no_such_key=1"], capsys, 1, "no_such_key")
    _fails(["train", "--out", out, "--resume"], capsys, 1, "nothing to resume")
    _fails(["train", "--out", out, "--lr", "-1"], capsys, 1, "--lr")


def test_train_refuses_to_overwrite_a_run(
    run_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _fails(["train", "--out", str(run_dir), "--iterations", "1"], capsys, 1, "--resume")


def test_policy_load_errors(tmp_path: Path) -> None:
    with pytest.raises(PolicyLoadError, match="no such run"):
        load_interface_policy(tmp_path / "missing")
    (tmp_path / "meta.json").write_text('{"format": 99}')
    with pytest.raises(PolicyLoadError, match="format"):
        load_interface_policy(tmp_path)
    (tmp_path / "meta.json").write_text("{not json")
    with pytest.raises(PolicyLoadError):
        load_interface_policy(tmp_path)
    w = [(np.zeros((4, 3), np.float32), np.zeros(3, np.float32))]
    with pytest.raises(PolicyLoadError, match="nvec"):
        MlpPolicy(w, "relu", {"kind": "multi_discrete", "nvec": [2, 2]})
    with pytest.raises(PolicyLoadError, match="fit"):
        MlpPolicy(
            [(np.zeros((4, 3)), np.zeros(2))], "relu", {"kind": "discrete", "n": 3}
        )
    pol = MlpPolicy(w, "relu", {"kind": "discrete", "n": 3})
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        pol.act(np.zeros((2, 5), np.float32))
    assert pol.act(np.zeros((2, 4), np.float32)).tolist() == [0, 0]


def test_defaults_are_the_thesis_networks() -> None:
    from marlui import train

    assert train.DEFAULTS["user_hidden"] == [512, 512, 512]
    assert train.DEFAULTS["interface_hidden"] == [256, 256]
    assert train.DEFAULTS["activation"] == "relu"
    assert train.DEFAULTS["curriculum_step"] == 0.01
    assert train.DEFAULTS["curriculum_threshold"] == 0.9
    assert train.DEFAULTS["curriculum_patience"] == 10


def test_curriculum_rule() -> None:
    from marlui.train import DEFAULTS, Curriculum

    c = Curriculum(DEFAULTS, n_max=5)
    assert c.value() == 1.0
    assert not c.update(5, 0.95)  # fewer than 10 iterations since the start
    assert c.update(10, 0.95) and c.mean == pytest.approx(1.01)
    assert not c.update(15, 0.99)  # 5 since the last raise
    assert not c.update(25, 0.90)  # not above 90 %
    assert c.update(25, 0.91) and c.mean == pytest.approx(1.02)
    c2 = Curriculum(DEFAULTS, 5, c.state())
    assert (c2.mean, c2.last_raise) == (c.mean, 25)
    off = Curriculum({**DEFAULTS, "curriculum": False}, 5)
    assert off.value() is None and not off.update(100, 1.0)


def test_rllib_multi_agent_env_is_turn_based() -> None:
    _need("ray.rllib")
    from marlui.rllib_env import MarluiMultiAgentEnv

    env = MarluiMultiAgentEnv({"task": "character_creation"})
    obs, _ = env.reset(seed=2)
    assert list(obs) == ["interface"]
    seen, steps = [], 0
    while True:
        (agent,) = obs
        seen.append(agent)
        obs, rew, term, trunc, info = env.step(
            {agent: env.action_spaces[agent].sample()}
        )
        steps += 1
        assert "__all__" in term and "__all__" in trunc
        if term["__all__"] or trunc["__all__"]:
            break
        # rewards for both agents when a cycle ends (after the user's turn)
        assert set(rew) == ({"interface", "user"} if agent == "user" else set())
    assert seen[:4] == ["interface", "user", "interface", "user"]
    # the last step: every agent's observation, reward and flags, and the episode metrics
    assert set(obs) == set(rew) == {"interface", "user"}
    assert info["user"]["episode"]["n_actions"] == steps // 2


def test_env_runners_engine_one_iteration(tmp_path: Path) -> None:
    _need("ray.rllib")
    out = tmp_path / "er"
    rc = cli.main(["train", "--out", str(out), "--engine", "env-runners",
                   "--iterations", "1", "--train-batch-size", "200", "--num-envs", "2",
                   "--minibatch-size", "100", "--num-epochs", "1", "--user-hidden", "16",
                   "--interface-hidden", "16", "--no-progress", "--eval-episodes", "0"])  # fmt: skip
    assert rc == 0
    (row,) = _rows(out)
    assert row["env_steps"] >= 200 and np.isfinite(row["user/loss"])
    assert (out / "checkpoints/iter_000001/state.json").is_file()
    assert load_interface_policy(out).act(np.zeros(142, np.float32)).shape == (3,)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    """A separate Ray cluster (`ray start --head`, its own process group), as a user's
    cluster would be: `--address` must reach it without code changes. Yields its address
    and its log directory."""
    _need("ray.rllib")
    import shutil
    import signal
    import subprocess
    import sys
    import time

    ray_bin = shutil.which("ray", path=str(Path(sys.executable).parent))
    assert ray_bin is not None
    port = _free_port()
    tmp = tmp_path_factory.mktemp("ray")
    log = (tmp / "head.log").open("w")
    head = subprocess.Popen(
        [ray_bin, "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
         "--include-dashboard=false", "--disable-usage-stats",
         f"--temp-dir={tmp / 'r'}"],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    address = f"127.0.0.1:{port}"
    try:
        import ray

        deadline = time.monotonic() + 90
        while True:  # the head is up once a driver can connect
            try:
                ray.init(address=address, log_to_driver=False)
                ray.shutdown()
                break
            except (ConnectionError, RuntimeError):
                if head.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError(
                        f"ray head did not start: {(tmp / 'head.log').read_text()}"
                    ) from None
                time.sleep(1)
        yield address, tmp / "r" / "session_latest" / "logs"
    finally:
        import ray

        ray.shutdown()  # no driver of this process may outlive the cluster
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
        log.close()


@pytest.mark.parametrize("engine", ["vector", "env-runners"])
def test_train_on_an_existing_ray_cluster(
    ray_cluster: tuple[str, Path], tmp_path: Path, engine: str
) -> None:
    address, logs = ray_cluster
    out = tmp_path / engine
    extra = (
        ["--train-batch-size", "200", "--num-envs", "2", "--num-env-runners", "1"]
        if engine == "env-runners"
        else ["--num-envs", "32"]
    )
    rc = cli.main(["train", "--out", str(out), "--engine", engine, "--address",
                   address, "--iterations", "1", "--minibatch-size", "64",
                   "--num-epochs", "1", "--user-hidden", "16", "--interface-hidden",
                   "16", "--no-progress", "--eval-episodes", "0", *extra])  # fmt: skip
    assert rc == 0
    (row,) = _rows(out)
    assert row["env_steps"] > 0 and np.isfinite(row["user/loss"])
    assert load_interface_policy(out).act(np.zeros(142, np.float32)).shape == (3,)
    # the cluster's own workers did the work: the training loop (vector) or the env
    # runners (env-runners) ran in processes that the cluster started and logged
    mark = "iter 1:" if engine == "vector" else "EnvRunner"
    worker_logs = "".join(p.read_text(errors="replace") for p in logs.glob("worker*"))
    assert mark in worker_logs
