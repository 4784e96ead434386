"""The page's HTTP server: the standard library's ThreadingHTTPServer on 127.0.0.1 only.

Every request carries the session's token, as the header ``X-Rectify-Token`` or the query
parameter ``token``, else 403. Bodies are JSON of at most :data:`MAX_BODY` bytes; a body
that is too large, not JSON or of the wrong shape is a 400 with ``{"error": message}``,
and the server goes on serving. The endpoints are documented in ``docs/pick.md``.
"""

from __future__ import annotations

import hmac
import json
import mimetypes
import secrets
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from rectify.errors import InputError, RectifyError, error_text
from rectify.pick.folder import PathRefused
from rectify.pick.session import Exists, NoFit, PickSession

__all__ = ["PickServer", "MAX_BODY", "HOST"]

#: The only address served.
HOST = "127.0.0.1"
#: Largest request body, in bytes.
MAX_BODY = 1 << 20
_DRAIN = 64 << 20  # a larger body is not read: the connection is closed after the answer
_STATIC = ("index.html", "pick.js", "pick.css")
#: The page runs its own script and style only, and no other site may frame it.
_CSP = ("default-src 'self'; img-src 'self' data:; connect-src 'self'; "
        "frame-ancestors 'none'; base-uri 'none'; form-action 'none'")


def _static(name: str) -> bytes:
    return resources.files("rectify.pick").joinpath("static", name).read_bytes()


class BadRequest(InputError):
    """A request the API does not take (body, parameters)."""


class PickServer(ThreadingHTTPServer):
    """Serves ``session`` on ``127.0.0.1:port`` (0: a free port); ``token`` default random.

    ``url`` is the address to open; :meth:`serve_forever` and :meth:`shutdown` as for any
    ``socketserver`` server, :meth:`start` serves in a background thread.
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, session: PickSession, port: int = 0, token: str | None = None):
        self.session = session
        self.token = token or secrets.token_urlsafe(24)
        try:
            super().__init__((HOST, port), _Handler)
        except OSError as exc:  # the port is taken, or not ours to bind
            session.tiles.wait()  # the background decode ends before the error does
            raise InputError(f"cannot serve on {HOST}:{port}: {exc.strerror or exc}") from None

    @property
    def port(self) -> int:
        return self.server_address[1]

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/?token={self.token}"

    def start(self) -> threading.Thread:
        """Serve in a daemon thread (stop with :meth:`shutdown`, then :meth:`server_close`)."""
        thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.05},
                                  name="rectify-pick", daemon=True)
        thread.start()
        return thread


def _int_param(query: dict, name: str, default: int | None = None) -> int:
    values = query.get(name)
    if not values:
        if default is None:
            raise BadRequest(f"missing query parameter {name!r}")
        return default
    try:
        return int(values[0])
    except ValueError:
        raise BadRequest(f"query parameter {name!r}: expected an integer, got "
                         f"{values[0][:40]!r}") from None


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive: the page asks for many tiles
    timeout = 60  # a stalled or idle connection gives its thread back
    disable_nagle_algorithm = True  # headers and body leave at once, no delayed-ACK wait
    server: PickServer

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass  # quiet: the command's output is its URL line

    # ------------------------------------------------------------------ plumbing

    def _send(self, status: int, body: bytes, kind: str, cache: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "private, max-age=3600" if cache else "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("X-Frame-Options", "DENY")
        if kind.startswith("text/html"):
            self.send_header("Content-Security-Policy", _CSP)
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, doc) -> None:
        self._send(status, json.dumps(doc).encode(), "application/json")

    def _error(self, status: int, message: str, **extra) -> None:
        self._json(status, {"error": message, **extra})

    def _authorised(self, query: dict) -> bool:
        given = self.headers.get("X-Rectify-Token") or (query.get("token") or [""])[0]
        return hmac.compare_digest(given.encode(), self.server.token.encode())

    def _body(self):
        """The request's JSON body (BadRequest when missing, too large or not JSON)."""
        if self.headers.get("Transfer-Encoding"):
            self.close_connection = True
            raise BadRequest("chunked bodies are not accepted: send a Content-Length")
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            self.close_connection = True
            raise BadRequest("expected a JSON body with a Content-Length") from None
        if length < 0:
            self.close_connection = True
            raise BadRequest(f"Content-Length {length}: expected a size in bytes")
        if length > MAX_BODY:
            self._drain(length)
            raise BadRequest(f"request body of {length:,} bytes, larger than the limit of "
                             f"{MAX_BODY:,}")
        data = self.rfile.read(length)
        try:
            return json.loads(data.decode("utf-8"))
        except UnicodeDecodeError:
            raise BadRequest("request body: expected UTF-8 JSON") from None
        except json.JSONDecodeError as e:
            raise BadRequest(f"request body, line {e.lineno}, column {e.colno}: invalid "
                             f"JSON: {e.msg}") from None
        except RecursionError:
            raise BadRequest("request body: invalid JSON: nested too deeply") from None

    def _drain(self, length: int) -> None:
        """Read and drop a refused body, so that the client reads the answer."""
        if length > _DRAIN:
            self.close_connection = True
            return
        while length > 0:
            chunk = self.rfile.read(min(length, 1 << 16))
            if not chunk:
                break
            length -= len(chunk)

    def _handle(self, method: str) -> None:
        url = urlsplit(self.path)
        query = parse_qs(url.query)
        if not self._authorised(query):
            self.close_connection = True
            self._error(HTTPStatus.FORBIDDEN, "missing or wrong token: open the address "
                        "`rectify pick` printed")
            return
        route = _ROUTES.get((method, url.path))
        if route is None:
            known = any(path == url.path for _, path in _ROUTES)
            status = HTTPStatus.METHOD_NOT_ALLOWED if known else HTTPStatus.NOT_FOUND
            self.close_connection = True  # a body, if any, is not read
            self._error(status, f"{method} {url.path}: no such endpoint")
            return
        try:
            route(self, query)
        except BrokenPipeError:
            self.close_connection = True
        except Exists as exc:
            self._error(HTTPStatus.CONFLICT, error_text(exc), exists=True)
        except PathRefused as exc:
            self._error(HTTPStatus.FORBIDDEN, error_text(exc))
        except NoFit as exc:
            self._error(HTTPStatus.UNPROCESSABLE_ENTITY, error_text(exc))
        except RectifyError as exc:
            self._error(HTTPStatus.BAD_REQUEST, error_text(exc))
        except MemoryError:
            self._error(HTTPStatus.INSUFFICIENT_STORAGE, "not enough memory")
        except Exception as exc:  # noqa: BLE001 - the server keeps serving whatever happens
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {error_text(exc)}")

    def do_GET(self):  # noqa: N802 - http.server's names
        self._handle("GET")

    def do_HEAD(self):  # noqa: N802
        self._handle("GET")

    def do_PUT(self):  # noqa: N802
        self._handle("PUT")

    def do_POST(self):  # noqa: N802
        self._handle("POST")

    # ------------------------------------------------------------------ endpoints

    def _page(self, query):
        text = _static("index.html").decode().replace("__TOKEN__", self.server.token)
        self._send(HTTPStatus.OK, text.encode(), "text/html; charset=utf-8")

    def _asset(self, query):
        name = urlsplit(self.path).path.rsplit("/", 1)[-1]
        kind = mimetypes.guess_type(name)[0] or "application/octet-stream"
        self._send(HTTPStatus.OK, _static(name), f"{kind}; charset=utf-8")

    def _state(self, query):
        self._json(HTTPStatus.OK, self.server.session.state())

    def _points(self, query):
        body = self._body()
        self._json(HTTPStatus.OK, self.server.session.set_points(body))

    def _overview(self, query):
        data = self.server.session.tiles.overview_bytes()
        self._send(HTTPStatus.OK, data, _image_kind(data), cache=True)

    def _tile(self, query):
        args = (_int_param(query, k) for k in ("level", "col", "row"))
        data = self.server.session.tiles.tile(*args)
        self._send(HTTPStatus.OK, data, _image_kind(data), cache=True)

    def _preview(self, query):
        data = self.server.session.preview(_int_param(query, "width", 512))
        self._send(HTTPStatus.OK, data, "image/png")

    def _save(self, query):
        body = _object(self._body(), ("path", "overwrite"))
        overwrite = body.get("overwrite", False)
        if not isinstance(overwrite, bool):
            raise BadRequest(f'"overwrite": expected true or false, got {overwrite!r}'[:120])
        self._json(HTTPStatus.OK, self.server.session.save(body.get("path"), overwrite))

    def _load(self, query):
        body = _object(self._body(), ("path",))
        self._json(HTTPStatus.OK, self.server.session.load(body.get("path")))

    def _survey(self, query):
        body = _object(self._body(), ("path", "text"))
        self._json(HTTPStatus.OK, self.server.session.survey(body.get("path"), body.get("text")))


def _object(doc, keys: tuple[str, ...]) -> dict:
    if not isinstance(doc, dict):
        raise BadRequest(f"request body: expected a JSON object with {', '.join(keys)}, got "
                         f"{type(doc).__name__}")
    unknown = sorted(set(doc) - set(keys))
    if unknown:
        raise BadRequest(f"request body: unknown key {unknown[0]!r}, expected "
                         f"{', '.join(keys)}"[:200])
    return doc


def _image_kind(data: bytes) -> str:
    return "image/png" if data.startswith(b"\x89PNG") else "image/jpeg"


_ROUTES = {
    ("GET", "/"): _Handler._page,
    **{("GET", f"/static/{name}"): _Handler._asset for name in _STATIC[1:]},
    ("GET", "/api/state"): _Handler._state,
    ("PUT", "/api/points"): _Handler._points,
    ("GET", "/api/overview"): _Handler._overview,
    ("GET", "/api/tile"): _Handler._tile,
    ("GET", "/api/preview"): _Handler._preview,
    ("POST", "/api/save"): _Handler._save,
    ("POST", "/api/load"): _Handler._load,
    ("POST", "/api/survey"): _Handler._survey,
}
