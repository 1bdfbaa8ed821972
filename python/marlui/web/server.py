"""The HTTP side of ``marlui serve``: the page's static files and a small JSON API.

Endpoints (every answer is JSON except the static files; errors are ``{"error": message}``
with status 400, or 409 for a click on an ended episode or a stale page, never a traceback):

* ``GET /api/config`` — tasks, interfaces (and which tasks each can drive)
* ``POST /api/session`` ``{"task"?, "interface"?}`` — a new session (one per browser tab) and
  its first episode; returns the state
* ``GET /api/state?session=ID`` — the state
* ``POST /api/click`` ``{"session", "slot", "step"?}`` — the person clicked ``slot``; ``step``
  (the clicks the page had seen) rejects a stale page with 409
* ``POST /api/next`` ``{"session", "task"?, "interface"?}`` — the next episode
"""

from __future__ import annotations

import json
import sys
import threading
import traceback
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlsplit

from marlui.web.session import RequestError, SessionStore

#: Files the server hands out: URL path -> (package resource, content type).
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/static/style.css": ("style.css", "text/css; charset=utf-8"),
}
MAX_BODY = 64 * 1024


def _static(name: str) -> bytes:
    return resources.files("marlui.web").joinpath("static", name).read_bytes()


class Handler(BaseHTTPRequestHandler):
    """One request; the server's ``store`` holds the sessions."""

    server: MarluiServer
    server_version = "marlui-web"
    sys_version = ""
    protocol_version = "HTTP/1.1"
    #: seconds a client may take to send its request (a stalled one is dropped)
    timeout = 30

    def log_message(self, format: str, *args: Any) -> None:
        if self.server.verbose:
            super().log_message(format, *args)

    def _send(self, status: int, body: bytes, ctype: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        # the request's body may be unread: end the connection rather than parse it next
        self.close_connection = True
        self._json(status, {"error": message})

    def _body(self) -> dict[str, Any]:
        length = self.headers.get("Content-Length")
        if length is None:
            raise RequestError("a JSON body is required (Content-Length missing)")
        try:
            n = int(length)
        except ValueError:
            raise RequestError("bad Content-Length") from None
        if not 0 <= n <= MAX_BODY:
            raise RequestError(f"the body must be at most {MAX_BODY} bytes")
        raw = self.rfile.read(n)
        try:
            obj = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise RequestError(f"bad JSON: {e}") from None
        if not isinstance(obj, dict):
            raise RequestError("the body must be a JSON object")
        return obj

    def _handle(self, fn: Any) -> None:
        try:
            fn()
        except RequestError as e:
            self._error(e.status, e.message)
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception:  # noqa: BLE001 - the server must stay up; the trace goes to stderr
            traceback.print_exc(file=sys.stderr)
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, "internal error")

    def do_GET(self) -> None:
        self._handle(self._get)

    def do_HEAD(self) -> None:
        self._handle(self._get)

    def do_POST(self) -> None:
        self._handle(self._post)

    def _get(self) -> None:
        url = urlsplit(self.path)
        store = self.server.store
        if url.path in STATIC:
            name, ctype = STATIC[url.path]
            self._send(HTTPStatus.OK, _static(name), ctype)
        elif url.path == "/api/config":
            self._json(HTTPStatus.OK, store.config())
        elif url.path == "/api/state":
            sid = parse_qs(url.query).get("session", [None])[0]
            s = store.get(sid)
            with s.lock:
                self._json(HTTPStatus.OK, s.state())
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no such page: {url.path[:80]}")

    def _post(self) -> None:
        path = urlsplit(self.path).path
        store = self.server.store
        if path not in ("/api/session", "/api/click", "/api/next"):
            self._error(HTTPStatus.NOT_FOUND, f"no such endpoint: {path[:80]}")
            return
        body = self._body()
        if path == "/api/session":
            s = store.create(body.get("task"), body.get("interface"))
        else:
            s = store.get(body.get("session"))
            with s.lock:
                if path == "/api/click":
                    s.click(body.get("slot"), body.get("step"), store.log)
                else:
                    store.next_task(s, body.get("task"), body.get("interface"))
        with s.lock:
            self._json(HTTPStatus.OK, s.state())


class MarluiServer(ThreadingHTTPServer):
    """A threading HTTP server over one :class:`SessionStore`."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(
        self, address: tuple[str, int], store: SessionStore, verbose: bool = False
    ):
        super().__init__(address, Handler)
        self.store = store
        self.verbose = verbose

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def start_thread(self) -> threading.Thread:
        """Serves in a daemon thread (tests); stop with :meth:`stop`."""
        t = threading.Thread(target=self.serve_forever, name="marlui-web", daemon=True)
        t.start()
        return t

    def stop(self) -> None:
        """Stops serving, logs the unfinished episodes and closes the log."""
        self.shutdown()
        self.server_close()
        self.store.close()
