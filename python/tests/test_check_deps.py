"""scripts/check_deps.py: the dependency rule's checker on fabricated and real metadata."""

from __future__ import annotations

import importlib.util
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "check_deps.py"

spec = importlib.util.spec_from_file_location("check_deps", SCRIPT)
assert spec is not None and spec.loader is not None
check_deps = importlib.util.module_from_spec(spec)
sys.modules["check_deps"] = check_deps
spec.loader.exec_module(check_deps)


def run(graph: dict, known: frozenset = frozenset()) -> tuple[int, str]:
    out = io.StringIO()
    status = check_deps.check(check_deps.fake_metadata(graph), known, out=out)
    return status, out.getvalue()


@pytest.mark.parametrize(
    "case", check_deps.SELF_TESTS, ids=[c[0] for c in check_deps.SELF_TESTS]
)
def test_self_tests(case: tuple) -> None:
    _, graph, known, expected_status, expected_edges = case
    status, text = run(graph, known)
    assert status == expected_status, text
    for edge in expected_edges:
        assert edge in text


def test_a_forbidden_edge_is_named_with_its_rule() -> None:
    graph = check_deps.with_edges(check_deps.TARGET, ("mpcc", "sim", "normal"))
    status, text = run(graph)
    assert status == 1
    line = next(x for x in text.splitlines() if "forbidden edge: mpcc -> sim" in x)
    assert "never depend" in line
    assert "FAILED: 1 forbidden edge(s)" in text


def test_known_edges_warn_and_stale_entries_are_reported() -> None:
    status, text = run(check_deps.BEFORE_SPLIT, check_deps.MPCC_EDGES)
    assert status == 0
    assert "warning: known forbidden edge (KNOWN_UNTIL_FIXED): mpcc -> sim" in text
    fixed = check_deps.BEFORE_SPLIT | {"mpcc": [("magnetics", "normal")]}
    status, text = run(fixed, check_deps.MPCC_EDGES)
    assert status == 0
    assert "KNOWN_UNTIL_FIXED lists mpcc -> sim, which is fixed: remove it" in text


def test_self_test_flag() -> None:
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--self-test"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "passed" in proc.stdout


@pytest.mark.skipif(shutil.which("cargo") is None, reason="needs cargo")
def test_the_real_workspace_keeps_the_rule(
    tmp_path: Path,
) -> None:
    proc = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--locked"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        pytest.skip(f"cargo metadata failed: {proc.stderr.strip()[-300:]}")
    metadata = json.loads(proc.stdout)
    saved = tmp_path / "metadata.json"
    saved.write_text(proc.stdout)
    # the checker's verdict on the real graph
    out = io.StringIO()
    assert check_deps.check(metadata, check_deps.KNOWN_UNTIL_FIXED, out=out) == 0, (
        out.getvalue()
    )
    # and through the command line, on the saved file
    cli = subprocess.run(
        [sys.executable, str(SCRIPT), "--metadata", str(saved)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert cli.returncode == 0, cli.stdout + cli.stderr
