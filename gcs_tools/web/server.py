"""``heli-gcs web``: the live view of the fleet in a browser, and the replay of a recorded run.

One HTTP server (the standard library's :class:`http.server.ThreadingHTTPServer`, one thread
per connection) serves the page (``gcs_tools/web/static``: one HTML, one JS, one CSS file, no
external library) and a small JSON API (``docs/web.md``):

``GET /``, ``/static/app.js``, ``/static/style.css``   the page
``GET /api/info``                  live or replay, where the frames come from, the commands offered
``GET /api/stream``                live: server-sent events, one ``frame`` event per frame (10 Hz by
                                   default), after one ``history`` event (the last minute of errors)
``GET /api/frame[?t=S]``           live: the newest frame; replay: the frame at link time S
``GET /api/errors``                live: the last minute of formation errors; replay: the whole run's
``POST /api/command/hold``, ``/api/command/land``  every follower heard: HOLD, or LAND; the answer
                                   is each vehicle's COMMAND_ACK. Nothing else is accepted: no arm,
                                   no takeoff, no mode, no parameter (404), no other method (405)

The live source is a :class:`gcs_tools.station.ground_station.GroundStation` that one thread owns: it
pumps the socket, asks every node heard for its ``GF_*`` parameters (its fence; PARAM_REQUEST_READ,
sent without waiting: the answers, and any PARAM_VALUE heard later, land in ``VehicleState.params``),
runs the commands the page asks for, and publishes a frame
(:func:`gcs_tools.web.fleet_view.build_frame`) every ``1 / rate`` s, also while a command waits for
its acknowledgements. Browser connections only read the published frames.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from concurrent.futures import Future
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

import numpy as np

from gcs_tools.station.action import Action
from gcs_tools.station.ground_station import Answer, GroundStation
from gcs_tools.web.fleet_view import (
    ERROR_WINDOW_S,
    FENCE_PARAMS,
    LEADER_FENCE_PARAMS,
    LOST_AFTER_S,
    SILENT_AFTER_S,
    ErrorHistory,
    build_frame,
)
from heliform.mavlink import heliform_dialect as mavlink

__all__ = ["COMMANDS", "FrameFeed", "LiveSource", "ReplaySource", "WebView", "to_json"]

M = mavlink
COMMANDS = {"hold": Action.hold, "land": Action.land}
"""What the page may ask for (methods of ``GroundStation.action``), each sent to every follower heard.
Nothing that arms or takes off."""
CONFIRM_HEADER = "X-Heliform-Confirm"
"""A command request carries this header, equal to the command's name: the page sets it after its
confirmation dialog. A form or link on another site cannot set it (the browser would need a CORS
preflight, which this server never grants), so it cannot command the fleet."""
COMMAND_TIMEOUT_S = 15.0
FENCE_ASK_S = 2.0
"""A fence parameter not heard yet is asked for again after this many wall seconds."""
_STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
           "/index.html": ("index.html", "text/html; charset=utf-8"),
           "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
           "/static/style.css": ("style.css", "text/css; charset=utf-8")}
_LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def _clean(value):
    """``value`` with numpy scalars made Python numbers and every non-finite float None (JSON has no NaN)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def to_json(value) -> str:
    """Compact JSON text of ``value``; NaN and infinities become null (browsers reject NaN)."""
    return json.dumps(_clean(value), separators=(",", ":"), allow_nan=False)


class FrameFeed:
    """The newest published frame, and a way to wait for the next one (many readers, one writer)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.seq = 0
        self.text: str | None = None
        self.closed = False

    def publish(self, text: str) -> int:
        with self._cond:
            self.seq += 1
            self.text = text
            self._cond.notify_all()
            return self.seq

    def wait(self, after_seq: int, timeout_s: float) -> tuple[int, str] | None:
        """The newest frame once its number is above ``after_seq``; None after ``timeout_s`` or on close."""
        with self._cond:
            self._cond.wait_for(lambda: self.closed or self.seq > after_seq, timeout_s)
            if self.closed or self.seq <= after_seq or self.text is None:
                return None
            return self.seq, self.text

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


class CommandRefusedError(Exception):
    """A command the source will not run: ``status`` is the HTTP status to answer with."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def _answer(answer: Answer) -> dict:
    """One vehicle's COMMAND_ACK for the page: ``result`` is the MAV_RESULT name, None without an answer."""
    results = M.enums["MAV_RESULT"]
    result = None
    if answer.result is not None:
        result = results[answer.result].name.removeprefix("MAV_RESULT_") if answer.result in results \
            else str(answer.result)
    return {"id": answer.system_id, "accepted": answer.accepted, "result": result, "text": answer.describe()}


class LiveSource:
    """Frames from a ground station, and the page's commands run on it.

    Parameters
    ----------
    gs : GroundStation
        Bound and ready; from :meth:`start` on, only this source's thread uses it.
    source : str
        Where it listens, for the page (``udp 127.0.0.1:14550``).
    rate_hz : float
        Frames published per second (wall).
    """

    mode = "live"

    def __init__(self, gs: GroundStation, source: str, rate_hz: float = 10.0) -> None:
        self.gs = gs
        self.source = source
        self.period_s = 1.0 / rate_hz
        self.feed = FrameFeed()
        self.history = ErrorHistory(ERROR_WINDOW_S)
        self._history_lock = threading.Lock()
        self._jobs: queue.Queue[tuple[str, Future]] = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = time.monotonic()
        self._next_frame = 0.0
        self._asked: set[int] = set()
        self._fence_asked: dict[int, float] = {}  # system id -> wall time of the last ask
        self.latest: dict | None = None
        self.frames_published = 0

    # -- the thread that owns the ground station -------------------------------------------
    def start(self) -> None:
        self._started = time.monotonic()
        self.gs.listeners.append(self._on_message)
        self._publish()
        self._thread = threading.Thread(target=self._run, name="heli-gcs-web-pump", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.feed.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                name, future = self._jobs.get_nowait()
            except queue.Empty:
                self.gs.pump(0.02)
                self._ask_heartbeats()
                self._ask_fences()
            else:
                self._execute(name, future)
            self._publish_if_due()

    def _on_message(self, _msg: object) -> None:  # inside pump(), also while a command waits
        self._publish_if_due()

    def _ask_heartbeats(self) -> None:
        """A node heard before its heartbeat is asked for one (as discovery does), so it shows at once."""
        for sysid, v in list(self.gs.vehicles.items()):
            if v.heartbeat is None and v.address is not None and sysid not in self._asked and not v.is_world:
                self._asked.add(sysid)
                self.gs.send_command(sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)

    def _ask_fences(self) -> None:
        """Every follower and the leader heard is asked for the ``GF_*`` parameters not heard from it yet
        (PARAM_REQUEST_READ by name, at most every :data:`FENCE_ASK_S`; the answers are not waited for)."""
        now = time.monotonic()
        for sysid, v in list(self.gs.vehicles.items()):
            if v.address is None or not (v.is_follower or v.is_leader):
                continue
            missing = [n for n in (LEADER_FENCE_PARAMS if v.is_leader else FENCE_PARAMS) if n not in v.params]
            if missing and now - self._fence_asked.get(sysid, -math.inf) >= FENCE_ASK_S:
                self._fence_asked[sysid] = now
                for name in missing:
                    self.gs.send(sysid, M.MAVLink_param_request_read_message(sysid, 1, name.encode(), -1))

    def _publish_if_due(self) -> None:
        if time.monotonic() >= self._next_frame:
            self._publish()

    def _publish(self) -> None:
        now = time.monotonic()
        self._next_frame = max(self._next_frame, now - self.period_s) + self.period_s  # on schedule, no bursts
        rows = self.gs.snapshot(now)
        link_us = self.gs.link_time_us()
        frame = build_frame(rows, now - self._started, self.source, link_time_s=link_us * 1e-6 if link_us else None,
                            quiet_s=now - self._started, seq=self.feed.seq + 1,
                            params={sysid: v.params for sysid, v in self.gs.vehicles.items()})
        with self._history_lock:
            self.history.add(frame)
        self.latest = frame
        self.feed.publish(to_json(frame))
        self.frames_published += 1

    def _execute(self, name: str, future: Future) -> None:
        try:
            ids = self.gs.followers()
            if not ids:
                raise CommandRefusedError(HTTPStatus.SERVICE_UNAVAILABLE,
                                          f"no vehicle heard on {self.source}: nothing to {name}")
            answers = COMMANDS[name](self.gs.action, ids)
            future.set_result({"command": name, "ok": all(a.accepted for a in answers),
                               "answers": [_answer(a) for a in answers]})
        except Exception as exc:  # answered to the page, never lost in the pump thread
            future.set_exception(exc)

    # -- what the HTTP threads call --------------------------------------------------------
    def command(self, name: str, timeout_s: float = COMMAND_TIMEOUT_S) -> dict:
        """Run ``name`` (a key of :data:`COMMANDS`) on every follower heard; the answers.

        Raises
        ------
        CommandRefusedError
            Nobody to command, or no answer in time.
        """
        future: Future = Future()
        self._jobs.put((name, future))
        try:
            return future.result(timeout_s)
        except TimeoutError:
            raise CommandRefusedError(HTTPStatus.GATEWAY_TIMEOUT, f"{name}: no result within {timeout_s:g} s") from None

    def errors(self) -> dict:
        with self._history_lock:
            return {"window_s": ERROR_WINDOW_S, "series": self.history.series()}

    def frame(self, _t: float | None = None) -> dict:
        return self.latest or build_frame([], 0.0, self.source)

    def info(self) -> dict:
        return {"mode": self.mode, "source": self.source, "commands": sorted(COMMANDS), "rate_hz": 1.0 / self.period_s,
                "silent_lost_after_s": SILENT_AFTER_S, "heartbeat_lost_after_s": LOST_AFTER_S,
                "error_window_s": ERROR_WINDOW_S}


class ReplaySource:
    """Frames of a recorded run (:func:`gcs_tools.web.replay.load_replay`), by link time."""

    mode = "replay"

    def __init__(self, replay) -> None:
        self.replay = replay
        self.source = replay.source
        self.feed = None
        self._errors = {"window_s": ERROR_WINDOW_S, "series": replay.error_series()}

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def frame(self, t: float | None = None) -> dict:
        return self.replay.frame_at(self.replay.t_start_s if t is None else t)

    def errors(self) -> dict:
        return self._errors

    def command(self, name: str, timeout_s: float = COMMAND_TIMEOUT_S) -> dict:
        raise CommandRefusedError(HTTPStatus.CONFLICT, f"{name}: this is a replay of a recorded run; there is no fleet "
                                                  "to command")

    def info(self) -> dict:
        return {"mode": self.mode, "source": self.source, "commands": [], "silent_lost_after_s": SILENT_AFTER_S,
                "heartbeat_lost_after_s": LOST_AFTER_S, "error_window_s": ERROR_WINDOW_S, "replay": self.replay.info()}


def _static_files() -> dict[str, tuple[bytes, str]]:
    folder = resources.files("gcs_tools").joinpath("web", "static")
    return {path: (folder.joinpath(name).read_bytes(), kind) for path, (name, kind) in _STATIC.items()}


class _Handler(BaseHTTPRequestHandler):
    server_version = "heli-gcs-web"
    protocol_version = "HTTP/1.0"  # one request per connection; the event stream ends with it
    view: WebView  # set on the subclass made per server

    # -- plumbing ----------------------------------------------------------------------------
    def log_message(self, format: str, *args) -> None:
        if self.view.verbose:
            super().log_message(format, *args)

    def _send(self, status: int, body: bytes, kind: str, headers: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for name, value in (headers or {}).items():
            self.send_header(name, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, value, headers: dict | None = None) -> None:
        self._send(status, to_json(value).encode(), "application/json", headers)

    def _error(self, status: int, message: str, headers: dict | None = None) -> None:
        self._json(status, {"error": message, "status": int(status)}, headers)

    # -- methods -----------------------------------------------------------------------------
    def do_GET(self) -> None:
        url = urlsplit(self.path)
        source = self.view.source
        try:
            if url.path in self.view.static:
                body, kind = self.view.static[url.path]
                self._send(HTTPStatus.OK, body, kind)
            elif url.path == "/api/info":
                self._json(HTTPStatus.OK, source.info())
            elif url.path == "/api/frame":
                self._json(HTTPStatus.OK, source.frame(self._time(url.query)))
            elif url.path == "/api/errors":
                self._json(HTTPStatus.OK, source.errors())
            elif url.path == "/api/stream":
                self._stream()
            elif url.path.startswith("/api/command/"):
                self._error(HTTPStatus.METHOD_NOT_ALLOWED, f"{url.path}: commands are POST requests",
                            {"Allow": "POST"})
            else:
                self._error(HTTPStatus.NOT_FOUND, f"{url.path}: no such page")
        except ValueError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except (BrokenPipeError, ConnectionResetError):
            pass

    do_HEAD = do_GET

    def do_POST(self) -> None:
        path = urlsplit(self.path).path
        name = path.removeprefix("/api/command/") if path.startswith("/api/command/") else None
        if name not in COMMANDS:
            self._error(HTTPStatus.NOT_FOUND, f"{path}: no such command; the page can only hold or land every "
                                              "follower (POST /api/command/hold, /api/command/land). Arm, take off "
                                              "and the rest are heli-gcs commands")
            return
        refusal = self._refuse_foreign(name)
        if refusal:
            self._error(HTTPStatus.FORBIDDEN, refusal)
            return
        length = int(self.headers.get("Content-Length") or 0)
        if length:
            self.rfile.read(min(length, 65536))  # the body carries nothing; read it so the client is not reset
        try:
            self._json(HTTPStatus.OK, self.view.source.command(name))
        except CommandRefusedError as exc:
            self._error(exc.status, str(exc))
        except Exception as exc:
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"{name} failed: {exc}")

    def _not_allowed(self) -> None:
        self._error(HTTPStatus.METHOD_NOT_ALLOWED, f"{self.command} {self.path}: not allowed (GET the page and its "
                                                   "data; POST /api/command/hold or /api/command/land)",
                    {"Allow": "GET, HEAD, POST"})

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _not_allowed

    # -- pieces --------------------------------------------------------------------------------
    def _refuse_foreign(self, name: str) -> str | None:
        """Why a command request does not come from this page after its confirmation (None: it does)."""
        host = self.headers.get("Host", "")
        if urlsplit(f"//{host}").hostname not in _LOCAL_HOSTS:
            return f"Host {host!r}: commands are taken only from the page on localhost"
        origin = self.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != host:
            return f"Origin {origin!r}: commands are taken only from the page itself"
        if self.headers.get(CONFIRM_HEADER, "").strip().lower() != name:
            return f"{name}: not confirmed (the page's confirmation sends {CONFIRM_HEADER}: {name})"
        return None

    @staticmethod
    def _time(query: str) -> float | None:
        values = parse_qs(query).get("t")
        if not values:
            return None
        try:
            t = float(values[0])
        except ValueError:
            raise ValueError(f"t={values[0]!r}: not a number of seconds") from None
        if not math.isfinite(t):
            raise ValueError(f"t={values[0]!r}: not a finite number of seconds")
        return t

    def _stream(self) -> None:
        feed = self.view.source.feed
        if feed is None:
            self._error(HTTPStatus.NOT_FOUND, "/api/stream: a replay has no live stream; GET /api/frame?t=S")
            return
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(b"retry: 1000\n\n")
        self.wfile.write(b"event: history\ndata: " + to_json(self.view.source.errors()).encode() + b"\n\n")
        self.wfile.flush()
        seq = 0
        while not self.view.closing.is_set():
            got = feed.wait(seq, 2.0)
            if got is None:
                if feed.closed:
                    return
                self.wfile.write(b": keep-alive\n\n")  # finds a closed connection
            else:
                seq, text = got
                self.wfile.write(f"id: {seq}\nevent: frame\ndata: {text}\n\n".encode())
            self.wfile.flush()


class WebView:
    """The HTTP server of the view over one source (:class:`LiveSource` or :class:`ReplaySource`).

    Parameters
    ----------
    source : LiveSource or ReplaySource
    port : int
        TCP port on 127.0.0.1 (0: the system picks one; see :attr:`port`).
    verbose : bool
        Log every request to stderr.

    Raises
    ------
    OSError
        The port is taken.
    """

    def __init__(self, source: LiveSource | ReplaySource, port: int = 8080, host: str = "127.0.0.1",
                 verbose: bool = False) -> None:
        self.source = source
        self.verbose = verbose
        self.static = _static_files()
        self.closing = threading.Event()
        handler = type("Handler", (_Handler,), {"view": self})
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def serve_forever(self) -> None:
        """Start the source and serve until :meth:`close` (from another thread) or an exception."""
        self.source.start()
        try:
            self.httpd.serve_forever(poll_interval=0.2)
        finally:
            self.closing.set()
            self.source.stop()

    def close(self) -> None:
        """Stop serving (from another thread than :meth:`serve_forever`'s) and free the port."""
        self.closing.set()
        self.httpd.shutdown()
        self.httpd.server_close()
