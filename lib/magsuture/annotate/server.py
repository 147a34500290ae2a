"""The annotator's local web server (standard library only) and its JSON API.

The server binds to 127.0.0.1 only and answers only requests whose ``Host``
is this server (no DNS rebinding); edits must be JSON POSTs from its own page
(a cross-site form cannot send them). API (``ROW`` = the values named by
:data:`magsuture.annotate.session.ROW_FIELDS`, NaN as null):

=========================  =====================================================
``GET /``                  the page (``static/index.html``, self-contained)
``GET /api/state``         video, frame count, decoding progress, dish, category,
                           tissue, snapping length, current frame, review order
``GET /api/labels``        ``{"fields": [...], "rows": [ROW, ...]}``, every frame
``GET /api/frame/<i>.jpg`` frame ``i`` as JPEG (503 + Retry-After while not decoded)
``POST /api/label``        ``{"frame", "tail": [u, v], "tip": [u, v], "snap",
                           "tip_visible", "tail_visible"}``
``POST /api/absent``       ``{"frame"}``: needle not visible
``POST /api/clear``        ``{"frame"}``
``POST /api/keyframe``     ``{"frame", "keyframe": bool}``
``POST /api/visibility``   ``{"frame", "tip_visible"?, "tail_visible"?}``
``POST /api/category``     ``{"category": "A".."D" or ""}``
``POST /api/tissue``       ``{"action": "add"|"update"|"delete"|"split", "index",
                           "vertices", "first_frame", "last_frame", "frame"}``
``POST /api/undo``, ``/api/redo``
``POST /api/current``      ``{"frame"}``: where the person is (for resume)
=========================  =====================================================

Every POST answers ``{"ok": true, "changed": {i: ROW}, ...}`` once the edit is
on disk, 400 ``{"error"}`` for a bad request (a malformed ``Content-Length``, a
frame that is not an integer inside the video, a coordinate that is not finite
or lies beyond :data:`~magsuture.annotate.session.COORDINATE_REACH` image sizes,
a flag that is not true/false), 411 for a body without a length, 413 for a body
over :data:`MAX_BODY_BYTES` (not read), 409 ``{"error"}`` when the file may not
be written (:class:`ConflictError`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any

from magsuture.errors import InputError
from magsuture.formats.labels import CATEGORIES, ORIGIN
from magsuture.annotate.frame_cache import FrameCache
from magsuture.annotate.session import ROW_FIELDS, AnnotationSession, ConflictError, as_flag

__all__ = ["AnnotationServer", "HOST", "CATEGORY_NAMES", "MAX_BODY_BYTES", "page_html"]

log = logging.getLogger(__name__)
HOST = "127.0.0.1"
CATEGORY_NAMES = dict(zip(CATEGORIES, (
    "no/low blood, no tissue",
    "heavy blood, no tissue",
    "no/low blood, with tissue",
    "heavy blood, with tissue",
)))
"""Paper Sec. V-B, shown beside the category selector."""
_FRAME_RE = re.compile(r"^/api/frame/(\d+)\.jpg$")
MAX_BODY_BYTES = 4 * 2**20
"""Largest request body read: an edit is a few hundred bytes, a big tissue polygon a few kB."""
_DIGITS = re.compile(r"^[0-9]{1,19}$")


def page_html() -> bytes:
    """The annotator page, a package data file."""
    return resources.files("magsuture.annotate").joinpath("static/index.html").read_bytes()


class _HTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    app: "AnnotationServer"


class AnnotationServer:
    """Serve one session's page, frames and API on 127.0.0.1.

    Parameters
    ----------
    session : AnnotationSession
    frames : FrameCache
        Started (or about to be); once it has decoded the whole video the
        session's frame count is corrected to the decoded count.
    port : int
        0 picks a free port.

    Raises
    ------
    InputError
        When the port is taken.
    """

    def __init__(self, session: AnnotationSession, frames: FrameCache, *, port: int = 0) -> None:
        self.session = session
        self.frames = frames
        try:
            self.httpd = _HTTPServer((HOST, int(port)), _Handler)
        except OSError as exc:
            raise InputError(f"--port {port}: cannot listen on {HOST}:{port} ({exc.strerror or exc}); pick another port or 0") from None
        self.httpd.app = self
        self.port = int(self.httpd.server_address[1])
        p = Path(frames.path)
        st = p.stat()
        self.token = hashlib.sha1(f"{p.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:12]
        self._thread: threading.Thread | None = None
        self._served = False
        self._watcher = threading.Thread(target=self._fix_frame_count, name="frame-count", daemon=True)
        self._watcher.start()

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def _fix_frame_count(self) -> None:
        self.frames.wait_done()
        n = self.frames.n_frames
        # A video that failed mid-way keeps its rows: the frames after the failure may be fine elsewhere.
        if n and self.frames.error is None:
            try:
                self.session.resize(n)
            except Exception as exc:  # noqa: BLE001 - the page shows the old count; the labels stay safe
                log.error("could not adapt the labels to %d decoded frames: %s", n, exc)

    def serve_forever(self) -> None:
        """Serve until :meth:`shutdown` (or Ctrl-C in the caller)."""
        self._served = True
        self.httpd.serve_forever(poll_interval=0.2)

    def start(self) -> "AnnotationServer":
        """Serve in a background thread; returns self."""
        self._served = True
        self._thread = threading.Thread(target=self.serve_forever, name="annotate-http", daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        """Stop serving and close the socket (the session stays open: close it yourself)."""
        if self._served:  # shutdown() would wait forever for a loop that never ran
            self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def state(self) -> dict[str, Any]:
        s = self.session
        L = s.labels
        dish = None
        if L.dish is not None:
            dish = {"center_px": list(L.dish.center_px), "radius_px": L.dish.radius_px, "mm_per_px": L.dish.mm_per_px}
        return {
            "video": Path(L.video).name,
            "video_path": str(self.frames.path),
            "labels_path": str(s.path),
            "token": self.token,
            "n_frames": s.n_frames,
            "n_decoded": self.frames.n_decoded,
            "decoding_done": self.frames.done,
            "decode_error": None if self.frames.error is None else str(self.frames.error),
            "fps": L.fps,
            "width": L.frame_size[0],
            "height": L.frame_size[1],
            "categories": CATEGORY_NAMES,
            "dish": dish,
            "needle_length_mm": L.needle_length_mm,
            "length_px": s.length_px,
            "current_frame": s.current_frame,
            "unsure": None if s.unsure is None else [None if u != u else round(float(u), 3) for u in s.unsure],
            "review_order": s.review_order() if s.unsure is not None else None,
            "origin_names": {str(v): k for k, v in ORIGIN.items()},
            "row_fields": list(ROW_FIELDS),
            **self.edit_state(),
        }

    def edit_state(self) -> dict[str, Any]:
        s = self.session
        return {
            "category": s.labels.category,
            "tissue": s.tissue_json(),
            "snap_length_px": s.snap_length_px,
            "summary": s.summary(),
            "can_undo": s.can_undo,
            "can_redo": s.can_redo,
            "version": s.version,
        }

    def post(self, op: str, body: dict[str, Any]) -> dict[str, Any]:
        s = self.session
        changed: list[int] = []
        extra: dict[str, Any] = {}
        if op == "label":
            changed = s.label(body.get("frame"), body.get("tail"), body.get("tip"), snap=as_flag("snap", body.get("snap", False)),
                              tip_visible=body.get("tip_visible", True), tail_visible=body.get("tail_visible", True))
        elif op == "absent":
            changed = s.mark_absent(body.get("frame"))
        elif op == "clear":
            changed = s.clear(body.get("frame"))
        elif op == "keyframe":
            changed = s.set_keyframe(body.get("frame"), as_flag("keyframe", body.get("keyframe", True)))
        elif op == "visibility":
            changed = s.set_visibility(body.get("frame"), tip_visible=body.get("tip_visible"), tail_visible=body.get("tail_visible"))
        elif op == "category":
            s.set_category(str(body.get("category") or ""))
        elif op == "tissue":
            action = body.get("action")
            if action == "add":
                extra["index"] = s.add_tissue(body.get("vertices"), first_frame=body.get("first_frame"), last_frame=body.get("last_frame"))
            elif action == "update":
                s.update_tissue(body.get("index"), vertices=body.get("vertices"), first_frame=body.get("first_frame"),
                                last_frame=body["last_frame"] if "last_frame" in body else "keep")
            elif action == "delete":
                s.delete_tissue(body.get("index"))
            elif action == "split":
                extra["index"] = s.split_tissue(body.get("index"), body.get("frame"))
            else:
                raise InputError(f"tissue action {action!r}; expected add, update, delete or split")
        elif op == "undo":
            changed = s.undo()
        elif op == "redo":
            changed = s.redo()
        elif op == "current":
            s.set_current_frame(body.get("frame"))
        else:
            raise LookupError(op)
        return {"ok": True, "changed": {str(k): v for k, v in s.rows(changed).items()}, **extra, **self.edit_state()}


class _Handler(BaseHTTPRequestHandler):
    server: _HTTPServer
    protocol_version = "HTTP/1.1"
    timeout = 60  # seconds a connection may idle (a body announced but never sent cannot hold a thread forever)

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        log.debug("%s %s", self.address_string(), format % args)

    def _send(self, status: int, body: bytes, content_type: str, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj, allow_nan=False).encode(), "application/json", {"Cache-Control": "no-store"})

    def _host_ok(self) -> bool:
        port = self.server.app.port
        allowed = {f"{HOST}:{port}", f"localhost:{port}"}
        if self.headers.get("Host", "") not in allowed:
            self._json(HTTPStatus.FORBIDDEN, {"error": "unexpected Host header; open the URL the annotator printed"})
            return False
        return True

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        if not self._host_ok():
            return
        app = self.server.app
        path = self.path.split("?", 1)[0]
        try:
            if path in ("/", "/index.html"):
                self._send(HTTPStatus.OK, page_html(), "text/html; charset=utf-8", {"Cache-Control": "no-store"})
            elif path == "/api/state":
                with app.session.mutex:
                    self._json(HTTPStatus.OK, app.state())
            elif path == "/api/labels":
                with app.session.mutex:
                    self._json(HTTPStatus.OK, {"fields": list(ROW_FIELDS), "rows": app.session.rows(), "version": app.session.version})
            elif (m := _FRAME_RE.match(path)) is not None:
                self._frame(int(m.group(1)))
            elif path == "/favicon.ico":
                self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
            else:
                self._json(HTTPStatus.NOT_FOUND, {"error": f"no such page {path}"})
        except (BrokenPipeError, ConnectionResetError):
            pass

    do_HEAD = do_GET

    def _frame(self, i: int) -> None:
        frames = self.server.app.frames
        data = frames.jpeg(i, timeout=5.0)
        if data is None:
            if frames.done:
                self._json(HTTPStatus.NOT_FOUND, {"error": f"frame {i} lies past the video's {frames.n_decoded} frames"})
            else:
                self._send(HTTPStatus.SERVICE_UNAVAILABLE, b"decoding", "text/plain", {"Retry-After": "1", "Cache-Control": "no-store"})
            return
        self._send(HTTPStatus.OK, data, "image/jpeg", {"Cache-Control": "private, max-age=86400, immutable"})

    def _refuse_body(self, status: int, message: str) -> None:
        # The body stays unread, so the connection cannot carry another request.
        self.close_connection = True
        self._json(status, {"error": message})

    def _body_length(self) -> int | None:
        """The request's Content-Length when it is sane; else answers 400/411/413 and returns None."""
        if "chunked" in (self.headers.get("Transfer-Encoding") or "").lower():
            self._refuse_body(HTTPStatus.LENGTH_REQUIRED, "send the edit with a Content-Length, not chunked")
            return None
        values = self.headers.get_all("Content-Length") or []
        if not values:
            return 0
        text = values[0].strip()
        if len(set(v.strip() for v in values)) > 1 or not _DIGITS.match(text):
            self._refuse_body(HTTPStatus.BAD_REQUEST, f"malformed Content-Length {values[0][:40]!r}; expected a number of bytes")
            return None
        length = int(text)
        if length > MAX_BODY_BYTES:
            self._refuse_body(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                              f"request body too large: {length} bytes; an edit is at most {MAX_BODY_BYTES} bytes")
            return None
        return length

    def do_POST(self) -> None:  # noqa: N802 - http.server's name
        if not self._host_ok():
            return
        app = self.server.app
        origin = self.headers.get("Origin")
        if origin is not None and origin not in (f"http://{HOST}:{app.port}", f"http://localhost:{app.port}"):
            self._refuse_body(HTTPStatus.FORBIDDEN, f"edits come only from the annotator's own page, not {origin}")
            return
        if not (self.headers.get("Content-Type") or "").startswith("application/json"):
            self._refuse_body(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "send the edit as application/json")
            return
        length = self._body_length()
        if length is None:
            return
        try:
            body = json.loads(self.rfile.read(length) or b"{}") if length else {}
            if not isinstance(body, dict):
                raise InputError("the request body must be a JSON object")
        except (ValueError, InputError) as exc:
            self._json(HTTPStatus.BAD_REQUEST, {"error": f"bad request body: {exc}"})
            return
        path = self.path.split("?", 1)[0]
        if not path.startswith("/api/"):
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such endpoint {path}"})
            return
        try:
            self._json(HTTPStatus.OK, app.post(path[len("/api/"):], body))
        except LookupError:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such endpoint {path}"})
        except ConflictError as exc:
            log.error("%s", exc)
            self._json(HTTPStatus.CONFLICT, {"error": str(exc)})
        except InputError as exc:
            self._json(HTTPStatus.BAD_REQUEST, {"error": str(exc)})
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as exc:  # noqa: BLE001 - the page must hear about it; the labels on disk are intact
            log.exception("annotate: %s failed", path)
            self._json(HTTPStatus.INTERNAL_SERVER_ERROR, {"error": f"{exc.__class__.__name__}: {exc} (nothing was saved)"})

