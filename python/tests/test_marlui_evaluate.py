"""`marlui evaluate`, the SVM baseline (`marlui.svm`) and the plots (`marlui.plots`).

The runs here are hand-made exports (``meta.json`` + weights, the format of
``marlui.policy``), not trained ones, so that each result is known: an interface whose bias
always keeps the static layout must score exactly as the static interface, the goal oracle
with the scripted user takes exactly IAD actions, the static interface at IAD 5 exactly 9.
The SVM needs scikit-learn and the plots matplotlib (the train extra): without them those
tests skip, except under CI (``CI=true``), where a missing dependency is a failure."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from marlui import _native, cli
from marlui.evaluate import evaluate


def _need(module: str) -> None:
    if os.environ.get("CI") == "true":
        __import__(module)
    else:
        pytest.importorskip(module)


def fake_run(
    out: Path, env_config: dict[str, Any] | None = None, user_slot: int = 0
) -> Path:
    """A run directory whose interface always chooses action 0 (the static page's item) and
    whose user always clicks ``user_slot``: one linear layer each, zero weights, a bias."""
    cfg = dict(env_config or {})
    env = _native.Env("character_creation", cfg)
    d = out / "export"
    d.mkdir(parents=True)
    _, nvec = env.action_space_spec("interface")
    nvec = [int(n) for n in nvec]
    agents = {}
    for agent, n_out, bias_at in (
        ("interface", sum(nvec), np.cumsum([0, *nvec[:-1]])),
        ("user", int(env.n_slots), [user_slot]),
    ):
        dim = int(env.obs_dim(agent))
        b = np.zeros(n_out, np.float32)
        b[list(bias_at)] = 5.0
        np.savez(d / f"{agent}.npz", w0=np.zeros((dim, n_out), np.float32), b0=b)
        action = (
            {"kind": "multi_discrete", "nvec": nvec}
            if agent == "interface"
            else {"kind": "discrete", "n": int(env.n_slots)}
        )
        agents[agent] = {
            "obs_dim": dim,
            "action": action,
            "hidden": [],
            "activation": "relu",
            "weights": f"{agent}.npz",
        }
    meta = {
        "format": 1,
        "task": "character_creation",
        "env_config": cfg,
        "action_nvec": nvec,
        "agents": agents,
    }
    (d / "meta.json").write_text(json.dumps(meta))
    return out


def _by(rows: list[dict], **kw: Any) -> dict[int, dict]:
    return {r["iad"]: r for r in rows if all(r[k] == v for k, v in kw.items())}


def test_reference_interfaces_give_the_known_counts(tmp_path: Path) -> None:
    run = fake_run(tmp_path / "run", {"endpoint_noise": False})
    res = evaluate(
        run, 40, ["trained", "static", "oracle", "random"], ["scripted"], None, 7,
        300, [], {}, log=lambda s: None,
    )  # fmt: skip
    oracle = _by(res["rows"], interface="oracle")
    static = _by(res["rows"], interface="static")
    trained = _by(res["rows"], interface="trained")
    rand = _by(res["rows"], interface="random")
    assert sorted(oracle) == [1, 2, 3, 4, 5]
    for k in range(1, 6):
        assert oracle[k]["success_rate"] == 1.0
        assert oracle[k]["actions"] == k and oracle[k]["actions_sd"] == 0.0
        # same seeds, same actions: the always-static policy is the static interface
        for key in ("actions", "actions_sd", "success_rate", "task_time"):
            assert trained[k][key] == static[k][key]
        assert static[k]["success_rate"] == 1.0
        assert static[k]["actions"] >= oracle[k]["actions"]
        assert rand[k]["episodes"] == 40
    # IAD 5: every attribute differs, the scripted user pages through all five pages
    assert static[5]["actions"] == 9.0 and static[5]["actions_sd"] == 0.0
    assert static[3]["actions"] > oracle[3]["actions"]
    assert res["timing"]["episodes"] == 4 * 5 * 40


def test_trained_user_path_and_the_click_limit(tmp_path: Path) -> None:
    # a user that always clicks "Next" (the last slot) never changes an attribute
    env = _native.Env("character_creation", {})
    run = fake_run(tmp_path / "run", user_slot=int(env.n_slots) - 1)
    res = evaluate(
        run, 16, ["static"], ["trained"], [2], 1, 300, [], {}, log=lambda s: None
    )
    (row,) = res["rows"]
    assert row["success_rate"] == 0.0
    assert row["actions"] == float(env.max_steps)  # truncated at the click limit


def test_svm_learns_the_next_item_beyond_the_page_shown(tmp_path: Path) -> None:
    _need("sklearn")
    from marlui import svm

    data = svm.simulate_static_interactions({}, None, samples=600, seed=3)
    assert len(data) == 600 and data.x.shape == (600, 142)
    assert data.y.min() >= 0 and data.y.max() < 15  # items, never "Next"
    model = svm.SvmInterface.fit(data, seed=3)
    test = svm.simulate_static_interactions({}, None, samples=600, seed=4)
    a = model.act(test.x)
    assert a.shape == (600, 3) and a.min() >= 1 and a.max() <= 15  # item + 1 per slot
    assert all(len(set(row)) == 3 for row in a.tolist())  # three different items
    hit = ((a - 1) == test.y[:, None]).any(axis=1).mean()
    # Repeating the page the static UI shows (m = observation[17:62], item-major) finds
    # the next item only when no paging comes first; the SVM must do clearly better.
    shown = test.x[:, 17:62].reshape(-1, 15, 3).max(axis=2)
    page = shown[np.arange(600), test.y].mean()
    assert hit > page + 0.15, (hit, page)
    assert abs(model.info["test_top3_accuracy"] - hit) < 0.15
    run = fake_run(tmp_path / "run")
    res = evaluate(
        run, 50, ["svm"], ["scripted"], [2], 5, 300, [], {}, log=lambda s: None
    )
    (row,) = res["rows"]
    assert res["svm"]["scripted"]["samples"] == 300
    assert 1.0 <= row["actions"] <= 30.0 and row["success_rate"] > 0.0


def _click(
    session: str, episode: int, element: int, obs: list[float], **kw: Any
) -> str:
    rec = {
        "v": 1, "type": "click", "task": "character_creation", "interface": "static",
        "session": session, "episode": episode, "element": element, "obs": obs, **kw,
    }  # fmt: skip
    return json.dumps(rec)


def test_interaction_log_labels_each_ui_with_the_next_item(tmp_path: Path) -> None:
    from marlui import svm

    o = [[float(i)] * 4 for i in range(6)]
    nxt = 15  # "Next"
    lines = [
        _click("a", 1, nxt, o[0]),
        _click("b", 1, 7, o[1]),  # another session's episode in between
        _click("a", 1, nxt, o[2]),
        _click("a", 1, 4, o[3]),
        json.dumps({"v": 1, "type": "episode", "task": "character_creation"}),
        _click("a", 1, 9, o[4], interface="trained"),  # not the static interface
        _click("a", 2, nxt, o[5]),  # never followed by an item: no label
        "",
    ]
    p = tmp_path / "log.jsonl"
    p.write_text("\n".join(lines))
    d = svm.read_interaction_log(p, obs_dim=4, n_items=15)
    assert d.y.tolist() == [7, 4, 4, 4]
    assert d.x[:, 0].tolist() == [1.0, 0.0, 2.0, 3.0]
    p.write_text(lines[0] + "\n{oops\n")
    with pytest.raises(svm.SvmDataError, match=r"log.jsonl:2: not JSON"):
        svm.read_interaction_log(p, 4, 15)
    p.write_text(_click("a", 1, 3, [0.0, 1.0]))
    with pytest.raises(svm.SvmDataError, match=r":1: 'obs' must be a list of 4"):
        svm.read_interaction_log(p, 4, 15)
    p.write_text(_click("a", 1, "x", [0.0] * 4))  # type: ignore[arg-type]
    with pytest.raises(svm.SvmDataError, match="'element' must be an integer"):
        svm.read_interaction_log(p, 4, 15)
    with pytest.raises(svm.SvmDataError, match="only 'character_creation'"):
        svm.read_interaction_log(p, 4, 15, task="photo_menu")


def test_cli_writes_tables_json_and_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _need("sklearn")
    _need("matplotlib")
    run = fake_run(tmp_path / "run", {"goal_fraction": 0.5})
    progress = [
        {"iteration": i, "wall_s": 6.0 * i, "success_rate": min(1.0, 0.2 * i),
         "actions_per_episode": 10.0 - i, "curriculum_mean": 1.0 + 0.01 * i}
        for i in range(1, 6)
    ]  # fmt: skip
    (run / "progress.jsonl").write_text(
        "\n".join(json.dumps(r) for r in progress) + "\n{partial"
    )
    rc = cli.main(
        ["evaluate", str(run), "--episodes", "30", "--svm-samples", "200",
         "--iad", "1,3", "--users", "scripted"]
    )  # fmt: skip
    assert rc == 0
    out = run / "evaluation"
    res = json.loads((out / "evaluation.json").read_text())
    # a run trained on half of the goals is also evaluated on the other half
    assert {r["goals"] for r in res["rows"]} == {"seen", "unseen"}
    assert {r["iad"] for r in res["rows"]} == {1, 3}
    assert len(res["rows"]) == 2 * 5 * 2  # goals × interfaces × IADs
    md = (out / "evaluation.md").read_text()
    assert "## Scripted user, unseen goals" in md and "| svm |" in md
    for png in ("training.png", "actions_by_iad.png", "generalisation.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| oracle |" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--episodes", "0"], "--episodes must be at least 1"),
        (["--interfaces", "static,bogus"], "--interfaces: expected"),
        (["--users", ""], "--users: expected"),
        (["--iad", "1,x"], "--iad: expected integers"),
        (["--iad", "9"], "--iad: values must be in 1..5"),
        (["--env", "novalue"], "--env expects KEY=VALUE"),
        (["--env", "bogus_key=1"], "unknown config key"),
        (["--svm-samples", "3"], "--svm-samples must be at least 30"),
    ],
)
def test_cli_bad_input_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    run = fake_run(tmp_path / "run")
    assert cli.main(["evaluate", str(run), "--no-plots", *argv]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_cli_missing_run_and_bad_svm_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["evaluate", str(tmp_path / "none")]) == 1
    assert "no such run directory" in capsys.readouterr().err
    run = fake_run(tmp_path / "run")
    log = tmp_path / "log.jsonl"
    log.write_text("not json\n")
    argv = ["evaluate", str(run), "--interfaces", "svm", "--svm-log", str(log)]
    assert cli.main([*argv, "--no-plots"]) == 1
    assert "log.jsonl:1: not JSON" in capsys.readouterr().err


def test_a_run_without_a_trained_user_is_evaluated_with_the_scripted_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = fake_run(tmp_path / "run")
    meta_file = run / "export" / "meta.json"
    meta = json.loads(meta_file.read_text())
    del meta["agents"]["user"]  # e.g. an interface trained alone (`marlui sb3`)
    meta_file.write_text(json.dumps(meta))
    res = evaluate(run, 8, ["trained"], None, [1], 0, 300, [], {}, log=lambda s: None)
    assert [r["user"] for r in res["rows"]] == ["scripted"]
    argv = ["evaluate", str(run), "--users", "trained", "--no-plots"]
    assert cli.main(argv) == 1
    assert "has no trained user" in capsys.readouterr().err
