"""`marlui serve` (marlui.web): the JSON API played over HTTP, bad input, hostile requests
(deep nesting, garbage, huge bodies, wrong Content-Type, foreign Host or Origin), the
interaction log, the CLI entry, and an end-to-end session in headless Chromium driven by
Playwright.

The browser test skips when /usr/bin/chromium (or Playwright) is missing, except in CI
(``CI=true``), where it fails: ``scripts/setup-browser`` installs Chromium."""

from __future__ import annotations

import http.client
import json
import os
import socket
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
from marlui.web import server as web_server
from marlui.web.server import MAX_BODY, MAX_DEPTH, MAX_ERROR_CHARS, MarluiServer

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
    server: MarluiServer,
    path: str,
    body: Any = None,
    raw: bytes | None = None,
    headers: dict[str, str] | None = None,
) -> tuple[int, Any]:
    data = (
        raw
        if raw is not None
        else (None if body is None else json.dumps(body).encode())
    )
    req = urllib.request.Request(server.url.rstrip("/") + path, data=data)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    for name, value in (headers or {}).items():
        req.add_header(name, value)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            status, payload = r.status, r.read()
            ctype = r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        status, payload, ctype = e.code, e.read(), e.headers.get("Content-Type", "")
    if ctype.startswith("application/json"):
        return status, json.loads(payload)
    return status, payload.decode()


def ok(
    server: MarluiServer,
    path: str,
    body: Any = None,
    headers: dict[str, str] | None = None,
) -> dict[str, Any]:
    status, obj = request(server, path, body, headers=headers)
    assert status == 200, obj
    return obj


def raw_post(
    server: MarluiServer,
    headers: list[str],
    body: bytes = b"",
    path: str = "/api/session",
    end_body: bool = False,
) -> tuple[int, Any]:
    """A POST sent exactly as given (``headers`` are "Name: value" lines, none added) on a
    fresh connection; ``end_body`` closes the sending side after ``body``."""
    host, port = server.server_address[:2]
    head = f"POST {path} HTTP/1.1\r\n" + "".join(h + "\r\n" for h in headers) + "\r\n"
    with socket.create_connection((host, port), timeout=10) as sock:
        sock.sendall(head.encode("latin-1") + body)
        if end_body:
            sock.shutdown(socket.SHUT_WR)
        resp = http.client.HTTPResponse(sock)
        resp.begin()
        payload = resp.read()
    assert resp.getheader("Content-Type") == "application/json"
    return resp.status, json.loads(payload)


def local_headers(server: MarluiServer, body: bytes) -> list[str]:
    """What a well-behaved client sends with ``body``."""
    return [
        f"Host: 127.0.0.1:{server.server_address[1]}",
        "Content-Type: application/json",
        f"Content-Length: {len(body)}",
    ]


def assert_short_error(obj: Any, *needles: str) -> None:
    """A JSON error that says ``needles``, without a traceback or a long quote."""
    message = obj["error"]
    assert all(n in message for n in needles), message
    assert "Traceback" not in message and len(message) <= MAX_ERROR_CHARS, message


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
        ("/api/session", None, b" " * (65 * 1024), 413, "at most"),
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


# --- hostile requests -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "raw",
    [
        b"[" * 60_000,
        b'{"a":' * 12_000,
        b'{"task": ' + b"[" * 30_000 + b"]" * 30_000 + b"}",
        b'{"a": ' * 8_000 + b"1" + b"}" * 8_000,
        b"[" * (MAX_DEPTH + 1) + b"]" * (MAX_DEPTH + 1),
    ],
    ids=["arrays", "objects", "in-a-value", "objects-closed", "one-too-deep"],
)
def test_deep_nesting_is_400(server: MarluiServer, raw: bytes) -> None:
    if (
        len(raw) > 1000
    ):  # what the check is for: the parser itself would recurse too deep
        with pytest.raises(RecursionError):
            json.loads(raw)
    got, obj = request(server, "/api/session", raw=raw)
    assert got == 400
    assert_short_error(obj, "bad JSON", "nested")
    assert ok(server, "/api/config")["tasks"]


def test_nesting_up_to_the_limit_is_parsed(server: MarluiServer) -> None:
    task = "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1)
    # brackets inside strings do not count
    raw = ('{"task": ' + task + ', "x": "' + "[" * 1000 + '"}').encode()
    got, obj = request(server, "/api/session", raw=raw)
    assert got == 400
    assert_short_error(obj, "unknown task")


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (bytes(range(256)) * 16, "not UTF-8"),
        (b"\x00" * 100, "bad JSON"),
        (b'{"task": "\xc3"}', "not UTF-8"),
        (b"\xef\xbb\xbf{}", "bad JSON"),
        (b'{"task": "' + b"x" * 50_000, "bad JSON"),
        (b'{"task": ' + b"x" * 50_000 + b"}", "bad JSON"),
        (b'{"slot": 1' + b"0" * 5000 + b"}", "bad JSON"),
        (b'{"task": "\\ud800"}', "unknown task"),
        (b'{"task": "' + b"y" * 50_000 + b'"}', "unknown task"),
        (b'{"interface": [' + b"1, " * 10_000 + b"1]}", "unknown interface"),
        (b"NaN", "not a number"),
        (b'"a string"', "not a string"),
        (b"null", "not null"),
        (b"true", "not a boolean"),
    ],
)
def test_garbage_is_400(server: MarluiServer, raw: bytes, message: str) -> None:
    got, obj = request(server, "/api/session", raw=raw)
    assert got == 400
    assert_short_error(obj, message)
    # the answer quotes at most a short excerpt of the body
    for run in (b"x" * 81, b"y" * 81, b"1, " * 27):
        assert run.decode() not in obj["error"]
    assert ok(server, "/api/config")["tasks"]


def test_long_values_are_not_echoed(server: MarluiServer) -> None:
    state = ok(server, "/api/session", {"task": "character_creation"})
    for body in (
        {"session": state["session"], "slot": 10**4000},
        {"session": state["session"], "slot": 0, "step": list(range(10_000))},
        {"session": "z" * 60_000, "slot": 0},
    ):
        got, obj = request(server, "/api/click", body)
        assert got in (400, 409)
        assert_short_error(obj)
        assert len(obj["error"]) < 160
    assert ok(server, f"/api/state?session={state['session']}")["clicks"] == 0


@pytest.mark.parametrize("length", [MAX_BODY + 1, 10**9, 10**40])
def test_huge_body_is_413_unread(server: MarluiServer, length: int) -> None:
    """The answer comes at once, from the headers alone: the body is not waited for (the
    client would time out first) nor read."""
    headers = local_headers(server, b"")[:2] + [f"Content-Length: {length}"]
    got, obj = raw_post(server, headers)
    assert got == 413
    assert_short_error(obj, f"at most {MAX_BODY} bytes")


def test_huge_body_with_expect_100_is_refused_before_it_is_sent(
    server: MarluiServer,
) -> None:
    host, port = server.server_address[:2]
    head = (
        "POST /api/session HTTP/1.1\r\n"
        f"Host: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
        f"Content-Length: {10**9}\r\nExpect: 100-continue\r\n\r\n"
    )
    with socket.create_connection((host, port), timeout=10) as sock:
        sock.sendall(head.encode())
        answer = sock.makefile("rb").read()  # the server closes the connection
    assert answer.startswith(b"HTTP/1.1 413 ") and b"100 Continue" not in answer
    # a body the server takes is asked for with 100 Continue and then read
    body = b'{"task": "photo_menu"}'
    headers = local_headers(server, body) + ["Expect: 100-continue"]
    got, obj = raw_post(server, headers, body)
    assert got == 200 and obj["task"] == "photo_menu"


@pytest.mark.parametrize(
    ("length_headers", "message"),
    [
        ([], "Content-Length missing"),
        (["Content-Length: abc"], "bad Content-Length"),
        (["Content-Length: -1"], "bad Content-Length"),
        (["Content-Length: +2"], "bad Content-Length"),
        (["Content-Length: 1_0"], "bad Content-Length"),
        (["Content-Length: \u00b2".encode().decode("latin-1")], "bad Content-Length"),
        (["Content-Length: 2", "Content-Length: 2"], "bad Content-Length"),
        (["Content-Length: 2", "Transfer-Encoding: chunked"], "Transfer-Encoding"),
        (["Transfer-Encoding: chunked"], "Transfer-Encoding"),
    ],
)
def test_missing_or_bad_content_length_is_400(
    server: MarluiServer, length_headers: list[str], message: str
) -> None:
    headers = local_headers(server, b"")[:2] + length_headers
    got, obj = raw_post(server, headers, b"{}", end_body=True)
    assert got == 400
    assert_short_error(obj, message)


def test_short_or_stalled_body(
    server: MarluiServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    headers = local_headers(server, b"")[:2] + ["Content-Length: 100"]
    got, obj = raw_post(server, headers, b'{"task":', end_body=True)
    assert got == 400
    assert_short_error(obj, "ended after 8 of 100 bytes")
    monkeypatch.setattr(web_server.Handler, "timeout", 0.5)
    got, obj = raw_post(server, headers, b'{"task":')
    assert got == 408
    assert_short_error(obj, "did not arrive")
    assert ok(server, "/api/config")["tasks"]


@pytest.mark.parametrize(
    "ctype",
    [
        "text/plain",
        "text/plain; charset=utf-8",
        "application/x-www-form-urlencoded",
        "multipart/form-data; boundary=x",
        "application/jsonp",
        "application/json; charset=latin-1",
        "",
    ],
)
def test_wrong_content_type_is_415(server: MarluiServer, ctype: str) -> None:
    got, obj = request(
        server, "/api/session", {"task": "photo_menu"}, headers={"Content-Type": ctype}
    )
    assert got == 415
    assert_short_error(obj, "UTF-8" if "latin" in ctype else "application/json")


def test_missing_content_type_is_415(server: MarluiServer) -> None:
    body = b"{}"
    headers = [h for h in local_headers(server, body) if "Content-Type" not in h]
    got, obj = raw_post(server, headers, body)
    assert got == 415
    assert_short_error(obj, "Content-Type: application/json")
    got, obj = raw_post(server, headers + ["Content-Type: application/json"] * 2, body)
    assert got == 415


@pytest.mark.parametrize(
    "ctype",
    [
        "application/json; charset=utf-8",
        'Application/JSON;Charset="UTF-8"',
        "application/json ; boundary=ignored",
    ],
)
def test_json_content_type_with_parameters_is_taken(
    server: MarluiServer, ctype: str
) -> None:
    state = ok(server, "/api/session", {}, headers={"Content-Type": ctype})
    assert state["clicks"] == 0


def foreign_hosts(port: int) -> list[str]:
    return [
        "evil.example",
        f"evil.example:{port}",
        f"127.0.0.1.evil.example:{port}",
        f"localhost.evil.example:{port}",
        f"user@localhost:{port}",
        f"localhost:{port}:1",
        "localhost:http",
        "192.168.1.20",
        "",
    ]


def test_foreign_host_is_403(server: MarluiServer) -> None:
    """DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1 posts to
    the server with Host: evil.example."""
    port = server.server_address[1]
    for host in foreign_hosts(port):
        got, obj = request(server, "/api/session", {}, headers={"Host": host})
        assert got == 403, host
        assert_short_error(obj, "Host")
        # GET stays as it was
        assert request(server, "/api/config", headers={"Host": host})[0] == 200
    body = b"{}"
    no_host = [h for h in local_headers(server, body) if not h.startswith("Host")]
    got, obj = raw_post(server, no_host, body)
    assert got == 403
    assert_short_error(obj, "exactly one Host")
    got, obj = raw_post(
        server, no_host + ["Host: localhost", "Host: evil.example"], body
    )
    assert got == 403


def test_local_hosts_are_taken(tmp_path: Path) -> None:
    srv = make_server(
        interface="static",
        port=0,
        log=tmp_path / "h.jsonl",
        seed=1,
        allowed_hosts=["Study-PC", "[fe80::1]"],
    )
    srv.start_thread()
    port = srv.server_address[1]
    try:
        for host in (
            f"127.0.0.1:{port}",
            "127.0.0.1",
            f"localhost:{port}",
            "LocalHost",
            f"[::1]:{port}",
            "[::1]",
            "study-pc:8000",  # any port: behind a proxy or an ssh tunnel
            "[fe80::1]",
        ):
            state = ok(srv, "/api/session", {}, headers={"Host": host})
            assert state["clicks"] == 0, host
        assert request(srv, "/api/session", {}, headers={"Host": "fe80::1"})[0] == 403
    finally:
        srv.stop()


def test_foreign_origin_is_403(server: MarluiServer, tmp_path: Path) -> None:
    """A cross-site post (a form or fetch from another site, or another local port) cannot
    put clicks into the log."""
    state = ok(server, "/api/session", {"task": "character_creation"})
    port = server.server_address[1]
    click = {"session": state["session"], "slot": pick_slot(state)}
    for name, value in [
        ("Origin", "http://evil.example"),
        ("Origin", f"http://evil.example:{port}"),
        ("Origin", "null"),
        ("Origin", "http://localhost:1"),
        ("Origin", f"http://localhost:{port}"),  # the page was opened at 127.0.0.1
        ("Origin", f"http://127.0.0.1:{port}.evil.example"),
        ("Origin", f"ftp://127.0.0.1:{port}"),
        ("Origin", "http://[::1"),
        ("Origin", "x" * 10_000),
        ("Referer", "http://evil.example/study.html"),
        ("Referer", f"http://user@127.0.0.1:{port}/"),
    ]:
        got, obj = request(server, "/api/click", click, headers={name: value})
        assert got == 403, (name, value)
        assert_short_error(obj, "cross-origin", name)
    assert ok(server, f"/api/state?session={state['session']}")["clicks"] == 0
    assert not (tmp_path / "log.jsonl").exists() or not [
        r for r in read_log(tmp_path / "log.jsonl") if r["type"] == "click"
    ]


def test_the_page_s_own_requests_are_taken(
    server: MarluiServer, tmp_path: Path
) -> None:
    """What the browser sends for the page's fetch(): Origin and Referer of the page."""
    origin = server.url.rstrip("/")
    headers = {
        "Origin": origin,
        "Referer": server.url + "?task=character_creation",
        "Content-Type": "application/json; charset=utf-8",
    }
    state = ok(server, "/api/session", {"task": "character_creation"}, headers)
    state = ok(
        server,
        "/api/click",
        {"session": state["session"], "slot": pick_slot(state), "step": 0},
        headers,
    )
    assert state["clicks"] == 1
    # the same origin by name, and https behind a TLS proxy
    port = server.server_address[1]
    for host, origin in [
        (f"localhost:{port}", f"http://localhost:{port}"),
        ("localhost", "https://localhost"),
        ("localhost:443", "https://localhost"),
    ]:
        ok(server, "/api/session", {}, {"Host": host, "Origin": origin})
    clicks = [r for r in read_log(tmp_path / "log.jsonl") if r["type"] == "click"]
    assert len(clicks) == 1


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
