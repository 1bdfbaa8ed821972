#!/usr/bin/env python3
"""The workspace's dependency rule, checked on ``cargo metadata`` (README "Dependency rule").

Usage::

    bash scripts/check-deps                  # runs cargo metadata --format-version 1 --locked
    bash scripts/check-deps --metadata M.json  # reads saved metadata instead
    bash scripts/check-deps --self-test      # the checker on fabricated graphs

Edges between workspace crates come from two places of the metadata: every workspace member's
declared dependencies (with their kind and whether they are optional, so a dependency behind a
feature nobody enables is still seen) and the resolve graph's edges between workspace members.
A crate's dependency on itself (a dev-dependency enabling its own features) is not an edge.
Crates named in the rule but absent from the workspace are ignored, so the rule is written in
full before every crate exists.

Exit status: 0 the graph keeps the rule, 1 a forbidden edge (each printed as ``a -> b`` with
the rule it breaks), 2 the metadata could not be read. Standard library only.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

NORMAL, BUILD, DEV = "normal", "build", "dev"
NON_DEV = frozenset({NORMAL, BUILD})
ALL_KINDS = frozenset({NORMAL, BUILD, DEV})


@dataclass(frozen=True)
class Crates:
    """A set of workspace crates: the names given, or every crate except them."""

    names: frozenset[str]
    every_but: bool = False

    def __contains__(self, crate: object) -> bool:
        return (crate in self.names) != self.every_but

    def __str__(self) -> str:
        listed = ", ".join(sorted(self.names))
        if self.every_but:
            return f"any crate but {listed}" if listed else "any crate"
        return listed


def only(*names: str) -> Crates:
    return Crates(frozenset(names))


def every_but(*names: str) -> Crates:
    return Crates(frozenset(names), every_but=True)


@dataclass(frozen=True)
class Rule:
    """``crates`` never depend on ``forbidden`` through edges of ``kinds``."""

    crates: Crates
    forbidden: Crates
    kinds: frozenset[str]
    transitive: bool
    why: str
    #: edges ``(a, b)`` allowed when the dependency is optional (behind a feature)
    optional_ok: frozenset[tuple[str, str]] = frozenset()


#: crates that hold device and control logic: no I/O, no simulation, no host
CORE = only("firmware", "omni-track", "mpcc", "omni-control", "marlui-env")
#: the live system and the simulation around the core
OUTER = only("sim", "board", "haptics-ipc", "magpen-lab", "host")

# fmt: off
#: THE RULE. One row per rule: who, must not depend on what, over which edges, and why.
RULES: tuple[Rule, ...] = (
    #    crates                           must not depend on    edges      transitively
    Rule(only("magnetics", "protocol", "cli-support"), every_but(), ALL_KINDS, False,
         "magnetics, protocol and cli-support are leaves: no workspace dependencies at all"),
    Rule(CORE,                            OUTER,                NON_DEV,   True,
         f"{CORE} never depend (normal or build, directly or transitively) on {OUTER}"),
    Rule(only("mpcc"),                    every_but("magnetics", "cli-support"), NON_DEV, False,
         "mpcc is only a controller: of the workspace it depends on magnetics (and the leaf "
         "cli-support, for the excerpts its file errors quote) alone"),
    Rule(every_but("host", "magpen-lab"), only("sim"),          NON_DEV,   False,
         "only host, magpen-lab and tests (dev-dependencies) pull in sim; board only as an "
         "optional dependency behind a feature",
         optional_ok=frozenset({("board", "sim")})),
)
# fmt: on

#: Forbidden edges known on `main` and being repaired: each is printed as a warning on every run
#: instead of failing, and an entry no longer needed is reported as stale. Empty: the mpcc split
#: (issue 16) removed the last ones. Add an edge here only with the issue that removes it.
KNOWN_UNTIL_FIXED: frozenset[tuple[str, str]] = frozenset()


@dataclass(frozen=True)
class Edge:
    """A dependency of workspace crate ``src`` on workspace crate ``dst``."""

    src: str
    dst: str
    kind: str
    optional: bool


@dataclass(frozen=True)
class Violation:
    """``src`` reaches ``dst`` (over ``path``) against ``rule``."""

    src: str
    dst: str
    path: tuple[str, ...]
    kinds: tuple[str, ...]
    rule: Rule

    def describe(self) -> str:
        via = ""
        if len(self.path) > 2:
            via = f" (through {' -> '.join(self.path)})"
        return (
            f"{self.src} -> {self.dst} [{'/'.join(self.kinds)}]{via}: {self.rule.why}"
        )


def edges_of(metadata: dict) -> tuple[set[str], set[Edge]]:
    """The workspace crates and the edges between them (declared and resolved)."""
    members = set(metadata["workspace_members"])
    packages = {p["id"]: p for p in metadata["packages"]}
    names = {packages[i]["name"] for i in members if i in packages}
    by_id = {i: packages[i]["name"] for i in members if i in packages}
    edges: set[Edge] = set()
    for pid, name in by_id.items():
        for dep in packages[pid].get("dependencies", []):
            # a path (or workspace) dependency on a member; a registry crate of the same
            # name has a source
            if (
                dep["name"] in names
                and dep.get("source") is None
                and dep["name"] != name
            ):
                kind = dep.get("kind") or NORMAL
                edges.add(Edge(name, dep["name"], kind, bool(dep.get("optional"))))
    declared = {(e.src, e.dst, e.kind) for e in edges}
    for node in (metadata.get("resolve") or {}).get("nodes", []):
        src = by_id.get(node["id"])
        if src is None:
            continue
        for dep in node.get("deps", []):
            dst = by_id.get(dep["pkg"])
            if dst is None or dst == src:
                continue
            for dk in dep.get("dep_kinds") or [{"kind": None}]:
                kind = dk.get("kind") or NORMAL
                if (src, dst, kind) not in declared:
                    edges.add(Edge(src, dst, kind, optional=False))
    return names, edges


def _reach(
    start: str, edges: Iterable[Edge], kinds: frozenset[str]
) -> dict[str, tuple]:
    """Every crate reachable from ``start`` over ``kinds``, with a shortest path to it."""
    out: dict[str, list[Edge]] = {}
    for e in edges:
        if e.kind in kinds:
            out.setdefault(e.src, []).append(e)
    paths: dict[str, tuple[str, ...]] = {start: (start,)}
    queue = deque([start])
    while queue:
        here = queue.popleft()
        for e in sorted(out.get(here, []), key=lambda e: e.dst):
            if e.dst not in paths:
                paths[e.dst] = paths[here] + (e.dst,)
                queue.append(e.dst)
    del paths[start]
    return paths


def violations(names: set[str], edges: set[Edge]) -> list[Violation]:
    """Every breach of ``RULES`` (one per rule and pair of crates)."""
    found: list[Violation] = []
    for rule in RULES:
        for src in sorted(n for n in names if n in rule.crates):
            direct: dict[str, list[Edge]] = {}
            for e in edges:
                if e.src == src and e.kind in rule.kinds and e.dst in rule.forbidden:
                    if e.optional and (e.src, e.dst) in rule.optional_ok:
                        continue
                    direct.setdefault(e.dst, []).append(e)
            for dst, es in sorted(direct.items()):
                kinds = sorted(
                    {e.kind + (" optional" if e.optional else "") for e in es}
                )
                found.append(Violation(src, dst, (src, dst), tuple(kinds), rule))
            if rule.transitive:
                for dst, path in sorted(_reach(src, edges, rule.kinds).items()):
                    if dst in rule.forbidden and dst not in direct:
                        found.append(Violation(src, dst, path, ("transitive",), rule))
    return found


def check(metadata: dict, known: frozenset[tuple[str, str]], out=sys.stdout) -> int:
    """Prints the verdict; 0 when the rule holds (known edges aside), 1 otherwise."""
    names, edges = edges_of(metadata)
    found = violations(names, edges)
    tolerated = [v for v in found if (v.src, v.dst) in known]
    forbidden = [v for v in found if (v.src, v.dst) not in known]
    for v in tolerated:
        print(
            f"check-deps: warning: known forbidden edge (KNOWN_UNTIL_FIXED): {v.describe()}",
            file=out,
        )
    seen = {(v.src, v.dst) for v in found}
    for a, b in sorted(known - seen):
        if a in names and b in names:
            print(
                f"check-deps: warning: KNOWN_UNTIL_FIXED lists {a} -> {b}, which is fixed: remove it",
                file=out,
            )
    for v in forbidden:
        print(f"check-deps: forbidden edge: {v.describe()}", file=out)
    pairs = len({(v.src, v.dst) for v in forbidden})
    if forbidden:
        print(
            f"check-deps: FAILED: {pairs} forbidden edge(s) between workspace crates "
            '(the rule: scripts/check_deps.py RULES, README "Dependency rule")',
            file=out,
        )
        return 1
    print(
        f"check-deps: ok: {len(names)} workspace crates, {len(edges)} edges between them keep "
        f"the dependency rule ({len(tolerated)} known violation(s) tolerated)",
        file=out,
    )
    return 0


# ---------------------------------------------------------------- fabricated graphs for tests


def fake_metadata(deps: dict[str, list[tuple]]) -> dict:
    """Metadata of a workspace whose crates are the keys of ``deps``; each value lists
    ``(crate, kind)`` or ``(crate, kind, optional)`` (kind ``normal``, ``build`` or ``dev``).
    Optional edges are declared only (not resolved), as cargo leaves them when no one enables
    the feature."""

    def pid(name: str) -> str:
        return f"path+file:///ws/crates/{name}#0.1.0"

    packages, nodes = [], []
    for name, ds in deps.items():
        declared, resolved = [], {}
        for d in ds:
            dst, kind, optional = (tuple(d) + (False,))[:3]
            declared.append(
                {
                    "name": dst,
                    "source": None,
                    "kind": None if kind == NORMAL else kind,
                    "optional": optional,
                    "rename": None,
                    "target": None,
                }
            )
            if not optional:
                resolved.setdefault(dst, []).append(
                    {"kind": None if kind == NORMAL else kind, "target": None}
                )
        packages.append({"id": pid(name), "name": name, "dependencies": declared})
        nodes.append(
            {
                "id": pid(name),
                "deps": [
                    {"name": d.replace("-", "_"), "pkg": pid(d), "dep_kinds": k}
                    for d, k in resolved.items()
                ],
            }
        )
    return {
        "packages": packages,
        "workspace_members": [pid(n) for n in deps],
        "resolve": {"nodes": nodes, "root": None},
    }


N, B, D = NORMAL, BUILD, DEV

#: `main` before the mpcc split (2026-12-22): mpcc reached the simulator, firmware and protocol
BEFORE_SPLIT = {
    "magnetics": [("magnetics", D)],
    "protocol": [("protocol", D)],
    "omni-track": [("magnetics", N)],
    "firmware": [("magnetics", N), ("protocol", N)],
    "sim": [("firmware", N), ("magnetics", N), ("protocol", N)],
    "mpcc": [("firmware", N), ("magnetics", N), ("protocol", N), ("sim", N)],
    "host": [
        ("firmware", N),
        ("magnetics", N),
        ("mpcc", N),
        ("omni-track", N),
        ("protocol", N),
        ("sim", N),
    ],
    "marlui-env": [],
    "marlui-py": [("marlui-env", N)],
}

#: issue 16's layout
TARGET = {
    "magnetics": [],
    "protocol": [],
    "omni-track": [("magnetics", N)],
    "firmware": [("magnetics", N), ("protocol", N), ("sim", D)],
    "sim": [("firmware", N), ("magnetics", N), ("protocol", N)],
    "board": [("protocol", N), ("sim", N, True), ("sim", D)],
    "haptics-ipc": [("protocol", N)],
    "omni-control": [("magnetics", N), ("omni-track", N), ("sim", D)],
    "mpcc": [("magnetics", N), ("sim", D)],
    "magpen-lab": [("mpcc", N), ("board", N), ("sim", N)],
    "host": [
        ("board", N),
        ("omni-control", N),
        ("mpcc", N),
        ("haptics-ipc", N),
        ("sim", N),
    ],
    "marlui-env": [],
    "marlui-py": [("marlui-env", N)],
}


#: the edges the split removed, as a known-edges set (tests the tolerance mechanism)
MPCC_EDGES = frozenset({("mpcc", "sim"), ("mpcc", "firmware"), ("mpcc", "protocol")})


def with_edges(graph: dict, *extra: tuple) -> dict:
    g = {k: list(v) for k, v in graph.items()}
    for src, *dep in extra:
        g[src].append(tuple(dep))
    return g


#: (name, graph, known, expected exit status, edges the output must name)
SELF_TESTS: tuple[tuple[str, dict, frozenset, int, tuple[str, ...]], ...] = (
    (
        "the graph before the split, its edges tolerated",
        BEFORE_SPLIT,
        MPCC_EDGES,
        0,
        (),
    ),
    (
        "the graph before the split, nothing tolerated",
        BEFORE_SPLIT,
        frozenset(),
        1,
        ("mpcc -> sim", "mpcc -> firmware", "mpcc -> protocol"),
    ),
    ("issue 16's layout", TARGET, frozenset(), 0, ()),
    (
        "mpcc -> sim",
        with_edges(TARGET, ("mpcc", "sim", N)),
        frozenset(),
        1,
        ("mpcc -> sim",),
    ),
    (
        "magnetics -> protocol",
        with_edges(TARGET, ("magnetics", "protocol", N)),
        frozenset(),
        1,
        ("magnetics -> protocol",),
    ),
    (
        "a leaf's dev-dependency",
        with_edges(TARGET, ("protocol", "magnetics", D)),
        frozenset(),
        1,
        ("protocol -> magnetics",),
    ),
    (
        "a build-dependency",
        with_edges(TARGET, ("omni-track", "haptics-ipc", B)),
        frozenset(),
        1,
        ("omni-track -> haptics-ipc",),
    ),
    (
        "transitively",
        with_edges(
            TARGET, ("omni-track", "omni-control", N), ("omni-control", "board", N)
        ),
        frozenset(),
        1,
        (
            "omni-control -> board",
            "omni-track -> board",
            "omni-track -> omni-control -> board",
        ),
    ),
    (
        "an optional edge on board",
        with_edges(TARGET, ("firmware", "board", N, True)),
        frozenset(),
        1,
        ("firmware -> board",),
    ),
    (
        "board -> sim not optional",
        with_edges(TARGET, ("board", "sim", N)),
        frozenset(),
        1,
        ("board -> sim",),
    ),
    (
        "haptics-ipc -> sim",
        with_edges(TARGET, ("haptics-ipc", "sim", N)),
        frozenset(),
        1,
        ("haptics-ipc -> sim",),
    ),
    (
        "tests may pull in sim",
        with_edges(TARGET, ("marlui-env", "sim", D), ("omni-track", "sim", D)),
        frozenset(),
        0,
        (),
    ),
    (
        "crates not there yet",
        BEFORE_SPLIT | {"mpcc": [("magnetics", N)]},
        frozenset(),
        0,
        (),
    ),
)


def self_test() -> int:
    """Runs SELF_TESTS; 0 when each gives its expected status and names its edges."""
    import io

    failures = 0
    for name, graph, known, status, expected in SELF_TESTS:
        buf = io.StringIO()
        got = check(fake_metadata(graph), known, out=buf)
        text = buf.getvalue()
        missing = [e for e in expected if e not in text]
        ok = got == status and not missing
        failures += not ok
        print(f"check-deps self-test: {'ok  ' if ok else 'FAIL'} {name} (exit {got})")
        if not ok:
            print(
                "  expected exit",
                status,
                "and",
                missing,
                "in:\n  " + text.replace("\n", "\n  "),
            )
    print(
        f"check-deps self-test: {len(SELF_TESTS) - failures}/{len(SELF_TESTS)} passed"
    )
    return 1 if failures else 0


def cargo_metadata(manifest_dir: Path) -> dict:
    proc = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--locked"],
        cwd=manifest_dir,
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"cargo metadata failed (exit {proc.returncode}):\n{proc.stderr.strip()}"
        )
    return json.loads(proc.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="check-deps", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--metadata", type=Path, help="read this `cargo metadata` JSON instead"
    )
    parser.add_argument(
        "--self-test",
        action="store_true",
        help="check the checker on fabricated graphs",
    )
    args = parser.parse_args(argv)
    if args.self_test:
        return self_test()
    try:
        if args.metadata:
            metadata = json.loads(args.metadata.read_text())
        else:
            metadata = cargo_metadata(Path(__file__).resolve().parent.parent)
    except (OSError, RuntimeError, json.JSONDecodeError) as e:
        print(f"check-deps: {e}", file=sys.stderr)
        return 2
    return check(metadata, KNOWN_UNTIL_FIXED)


if __name__ == "__main__":
    sys.exit(main())
