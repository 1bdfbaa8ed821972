"""Web UI: a person does a task in the browser while the interface agent adapts the UI.

``marlui serve`` serves a local page where a person does the character-creation task or the
hierarchical photo menu with an interface agent adapting the UI after every click (or with the
static interface), logging every interaction as JSON Lines (format: python/README.md, "Web UI").

``python -m marlui.web [RUN_DIR] [--interface static|random|oracle] [--port P]``; the CLI's
``serve`` subcommand calls :func:`add_arguments` and :func:`run`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from marlui.web.server import MarluiServer
from marlui.web.session import (
    REFERENCE_INTERFACES,
    TASKS,
    InteractionLog,
    Interface,
    RequestError,
    Session,
    SessionStore,
    reference_interface,
    trained_interface,
)

__all__ = [
    "REFERENCE_INTERFACES",
    "TASKS",
    "InteractionLog",
    "Interface",
    "MarluiServer",
    "RequestError",
    "Session",
    "SessionStore",
    "add_arguments",
    "main",
    "make_server",
    "reference_interface",
    "run",
    "trained_interface",
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``marlui serve``."""
    parser.add_argument(
        "run_dir",
        nargs="?",
        metavar="RUN_DIR",
        help="a training run: its exported interface agent (RUN_DIR/export/) drives the UI "
        "and the log goes to RUN_DIR/interactions.jsonl",
    )
    parser.add_argument(
        "--interface",
        choices=REFERENCE_INTERFACES,
        help="use a reference interface instead of the trained agent (default without "
        "RUN_DIR: static)",
    )
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default %(default)s)"
    )
    parser.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a host name (or address) the page may be opened at besides localhost and "
        "the --host address, e.g. the machine's name for a study over the LAN; POSTs "
        "with another Host header are refused (repeatable)",
    )
    parser.add_argument(
        "--port",
        type=int,
        default=8000,
        help="port (default %(default)s; 0 picks a free one)",
    )
    parser.add_argument(
        "--log",
        type=Path,
        help="interaction log, JSON Lines, appended to "
        "(default RUN_DIR/interactions.jsonl, else ./interactions.jsonl)",
    )
    parser.add_argument(
        "--seed", type=int, help="seed of the episode seeds (default: from the OS)"
    )
    parser.add_argument(
        "--no-static",
        action="store_true",
        help="offer only the chosen interface (by default the page can switch to the static one)",
    )
    parser.add_argument("--verbose", action="store_true", help="log every HTTP request")


def make_server(
    run_dir: str | None = None,
    interface: str | None = None,
    host: str = "127.0.0.1",
    port: int = 0,
    log: Path | None = None,
    seed: int | None = None,
    offer_static: bool = True,
    verbose: bool = False,
    allowed_hosts: Sequence[str] = (),
) -> MarluiServer:
    """A server (not yet serving): the interface is ``interface`` (a reference policy) or
    else the trained agent of ``run_dir``, or the static interface without either.
    ``allowed_hosts``: host names a POST's ``Host`` may have besides the local ones."""
    if interface is not None:
        main_iface = reference_interface(interface)
    elif run_dir is not None:
        main_iface = trained_interface(run_dir)
    else:
        main_iface = reference_interface("static")
    interfaces = [main_iface]
    if offer_static and main_iface.name != "static":
        interfaces.append(reference_interface("static"))
    if log is None:
        log = (
            Path(run_dir) / "interactions.jsonl"
            if run_dir
            else Path("interactions.jsonl")
        )
    store = SessionStore(interfaces, InteractionLog(log), seed=seed)
    return MarluiServer(
        (host, port), store, verbose=verbose, allowed_hosts=allowed_hosts
    )


def run(args: argparse.Namespace) -> int:
    """Serves until interrupted (Ctrl-C)."""
    if args.run_dir is not None and not Path(args.run_dir).is_dir():
        print(f"marlui serve: {args.run_dir} is not a directory", file=sys.stderr)
        return 2
    try:
        server = make_server(
            run_dir=args.run_dir,
            interface=args.interface,
            host=args.host,
            port=args.port,
            log=args.log,
            seed=args.seed,
            offer_static=not args.no_static,
            verbose=args.verbose,
            allowed_hosts=args.allow_host,
        )
    except (OSError, ValueError, ImportError) as e:
        print(f"marlui serve: {e}", file=sys.stderr)
        return 1
    names = ", ".join(server.store.interfaces)
    print(
        f"marlui serve: {server.url} (interfaces: {names}; log: {server.store.log.path})",
        flush=True,
    )
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m marlui.web``."""
    parser = argparse.ArgumentParser(
        prog="python -m marlui.web", description=(__doc__ or "").split("\n\n")[0]
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))
