"""`marlui serve` (marlui.web): the JSON API played over HTTP, bad input, the interaction log,
the CLI entry, and an end-to-end session in headless Chromium driven by Playwright.

The browser test skips when /usr/bin/chromium (or Playwright) is missing, except in CI
(``CI=true``), where it fails: ``scripts/setup-browser`` installs Chromium."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import types
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import marlui
import numpy as np
import pytest
from marlui import _native
from marlui.web import make_server, trained_interface
from marlui.web.server import MarluiServer

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


# --- helpers ---------------------------------------------------------------------------------
def request(
    server: MarluiServer, path: str, body: Any = None, raw: bytes | None = None
) -> tuple[int, Any]:
    data = (
        raw
        if raw is not None
        else (None if body is None else json.dumps(body).encode())
    )
    req = urllib.request.Request(server.url.rstrip("/") + path, data=data)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            status, payload = r.status, r.read()
            ctype = r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        status, payload, ctype = e.code, e.read(), e.headers.get("Content-Type", "")
    if ctype.startswith("application/json"):
        return status, json.loads(payload)
    return status, payload.decode()


def ok(server: MarluiServer, path: str, body: Any = None) -> dict[str, Any]:
    status, obj = request(server, path, body)
    assert status == 200, obj
    return obj


def read_log(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def pick_slot(state: dict[str, Any]) -> int:
    """What a person who knows the goal clicks: a needed item if the UI shows one, else Next
    (character creation) or the menu of the first wrong attribute (photo menu)."""
    needed = {a["goal_label"] for a in state["attributes"] if not a["match"]}
    for s in state["slots"]:
        if s["label"] in needed:
            return int(s["slot"])
    if state["task"] == "character_creation":
        return next(int(s["slot"]) for s in state["slots"] if s["kind"] == "next")
    first = next(a["index"] for a in state["attributes"] if not a["match"])
    return next(
        int(s["slot"])
        for s in state["slots"]
        if s["kind"] == "menu" and s["slot"] == first
    )


def play(server: MarluiServer, state: dict[str, Any]) -> dict[str, Any]:
    for _ in range(state["max_clicks"]):
        if state["done"]:
            break
        state = ok(
            server,
            "/api/click",
            {
                "session": state["session"],
                "slot": pick_slot(state),
                "step": state["clicks"],
            },
        )
    assert state["done"]
    return state


@pytest.fixture
def server(tmp_path: Path) -> Iterator[MarluiServer]:
    srv = make_server(interface="oracle", port=0, log=tmp_path / "log.jsonl", seed=7)
    srv.start_thread()
    yield srv
    srv.stop()


# --- the API over HTTP -----------------------------------------------------------------------
def test_static_files_and_config(server: MarluiServer) -> None:
    status, html = request(server, "/")
    assert status == 200 and "/static/app.js" in html
    for path in ("/static/app.js", "/static/style.css"):
        assert request(server, path)[0] == 200
    cfg = ok(server, "/api/config")
    assert cfg["tasks"] == ["character_creation", "photo_menu"]
    assert [i["name"] for i in cfg["interfaces"]] == ["oracle", "static"]
    assert cfg["default_interface"] == "oracle"
    assert request(server, "/../pyproject.toml")[0] == 404
    assert request(server, "/static/../__init__.py")[0] == 404


def test_oracle_character_episode_is_logged(
    server: MarluiServer, tmp_path: Path
) -> None:
    state = ok(server, "/api/session", {"task": "character_creation"})
    assert state["interface"] == "oracle" and state["clicks"] == 0 and not state["done"]
    wrong = sum(not a["match"] for a in state["attributes"])
    # the oracle puts every needed item into the toolbar (3 slots + Next)
    assert len(state["slots"]) == 4 and state["slots"][3]["kind"] == "next"
    state = play(server, state)
    assert state["success"] and state["counts"]["tasks_done"] == 1
    assert state["clicks"] == wrong  # the oracle: one click per wrong attribute

    log = read_log(tmp_path / "log.jsonl")
    clicks = [r for r in log if r["type"] == "click"]
    episodes = [r for r in log if r["type"] == "episode"]
    assert len(clicks) == wrong and len(episodes) == 1
    obs_dim = _native.Env("character_creation").obs_dim("interface")
    for i, r in enumerate(clicks):
        assert r["v"] == 1 and r["session"] == state["session"] and r["step"] == i + 1
        assert r["task"] == "character_creation" and r["interface"] == "oracle"
        assert r["seed"] == state["seed"] and r["episode"] == 1
        assert len(r["obs"]) == obs_dim and all(0.0 <= v <= 1.0 for v in r["obs"])
        assert len(r["interface_action"]) == 3 and len(r["slots"]) == 4
        assert r["slots"][r["slot"]] == r["element"] and r["useful"]
        assert r["element"] in r["needed"] and r["label"] == r["slot_labels"][r["slot"]]
        assert len(r["goal"]) == 5 and len(r["input"]) == 5 and r["dt"] >= 0
    assert clicks[-1]["done"] and clicks[-1]["success"]
    assert clicks[-1]["input_after"] == clicks[-1]["goal"]
    ep = episodes[0]
    assert ep["success"] and ep["end"] == "done" and ep["clicks"] == wrong
    assert ep["initial_differences"] == wrong and ep["input"] == ep["goal"]
    assert ep["wall_time"] >= 0 and ep["model_time"] > 0


def test_log_replays_in_the_env(server: MarluiServer, tmp_path: Path) -> None:
    """The logged seed, interface actions and clicks reproduce the episode and its
    observations (what the SVM baseline and a replay need)."""
    play(server, ok(server, "/api/session", {"task": "photo_menu"}))
    clicks = [r for r in read_log(tmp_path / "log.jsonl") if r["type"] == "click"]
    env = _native.Env("photo_menu", {"endpoint_noise": False})
    env.reset(clicks[0]["seed"])
    for r in clicks:
        np.testing.assert_allclose(env.observe("interface"), r["obs"], atol=1e-6)
        env.act("interface", r["interface_action"])
        assert list(env.slot_elements()) == r["slots"]
        env.act("user", r["slot"])
    assert env.info()["success"]


def test_static_photo_menu_and_next_task(server: MarluiServer, tmp_path: Path) -> None:
    state = ok(server, "/api/session", {"task": "photo_menu", "interface": "static"})
    assert state["open"] is None
    assert [s["kind"] for s in state["slots"]] == ["menu"] * 5 + ["empty"] * 3
    wrong = sum(not a["match"] for a in state["attributes"])
    state = play(server, state)
    assert state["success"] and state["clicks"] == 2 * wrong  # static: open, then pick
    # next task: the other task with the other interface, same session
    state = ok(
        server,
        "/api/next",
        {
            "session": state["session"],
            "task": "character_creation",
            "interface": "oracle",
        },
    )
    assert state["episode"] == 2 and state["task"] == "character_creation"
    assert state["counts"]["tasks_done"] == 1 and not state["done"]
    # skipping an unfinished episode logs it as skipped
    state = ok(server, "/api/next", {"session": state["session"]})
    assert state["episode"] == 3 and state["counts"]["tasks_done"] == 1
    episodes = [r for r in read_log(tmp_path / "log.jsonl") if r["type"] == "episode"]
    assert [(e["episode"], e["end"], e["interface"]) for e in episodes] == [
        (1, "done", "static"),
        (2, "skipped", "oracle"),
    ]
    assert not episodes[1]["success"] and episodes[1]["clicks"] == 0


def test_sessions_are_independent(server: MarluiServer) -> None:
    a = ok(server, "/api/session", {"task": "character_creation"})
    b = ok(server, "/api/session", {"task": "character_creation"})
    assert a["session"] != b["session"]
    a2 = ok(server, "/api/click", {"session": a["session"], "slot": pick_slot(a)})
    assert a2["clicks"] == 1
    b_now = ok(server, f"/api/state?session={b['session']}")
    assert b_now["clicks"] == 0 and b_now["attributes"] == b["attributes"]


def test_concurrent_sessions(server: MarluiServer, tmp_path: Path) -> None:
    """Several people at once: every episode completes and the log stays line-valid."""
    results: list[dict[str, Any]] = []
    errors: list[BaseException] = []

    def person(task: str) -> None:
        try:
            results.append(play(server, ok(server, "/api/session", {"task": task})))
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [
        threading.Thread(target=person, args=(task,))
        for task in ["character_creation", "photo_menu"] * 4
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors and len(results) == 8 and all(r["success"] for r in results)
    log = read_log(tmp_path / "log.jsonl")
    for r in results:
        mine = [x for x in log if x["session"] == r["session"]]
        assert sum(x["type"] == "click" for x in mine) == r["clicks"]
        assert [x["end"] for x in mine if x["type"] == "episode"] == ["done"]


def test_random_interface_plays(tmp_path: Path) -> None:
    srv = make_server(interface="random", port=0, log=tmp_path / "r.jsonl", seed=3)
    srv.start_thread()
    try:
        for task in ("character_creation", "photo_menu"):
            state = ok(srv, "/api/session", {"task": task})
            assert state["interface"] == "random"
            play(srv, state)
    finally:
        srv.stop()
    episodes = [r for r in read_log(tmp_path / "r.jsonl") if r["type"] == "episode"]
    assert len(episodes) == 2 and all(e["end"] == "done" for e in episodes)


@pytest.mark.parametrize(
    ("path", "body", "raw", "status", "message"),
    [
        ("/api/session", None, b"{not json", 400, "bad JSON"),
        ("/api/session", None, b"\xff\xfe", 400, "bad JSON"),
        ("/api/session", None, b"[1, 2]", 400, "JSON object"),
        ("/api/session", None, b" " * (65 * 1024), 400, "at most"),
        ("/api/session", None, b"", 400, "bad JSON"),
        ("/api/session", {"task": "number_entry"}, None, 400, "unknown task"),
        ("/api/session", {"task": 3}, None, 400, "unknown task"),
        ("/api/session", {"interface": "trained"}, None, 400, "unknown interface"),
        ("/api/click", {"session": "nope", "slot": 0}, None, 400, "unknown session"),
        (
            "/api/click",
            {"session": 12, "slot": 0},
            None,
            400,
            "session must be a string",
        ),
        ("/api/click", {"slot": 0}, None, 400, "session must be a string"),
        ("/api/next", {"session": "nope"}, None, 400, "unknown session"),
        ("/api/nothing", {}, None, 404, "no such endpoint"),
    ],
)
def test_bad_requests(
    server: MarluiServer,
    path: str,
    body: Any,
    raw: bytes | None,
    status: int,
    message: str,
) -> None:
    got, obj = request(server, path, body, raw)
    assert got == status and message in obj["error"], obj
    assert "Traceback" not in obj["error"]
    # the server is still up
    assert ok(server, "/api/config")["tasks"]


@pytest.mark.parametrize(
    ("slot", "message"),
    [
        (4, "out of range"),
        (-1, "out of range"),
        (10**30, "out of range"),
        ("1", "must be an integer"),
        (1.0, "must be an integer"),
        (True, "must be an integer"),
        (None, "must be an integer"),
        ([0], "must be an integer"),
    ],
)
def test_bad_clicks(server: MarluiServer, slot: Any, message: str) -> None:
    state = ok(server, "/api/session", {"task": "character_creation"})
    got, obj = request(
        server, "/api/click", {"session": state["session"], "slot": slot}
    )
    assert got == 400 and message in obj["error"], obj
    assert ok(server, f"/api/state?session={state['session']}")["clicks"] == 0


def test_empty_slot_stale_page_and_ended_episode(
    server: MarluiServer, tmp_path: Path
) -> None:
    state = ok(server, "/api/session", {"task": "photo_menu", "interface": "static"})
    sid = state["session"]
    # a slot of the closed submenu
    got, obj = request(server, "/api/click", {"session": sid, "slot": 5})
    assert got == 400 and "shows nothing" in obj["error"]
    got, obj = request(server, "/api/click", {"session": sid, "slot": 0, "step": 3})
    assert got == 409 and "stale" in obj["error"]
    state = play(server, ok(server, f"/api/state?session={sid}"))
    got, obj = request(server, "/api/click", {"session": sid, "slot": 0})
    assert got == 409 and "ended" in obj["error"]
    assert request(server, "/api/state?session=nope")[0] == 400
    assert request(server, "/api/state")[0] == 400
    # rejected clicks are not logged
    clicks = [r for r in read_log(tmp_path / "log.jsonl") if r["type"] == "click"]
    assert len(clicks) == state["clicks"]


def test_sessions_are_bounded(tmp_path: Path) -> None:
    srv = make_server(interface="static", port=0, log=tmp_path / "b.jsonl", seed=1)
    srv.store.max_sessions = 3
    srv.start_thread()
    try:
        first = ok(srv, "/api/session", {})
        for _ in range(3):
            ok(srv, "/api/session", {})
        assert request(srv, f"/api/state?session={first['session']}")[0] == 400
    finally:
        srv.stop()
    episodes = [r for r in read_log(tmp_path / "b.jsonl") if r["type"] == "episode"]
    # the evicted one, then the three open at the stop
    assert [e["end"] for e in episodes] == ["closed"] * 4


def test_trained_interface_from_policy_module(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A RUN_DIR goes through marlui.policy.load_interface_policy; the policy is offered for
    the tasks whose observations it accepts."""
    dim = _native.Env("character_creation").obs_dim("interface")
    seen: list[tuple[int, ...]] = []

    class Policy:
        def act(self, obs: np.ndarray) -> np.ndarray:
            seen.append(obs.shape)
            if obs.shape[1] != dim:
                raise ValueError("wrong observation size")
            return np.full((obs.shape[0], 3), 1, dtype=np.int64)  # item 0 everywhere

    fake = types.ModuleType("marlui.policy")
    fake.load_interface_policy = lambda spec: Policy()  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "marlui.policy", fake)
    monkeypatch.setattr(marlui, "policy", fake, raising=False)
    iface = trained_interface(str(tmp_path))
    assert iface.tasks == ("character_creation",)
    srv = make_server(run_dir=str(tmp_path), port=0, seed=2)
    srv.start_thread()
    try:
        cfg = ok(srv, "/api/config")
        assert [i["name"] for i in cfg["interfaces"]] == ["trained", "static"]
        state = ok(srv, "/api/session", {})
        assert state["task"] == "character_creation" and state["interface"] == "trained"
        assert [s["element"] for s in state["slots"]] == [0, 0, 0, 15]
        got, obj = request(
            srv, "/api/session", {"task": "photo_menu", "interface": "trained"}
        )
        assert got == 400 and "cannot drive" in obj["error"]
        state = ok(srv, "/api/click", {"session": state["session"], "slot": 3})
    finally:
        srv.stop()
    assert (tmp_path / "interactions.jsonl").exists()
    assert all(s[0] == 1 for s in seen)  # batched, one row


def test_trained_interface_from_an_export(tmp_path: Path) -> None:
    """A RUN_DIR/export/ as ``marlui train`` writes it (marlui.policy's format): the run's
    task and sizes are used, for the trained agent and the static interface alike."""
    pytest.importorskip("marlui.policy")
    config = {"n_toolbar": 4, "iad_mean": 2.0}
    env = _native.Env("character_creation", config)
    dim, nvec = env.obs_dim("interface"), env.action_space_spec("interface")[1]
    export = tmp_path / "export"
    export.mkdir()
    rng = np.random.default_rng(0)
    np.savez(
        export / "interface.npz",
        w0=rng.normal(size=(dim, 8)).astype(np.float32),
        b0=np.zeros(8, np.float32),
        w1=rng.normal(size=(8, sum(nvec))).astype(np.float32),
        b1=np.zeros(sum(nvec), np.float32),
    )
    meta = {
        "format": 1,
        "task": "character_creation",
        "env_config": config,
        "agents": {
            "interface": {
                "obs_dim": dim,
                "action": {"kind": "multi_discrete", "nvec": list(nvec)},
                "hidden": [8],
                "activation": "relu",
                "weights": "interface.npz",
            }
        },
    }
    (export / "meta.json").write_text(json.dumps(meta))
    srv = make_server(run_dir=str(tmp_path), port=0, seed=4)
    srv.start_thread()
    try:
        cfg = ok(srv, "/api/config")
        assert cfg["interfaces"][0]["tasks"] == ["character_creation"]
        for iface in ("trained", "static"):
            state = ok(srv, "/api/session", {"interface": iface})
            assert len(state["slots"]) == 5  # 4 toolbar slots + Next
            state = ok(srv, "/api/click", {"session": state["session"], "slot": 4})
            assert state["clicks"] == 1
    finally:
        srv.stop()
    log = read_log(tmp_path / "interactions.jsonl")
    clicks = [r for r in log if r["type"] == "click"]
    assert [r["interface"] for r in clicks] == ["trained", "static"]
    assert all(len(r["obs"]) == dim and len(r["interface_action"]) == 4 for r in clicks)
    episodes = [r for r in log if r["type"] == "episode"]
    # the curriculum is training's; a person gets the uniform initial state
    assert episodes[0]["config"] == {
        "n_toolbar": 4,
        "endpoint_noise": False,
        "learned_motor": False,
    }


def test_cli_entry(tmp_path: Path) -> None:
    """``python -m marlui.web --port 0`` prints its URL and serves."""
    log = tmp_path / "cli.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "marlui.web", "--interface", "static", "--port", "0"]
        + ["--log", str(log), "--seed", "5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("marlui serve: http://127.0.0.1:"), line
        url = line.split()[2]
        with urllib.request.urlopen(url + "api/config", timeout=10) as r:
            assert json.loads(r.read())["default_interface"] == "static"
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert log.exists()
    bad = subprocess.run(
        [sys.executable, "-m", "marlui.web", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert bad.returncode == 2 and "not a directory" in bad.stderr
    # a run directory without an export: one line, no traceback
    empty = tmp_path / "run"
    empty.mkdir()
    bad = subprocess.run(
        [sys.executable, "-m", "marlui.web", str(empty), "--port", "0"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert bad.returncode == 1 and bad.stderr.startswith("marlui serve: ")
    assert "Traceback" not in bad.stderr


# --- end to end in headless Chromium ---------------------------------------------------------
def _browser_or_skip() -> Any:
    ci = os.environ.get("CI") == "true"
    if not CHROMIUM.exists():
        if ci:
            pytest.fail("/usr/bin/chromium is missing in CI: run scripts/setup-browser")
        pytest.skip(
            "/usr/bin/chromium is missing (bash scripts/setup-browser installs it)"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        if ci:
            pytest.fail("playwright is missing in CI (python/requirements-test.txt)")
        pytest.skip("playwright is not installed (python/requirements-test.txt)")
    return sync_playwright


def _play_in_page(page: Any) -> int:
    """Clicks through one episode as a person would, reading goal and UI from the DOM;
    returns the click count the page shows at the end."""
    page.wait_for_selector("body[data-state='ready']")
    for _ in range(60):
        if page.get_attribute("body", "data-state") == "done":
            break
        goal = page.eval_on_selector_all(
            "#goal li", "els => els.map(e => e.dataset.label)"
        )
        current = page.eval_on_selector_all(
            "#current li", "els => els.map(e => e.dataset.label)"
        )
        needed = [g for g, c in zip(goal, current, strict=True) if g != c]
        assert needed, "the page shows no difference but is not done"
        buttons = page.eval_on_selector_all(
            "#ui button.slot",
            "els => els.map(e => [e.dataset.slot, e.dataset.label, e.dataset.kind])",
        )
        target = next((s for s, label, _ in buttons if label in needed), None)
        if target is None:
            first = goal.index(needed[0])
            kinds = {k for _, _, k in buttons}
            if "next" in kinds:
                target = next(s for s, _, k in buttons if k == "next")
            else:
                target = next(
                    s for s, _, k in buttons if k == "menu" and int(s) == first
                )
        clicks = int(page.get_attribute("body", "data-clicks"))
        page.click(f"#ui button.slot[data-slot='{target}']")
        page.wait_for_function(
            f"() => document.body.dataset.state !== 'busy'"
            f" && document.body.dataset.clicks === '{clicks + 1}'"
        )
    assert page.get_attribute("body", "data-state") == "done"
    assert page.is_visible("#done") and "Done in" in page.inner_text("#done-text")
    return int(page.inner_text("#clicks"))


def _next_task(page: Any, select_task: str | None = None) -> None:
    episode = int(page.get_attribute("body", "data-episode"))
    if select_task is not None:
        page.select_option("#task-select", select_task)
    else:
        page.click("#next-task")
    page.wait_for_function(
        f"() => document.body.dataset.episode === '{episode + 1}'"
        " && document.body.dataset.state === 'ready'"
    )


def test_browser_session_completes_tasks(tmp_path: Path) -> None:
    sync_playwright = _browser_or_skip()
    log = tmp_path / "browser.jsonl"
    srv = make_server(interface="oracle", port=0, log=log, seed=11)
    srv.start_thread()
    shown: list[tuple[str, str, int]] = []  # (task, interface, clicks the page showed)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
            )
            try:
                page = browser.new_page(viewport={"width": 1000, "height": 760})
                page.set_default_timeout(20_000)
                errors: list[str] = []
                page.on("pageerror", lambda e: errors.append(str(e)))
                page.goto(srv.url + "?task=character_creation")
                # the page fills its menus from /api/config and the session asynchronously
                page.wait_for_function(
                    "() => document.getElementById('interface-select').value !== ''"
                )
                assert page.input_value("#interface-select") == "oracle"
                for _ in range(2):
                    shown.append(("character_creation", "oracle", _play_in_page(page)))
                    _next_task(page)
                # the static interface on the same tab
                page.select_option("#interface-select", "static")
                page.wait_for_function("() => document.body.dataset.episode === '4'")
                page.wait_for_selector("body[data-state='ready']")
                shown.append(("character_creation", "static", _play_in_page(page)))
                # the photo menu with the interface agent
                page.select_option("#interface-select", "oracle")
                page.wait_for_function("() => document.body.dataset.episode === '5'")
                _next_task(page, "photo_menu")
                assert page.text_content("#ui-title") == "Menu"
                shown.append(("photo_menu", "oracle", _play_in_page(page)))
                shot = os.environ.get("MARLUI_WEB_SCREENSHOT")
                if shot:
                    _next_task(page, "character_creation")
                    page.screenshot(path=shot, full_page=True)
                # a second tab is a second session
                other = browser.new_page()
                other.goto(srv.url)
                other.wait_for_selector("body[data-state='ready']")
                assert other.inner_text("#clicks") == "0"
                assert other.inner_text("#session-info") != page.inner_text(
                    "#session-info"
                )
                # a reload keeps the tab's episode
                other.click("#ui button.slot[data-kind='next']")
                other.wait_for_function("() => document.body.dataset.clicks === '1'")
                info = other.inner_text("#session-info")
                other.reload()
                other.wait_for_selector("body[data-state='ready']")
                assert other.inner_text("#clicks") == "1"
                assert other.inner_text("#session-info") == info
                assert errors == []
            finally:
                browser.close()
    finally:
        srv.stop()

    records = read_log(log)
    done = [r for r in records if r["type"] == "episode" and r["end"] == "done"]
    assert [(r["task"], r["interface"], r["clicks"]) for r in done] == shown
    assert all(r["success"] for r in done)
    sessions = {r["session"] for r in done}
    assert len(sessions) == 1
    for r in done:
        clicks = [
            c
            for c in records
            if c["type"] == "click"
            and c["session"] == r["session"]
            and c["episode"] == r["episode"]
        ]
        assert len(clicks) == r["clicks"] and clicks[-1]["success"]
        assert [c["step"] for c in clicks] == list(range(1, r["clicks"] + 1))


def test_a_static_interface_log_trains_the_svm_baseline(tmp_path: Path) -> None:
    """People's clicks on the static interface (here a goal-knowing player over HTTP) are
    the SVM baseline's data, as in the thesis: `marlui evaluate --svm-log`."""
    if os.environ.get("CI") != "true":
        pytest.importorskip("sklearn")
    from marlui import svm

    log = tmp_path / "people.jsonl"
    srv = make_server(interface="static", port=0, log=log, seed=11)
    srv.start_thread()
    clicks = 0
    try:
        for _ in range(25):
            state = ok(srv, "/api/session", {"task": "character_creation"})
            clicks += play(srv, state)["clicks"]
    finally:
        srv.stop()
    data = svm.read_interaction_log(log, obs_dim=142, n_items=15)
    records = [r for r in read_log(log) if r["type"] == "click"]
    assert len(records) == clicks
    # every click is a sample (the ones on "Next" labelled with the item that followed)
    assert len(data) == clicks and data.y.max() < 15
    items = [r["element"] for r in records if r["element"] < 15]
    assert sorted(set(data.y.tolist())) == sorted(set(items))
    model = svm.from_sources({}, [log], None, samples=0, seed=0)
    assert model.info["samples"] == clicks
    assert model.info["test_top3_accuracy"] > 0.4
