"""The HTTP side of ``marlui serve``: the page's static files and a small JSON API.

Endpoints (every answer is JSON except the static files; errors are ``{"error": message}``,
never a traceback, and quote at most a short excerpt of the request):

* ``GET /api/config`` — tasks, interfaces (and which tasks each can drive)
* ``POST /api/session`` ``{"task"?, "interface"?}`` — a new session (one per browser tab) and
  its first episode; returns the state
* ``GET /api/state?session=ID`` — the state
* ``POST /api/click`` ``{"session", "slot", "step"?}`` — the person clicked ``slot``; ``step``
  (the clicks the page had seen) rejects a stale page with 409
* ``POST /api/next`` ``{"session", "task"?, "interface"?}`` — the next episode

A POST is taken only from the page itself: its ``Host`` must be a local name of the server
(``localhost``, ``127.0.0.1``, ``[::1]``, the address it is bound to, or one allowed with
``--allow-host``; any port), and an ``Origin`` or ``Referer``, when sent, must be that same
origin; this defeats cross-site form posts and DNS rebinding. Its body must be
``Content-Type: application/json`` (UTF-8), a JSON object of at most :data:`MAX_BODY` bytes
nested at most :data:`MAX_DEPTH` deep, with a ``Content-Length``. GETs are not checked.

Status codes:

* 200 — the answer
* 400 — a bad request: the body is not UTF-8 or not JSON, nested too deep, not an object,
  or a ``Content-Length`` is missing or malformed (or a ``Transfer-Encoding`` is sent); an
  unknown session, task or interface, a bad or empty slot
* 403 — a POST with a foreign, missing or malformed ``Host``, ``Origin`` or ``Referer``
* 404 — no such page or endpoint
* 408 — the body did not arrive within :attr:`Handler.timeout` seconds
* 409 — a click on an ended episode or from a stale page
* 413 — a ``Content-Length`` above :data:`MAX_BODY` (the body is not read)
* 415 — a POST whose ``Content-Type`` is not ``application/json`` (or not UTF-8)
* 500 — a bug (the trace goes to stderr, the answer says only "internal error")
"""

from __future__ import annotations

import json
import re
import sys
import threading
import traceback
from collections.abc import Callable, Iterable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlsplit

from marlui.web.session import RequestError, SessionStore, excerpt

#: Files the server hands out: URL path -> (package resource, content type).
STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/static/style.css": ("style.css", "text/css; charset=utf-8"),
}
#: The POST endpoints.
POST_PATHS = ("/api/session", "/api/click", "/api/next")
#: Largest POST body in bytes (the API's bodies are a few hundred); a larger
#: ``Content-Length`` is answered with 413 without reading the body.
MAX_BODY = 64 * 1024
#: Deepest nesting of JSON arrays and objects in a POST body (the API's bodies are flat
#: objects); checked before parsing, so deep nesting cannot exhaust the recursion limit.
MAX_DEPTH = 16
#: Host names a POST's ``Host`` may have besides the address the server is bound to.
LOCAL_HOSTS = frozenset({"localhost", "127.0.0.1", "::1"})
#: Longest error message (a safety net: messages quote at most a short excerpt anyway).
MAX_ERROR_CHARS = 240

#: a JSON string, or an unterminated one to the end of the text
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*(?:"|\\?\Z)', re.DOTALL)
_JSON_BRACKET = re.compile(r"[\[\]{}]")
_JSON_TYPES: dict[type, str] = {
    dict: "an object",
    list: "an array",
    str: "a string",
    int: "a number",
    float: "a number",
    bool: "a boolean",
    type(None): "null",
}


def nested_deeper_than(text: str, limit: int) -> bool:
    """Whether JSON ``text`` nests arrays and objects deeper than ``limit`` (strings are
    skipped; a linear scan, so it is safe to run on any input before parsing)."""
    depth = 0
    for m in _JSON_BRACKET.finditer(_JSON_STRING.sub("", text)):
        if m.group() in "[{":
            depth += 1
            if depth > limit:
                return True
        else:
            depth -= 1
    return False


def split_authority(value: str) -> tuple[str, int | None] | None:
    """A ``Host`` header's (or a URL's authority's) host name, lower case and an IPv6 address
    without brackets, and port (None without one); None when malformed."""
    value = value.strip()
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            return None
        host, rest = value[1:end], value[end + 1 :]
    else:
        host, colon, port = value.partition(":")
        rest = colon + port
    if not host or "@" in host or any(c.isspace() for c in host):
        return None
    if rest in ("", ":"):
        return host.lower(), None
    digits = rest[1:]
    if rest[0] != ":" or not (digits.isascii() and digits.isdigit()) or len(digits) > 5:
        return None
    port = int(digits)
    return (host.lower(), port) if 0 < port < 65536 else None


def same_origin(url: str, host: tuple[str, int | None]) -> bool:
    """Whether ``url`` (an ``Origin`` or ``Referer``) is on ``host`` (a ``Host`` header's
    :func:`split_authority`); https counts too, for a server behind a TLS proxy."""
    try:
        parts = urlsplit(url.strip())
    except ValueError:  # e.g. an unclosed IPv6 bracket
        return False
    default = {"http": 80, "https": 443}.get(parts.scheme)
    there = split_authority(parts.netloc) if default else None
    return there is not None and (there[0], there[1] or default) == (
        host[0],
        host[1] or default,
    )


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
    #: a POST's body is still unread (see :meth:`_error`)
    _body_pending = False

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
        # a body of an acceptable size is read first: closing a connection with unread
        # data resets it, and the client might lose this answer
        if self._body_pending:
            self._body_pending = False
            try:
                n = self._content_length()
                if n:
                    self.rfile.read(n)
            except (RequestError, OSError):
                pass
        # the request's body may be unread: end the connection rather than parse it next
        self.close_connection = True
        if len(message) > MAX_ERROR_CHARS:
            message = message[: MAX_ERROR_CHARS - 1] + "…"
        self._json(status, {"error": message})

    def _check_host(self) -> None:
        """403 unless the ``Host`` is a local name of the server and an ``Origin`` or
        ``Referer`` is that same origin (defeats DNS rebinding and cross-site posts)."""
        hosts = self.headers.get_all("Host") or []
        if len(hosts) != 1:
            raise RequestError(
                "a POST needs exactly one Host header", HTTPStatus.FORBIDDEN
            )
        authority = split_authority(hosts[0])
        if authority is None or authority[0] not in self.server.allowed_hosts:
            raise RequestError(
                f"the Host {excerpt(hosts[0])} is not a local name of this server; "
                "open the page at localhost (or see --allow-host)",
                HTTPStatus.FORBIDDEN,
            )
        for name in ("Origin", "Referer"):
            for value in self.headers.get_all(name) or []:
                if not same_origin(value, authority):
                    raise RequestError(
                        f"cross-origin POST refused: {name} {excerpt(value)} "
                        f"is not http://{hosts[0].strip()[:40]}",
                        HTTPStatus.FORBIDDEN,
                    )

    def _check_content_type(self) -> None:
        """415 unless the body is declared ``application/json`` (UTF-8)."""
        ctypes = self.headers.get_all("Content-Type") or []
        if len(ctypes) != 1:
            raise RequestError(
                "a POST needs one Content-Type: application/json",
                HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
            )
        mtype, *params = ctypes[0].split(";")
        if mtype.strip().lower() != "application/json":
            raise RequestError(
                f"the body must be Content-Type: application/json, "
                f"not {excerpt(mtype.strip())}",
                HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
            )
        for param in params:
            key, _, value = param.partition("=")
            charset = value.strip().strip('"').lower()
            if key.strip().lower() == "charset" and charset not in ("utf-8", "utf8"):
                raise RequestError(
                    f"the body must be UTF-8, not charset {excerpt(charset)}",
                    HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
                )

    def _content_length(self) -> int:
        """The declared body size: 400 when missing or malformed, 413 above MAX_BODY."""
        if self.headers.get("Transfer-Encoding") is not None:
            raise RequestError(
                "Transfer-Encoding is not supported; send a Content-Length"
            )
        lengths = self.headers.get_all("Content-Length") or []
        if not lengths:
            raise RequestError("a JSON body is required (Content-Length missing)")
        value = lengths[0].strip()
        if len(lengths) > 1 or not (value.isascii() and value.isdigit()):
            raise RequestError(f"bad Content-Length: {excerpt(', '.join(lengths))}")
        if len(value) > 12 or int(value) > MAX_BODY:
            raise RequestError(
                f"the body must be at most {MAX_BODY} bytes",
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
            )
        return int(value)

    def _check_post(self) -> int:
        """Everything a POST is checked for before its body is read; its length."""
        self._check_host()
        path = urlsplit(self.path).path
        if path not in POST_PATHS:
            raise RequestError(
                f"no such endpoint: {excerpt(path, 80)}", HTTPStatus.NOT_FOUND
            )
        self._check_content_type()
        return self._content_length()

    def _body(self) -> dict[str, Any]:
        n = self._check_post()
        self._body_pending = False
        try:
            raw = self.rfile.read(n)
        except TimeoutError:
            raise RequestError(
                f"the body did not arrive within {self.timeout} s",
                HTTPStatus.REQUEST_TIMEOUT,
            ) from None
        if len(raw) < n:
            raise RequestError(f"the body ended after {len(raw)} of {n} bytes")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise RequestError(
                f"bad JSON: the body is not UTF-8 (byte 0x{raw[e.start]:02x} at {e.start})"
            ) from None
        if nested_deeper_than(text, MAX_DEPTH):
            raise RequestError(f"bad JSON: nested deeper than {MAX_DEPTH} levels")
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as e:
            raise RequestError(
                f"bad JSON: {e.msg} (line {e.lineno} column {e.colno}) "
                f"at {excerpt(e.doc[e.pos : e.pos + 40])}"
            ) from None
        except RecursionError:
            raise RequestError("bad JSON: nested too deep") from None
        except ValueError as e:  # e.g. an integer of more than 4300 digits
            raise RequestError(f"bad JSON: {excerpt(str(e), 80)}") from None
        if not isinstance(obj, dict):
            kind = _JSON_TYPES.get(type(obj), "not an object")
            raise RequestError(f"the body must be a JSON object, not {kind}")
        return obj

    def _handle(self, fn: Callable[[], None]) -> None:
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
        self._body_pending = True
        self._handle(self._post)

    def handle_expect_100(self) -> bool:
        # ``Expect: 100-continue``: refuse a POST before the client sends its body
        if self.command == "POST":
            try:
                self._check_post()
            except RequestError as e:
                self._error(e.status, e.message)
                return False
        return super().handle_expect_100()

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
        self,
        address: tuple[str, int],
        store: SessionStore,
        verbose: bool = False,
        allowed_hosts: Iterable[str] = (),
    ) -> None:
        super().__init__(address, Handler)
        self.store = store
        self.verbose = verbose
        #: the host names a POST's ``Host`` may have (see the module's docstring)
        self.allowed_hosts = frozenset(
            h.strip().strip("[]").lower()
            for h in (*LOCAL_HOSTS, address[0], self.server_address[0], *allowed_hosts)
            if h.strip()
        )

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
