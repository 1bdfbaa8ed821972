"""The ``marlui`` command: ``marlui SUBCOMMAND …``.

Each subcommand is a module with ``add_arguments(parser)`` and ``run(args) -> int``, imported
only when that subcommand is used (and for ``--help``), so the light install works without
the training dependencies. ``main`` returns the exit code: 0 ok, 1 a failure the subcommand
reports, 2 bad usage (argparse's convention); errors are one line on stderr, no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any

#: subcommand → module (``add_arguments(parser)``, ``run(args) -> int``, a docstring whose
#: first line is the help text)
SUBCOMMANDS: dict[str, str] = {
    "train": "marlui.train",
    "suggest": "marlui.suggest",
    "evaluate": "marlui.evaluate",
    "serve": "marlui.web",
    "sb3": "marlui.sb3",
}

#: what to install when a subcommand's module (or a dependency of it) is missing
_EXTRAS = {"train": 'pip install "./python[train]"'}


class CliError(Exception):
    """A failure to report as ``marlui SUBCOMMAND: error: …`` with exit code 1."""


def env_settings(pairs: Sequence[str]) -> dict[str, Any]:
    """``--env KEY=VALUE`` options as environment settings: ``true``/``false`` become
    booleans, numbers ints or floats, anything else stays a string (the environment checks
    keys and values)."""
    out: dict[str, Any] = {}
    for kv in pairs:
        k, sep, v = kv.partition("=")
        if not sep or not k:
            raise CliError(f"--env expects KEY=VALUE, got {kv!r}")
        out[k] = _setting(v)
    return out


def layer_sizes(s: str) -> list[int]:
    """An argparse type: hidden layer sizes like ``256,256``."""
    try:
        v = [int(x) for x in s.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected sizes like 256,256, got {s!r}"
        ) from None
    if not v or any(x < 1 for x in v):
        raise argparse.ArgumentTypeError(f"layer sizes must be positive, got {s!r}")
    return v


def strict_json(x: Any) -> Any:
    """``x`` with NaN and infinities as ``None``, recursively: JSON that every parser reads."""
    if isinstance(x, dict):
        return {k: strict_json(v) for k, v in x.items()}
    if isinstance(x, list):
        return [strict_json(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _setting(s: str) -> Any:
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(s)
        except ValueError:
            pass
    return s


def _load(name: str) -> ModuleType:
    module = SUBCOMMANDS[name]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        hint = _EXTRAS.get(name)
        if e.name == module:
            msg = f"subcommand '{name}' is not available in this install ({module} missing)"
        else:
            msg = f"subcommand '{name}' needs the Python package '{e.name}'"
        if hint:
            msg += f"; install it with: {hint}"
        raise CliError(msg) from None


def _help_line(name: str) -> str:
    try:
        doc = _load(name).__doc__ or ""
    except CliError as e:
        return f"(unavailable: {e})"
    return doc.strip().splitlines()[0] if doc.strip() else ""


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``marlui`` with ``argv`` (default ``sys.argv[1:]``) and returns the exit code."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="marlui",
        description="MARLUI: train, query and evaluate adaptive-UI agents.",
    )
    parser.add_argument(
        "command", choices=sorted(SUBCOMMANDS), help="subcommand (marlui CMD --help)"
    )
    if not args_in or args_in[0] in ("-h", "--help"):
        parser.print_help()
        print("\nsubcommands:")
        for name in SUBCOMMANDS:
            print(f"  {name:10s}{_help_line(name)}")
        return 0 if args_in else 2
    name, rest = args_in[0], args_in[1:]
    if name not in SUBCOMMANDS:
        try:
            parser.parse_args([name])
        except SystemExit as e:
            return int(e.code or 0)
    try:
        mod = _load(name)
    except CliError as e:
        print(f"marlui {name}: error: {e}", file=sys.stderr)
        return 1
    sub = argparse.ArgumentParser(
        prog=f"marlui {name}",
        description=(mod.__doc__ or "").strip() or None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    mod.add_arguments(sub)
    try:
        args = sub.parse_args(rest)
    except SystemExit as e:
        return int(e.code or 0)
    try:
        return int(mod.run(args) or 0)
    except KeyboardInterrupt:
        print(f"marlui {name}: interrupted", file=sys.stderr)
        return 130
    except (CliError, ValueError, OSError) as e:
        print(f"marlui {name}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
