"""`marlui sb3`: a short Stable-Baselines3 run per agent (files, the export in the format of
`marlui train` against the saved SB3 model and ONNX Runtime), `--resume`, `marlui evaluate`
on the run, and bad command-line input (typed errors, no tracebacks).

The training tests need stable-baselines3 (the train extra); without it they skip, except
under CI (``CI=true``), where a missing dependency is a failure."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from marlui import cli
from marlui.policy import load_interface_policy, load_policy


def _need(module: str) -> None:
    if os.environ.get("CI") == "true":
        __import__(module)
    else:
        pytest.importorskip(module)


# A small network and one rollout of 8 x 256 steps: the machinery, not the result.
SMALL = ["--hidden", "32,32", "--n-epochs", "2", "--seed", "3"]

META_KEYS = {
    "format", "task", "env_config", "agents", "obs_dim", "action_nvec", "network", "onnx",
}  # fmt: skip


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    _need("stable_baselines3")
    out = tmp_path_factory.mktemp("sb3") / "iface"
    rc = cli.main(["sb3", "--agent", "interface", "--out", str(out),
                   "--timesteps", "2048", *SMALL])  # fmt: skip
    assert rc == 0
    return out


def _rows(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "progress.jsonl").read_text().splitlines()]


def test_sb3_run_writes_model_export_and_logs(run_dir: Path) -> None:
    assert (run_dir / "sb3/model.zip").is_file()
    for f in ("interface.npz", "interface.onnx", "meta.json"):
        assert (run_dir / "export" / f).is_file(), f
    meta = json.loads((run_dir / "export/meta.json").read_text())
    assert META_KEYS <= set(meta)
    assert meta["format"] == 1 and meta["task"] == "character_creation"
    m = meta["agents"]["interface"]
    assert m["hidden"] == [32, 32] and m["activation"] == "relu"
    assert m["weights"] == "interface.npz" and m["onnx"] == "interface.onnx"
    assert m["action"] == {"kind": "multi_discrete", "nvec": meta["action_nvec"]}
    assert m["obs_dim"] == meta["obs_dim"]
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["agent"] == "interface" and cfg["gamma"] == 0.9
    assert cfg["hidden"] == [32, 32] and cfg["num_envs"] == 8
    assert cfg["vec"] == "batched"
    rows = _rows(run_dir)
    assert [r["env_steps"] for r in rows] == [2048]
    assert rows[0]["episodes"] > 0 and 0 <= rows[0]["success_rate"] <= 1
    assert rows[0]["actions_per_episode"] >= 1
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))


def test_sb3_export_loads_and_matches_the_sb3_model(run_dir: Path) -> None:
    import torch
    from marlui.sb3 import actor_logits
    from stable_baselines3 import PPO

    pol = load_interface_policy(run_dir)
    nvec = json.loads((run_dir / "export/meta.json").read_text())["action_nvec"]
    x = np.random.default_rng(1).random((50, pol.obs_dim), dtype=np.float32)
    a = pol.act(x)
    assert a.shape == (50, len(nvec)) and a.dtype == np.int64
    assert ((a >= 0) & (a < np.asarray(nvec))).all()
    assert pol.act(x[0]).shape == (len(nvec),)
    model = PPO.load(str(run_dir / "sb3/model.zip"), device="cpu")
    with torch.no_grad():
        ref = actor_logits(model.policy, torch.from_numpy(x)).numpy()
    assert np.abs(pol.logits(x) - ref).max() < 1e-4
    pred, _ = model.predict(x, deterministic=True)
    np.testing.assert_array_equal(pred, a)
    ort = pytest.importorskip("onnxruntime")
    sess = ort.InferenceSession(str(run_dir / "export/interface.onnx"))
    (out,) = sess.run(["logits"], {"obs": x})
    assert np.abs(out - ref).max() < 1e-4


def test_sb3_resume_continues(run_dir: Path, tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    out = tmp_path / "resumed"
    shutil.copytree(run_dir, out)
    before = PPO.load(str(out / "sb3/model.zip"), device="cpu").num_timesteps
    assert cli.main(["sb3", "--out", str(out), "--resume", "--timesteps", "2048"]) == 0
    after = PPO.load(str(out / "sb3/model.zip"), device="cpu").num_timesteps
    assert (before, after) == (2048, 4096)
    rows = _rows(out)
    assert [r["iteration"] for r in rows] == [1, 2]
    assert [r["env_steps"] for r in rows] == [2048, 4096]
    meta = json.loads((out / "export/meta.json").read_text())
    assert meta["trainer"]["timesteps"] == 4096
    # the settings of the run stay; a different network is refused
    rc = cli.main(["sb3", "--out", str(out), "--resume", "--hidden", "64,64"])
    assert rc == 1


def test_sb3_evaluate_runs_on_the_export(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = cli.main(["evaluate", str(run_dir), "--users", "scripted",
                   "--interfaces", "trained,static", "--episodes", "20",
                   "--no-plots", "--out", str(tmp_path / "ev")])  # fmt: skip
    assert rc == 0
    res = json.loads((tmp_path / "ev/evaluation.json").read_text())
    assert {r["interface"] for r in res["rows"]} == {"trained", "static"}
    assert "| trained |" in capsys.readouterr().out


def test_sb3_user_agent(tmp_path: Path) -> None:
    _need("stable_baselines3")
    out = tmp_path / "user"
    rc = cli.main(["sb3", "--agent", "user", "--interface-policy", "oracle",
                   "--out", str(out), "--timesteps", "256", "--num-envs", "2",
                   "--n-steps", "128", *SMALL])  # fmt: skip
    assert rc == 0
    meta = json.loads((out / "export/meta.json").read_text())
    assert set(meta["agents"]) == {"user"} and META_KEYS <= set(meta)
    assert not (out / "export/interface.onnx").exists()
    pol = load_policy(out, "user")
    a = pol.act(np.zeros((5, pol.obs_dim), np.float32))
    assert (
        a.shape == (5,)
        and ((a >= 0) & (a < meta["agents"]["user"]["action"]["n"])).all()
    )
    assert json.loads((out / "config.json").read_text())["hidden"] == [32, 32]


@pytest.mark.parametrize(
    ("argv", "code", "msg"),
    [
        (["--agent", "bogus"], 2, "invalid choice"),
        (
            ["--agent", "interface", "--timesteps", "0"],
            1,
            "--timesteps must be at least 1",
        ),
        (["--agent", "interface", "--env", "bogus_key=1"], 1, "bogus_key"),
        (["--agent", "interface", "--env", "noequals"], 1, "KEY=VALUE"),
        (["--agent", "interface", "--num-envs", "0"], 1, "--num-envs"),
        (["--agent", "interface", "--time-limit", "-1"], 1, "--time-limit"),
        (["--agent", "interface", "--interface-policy", "oracle"], 1, "--agent user"),
        (["--agent", "user", "--hidden", "0,4"], 2, "positive"),
        ([], 1, "--agent is required"),
        (["--resume"], 1, "nothing to resume"),
    ],
)
def test_sb3_bad_input(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    code: int,
    msg: str,
) -> None:
    out = tmp_path / "bad"
    assert cli.main(["sb3", "--out", str(out), *argv]) == code
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err
    assert not (out / "sb3").exists()


def test_sb3_existing_run_is_not_overwritten(run_dir: Path) -> None:
    assert cli.main(["sb3", "--agent", "interface", "--out", str(run_dir)]) == 1


def test_sb3_without_the_dependency_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    out = tmp_path / "r"
    assert cli.main(["sb3", "--agent", "interface", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "stable_baselines3" in err and "[train]" in err and "Traceback" not in err


def test_sb3_export_only_rewrites_the_export(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    shutil.copytree(run_dir, out)
    shutil.rmtree(out / "export")
    assert cli.main(["sb3", "--out", str(out), "--export-only"]) == 0
    with (
        np.load(out / "export/interface.npz") as a,
        np.load(run_dir / "export/interface.npz") as b,
    ):
        assert a.files == b.files
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])
    assert cli.main(["sb3", "--out", str(tmp_path / "none"), "--export-only"]) == 1


def test_sb3_vec_dummy_is_kept_for_comparison(tmp_path: Path) -> None:
    _need("stable_baselines3")
    out = tmp_path / "dummy"
    rc = cli.main(["sb3", "--agent", "user", "--vec", "dummy", "--out", str(out),
                   "--timesteps", "512", "--n-steps", "64", "--batch-size", "128",
                   *SMALL])  # fmt: skip
    assert rc == 0
    assert json.loads((out / "config.json").read_text())["vec"] == "dummy"
    (row,) = _rows(out)
    assert row["env_steps"] == 512 and row["episodes"] > 0
