"""``LivePlotServer``: a small HTTP server (standard library, one thread) for the live plot page.

Routes (GET only):

* ``/`` — the page (``static/index.html``), which loads ``/live.js`` and the vendored uPlot;
* ``/static/...`` — files of ``static/`` (the page's script, uPlot and its licence);
* ``/layout.json`` — ``{"run", "title", "charts": [{"title", "unit", "series"}]}``;
* ``/data?run=R&since=N`` — ``{"run", "total", "rows": [[t, v1, v2, ...], ...]}``: the rows after
  the first N of run R (all rows of the current run if R is another run).

It listens on ``host`` (loopback, 127.0.0.1, unless told otherwise: ``magdrake run --host``
passes the Meshcat host, and Meshcat's warning covers both) and ``port`` (0: an ephemeral port).
No request leaves the machine: the page needs nothing but this server.
"""
from __future__ import annotations

import json
import threading
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from .buffer import PlotBuffer

__all__ = ["LivePlotServer", "STATIC"]

#: The page and its assets (package data).
STATIC = Path(__file__).resolve().parent / "static"

_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".md": "text/plain; charset=utf-8", "": "text/plain; charset=utf-8"}


class LivePlotServer:
    """Serves the live plot page and the rows of its :attr:`buffer` (a :class:`PlotBuffer`).

    Start on construction; :meth:`close` stops it.  ``url`` is the page's address.  The
    simulation side uses :meth:`start_run` and :meth:`push` (forwarded to the buffer).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, buffer: PlotBuffer | None = None):
        self.buffer = buffer if buffer is not None else PlotBuffer()
        handler = _make_handler(self.buffer)
        self._httpd = ThreadingHTTPServer((str(host), int(port)), handler)
        self._httpd.daemon_threads = True
        self.host = str(host)
        self.port = int(self._httpd.server_address[1])
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="magdrake-live-plots", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        h = self.host if ":" not in self.host else f"[{self.host}]"
        return f"http://{h}:{self.port}/"

    def start_run(self, charts, title: str = "") -> None:
        self.buffer.start(charts, title)

    def push(self, t: float, values) -> None:
        self.buffer.push(t, values)

    def close(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _make_handler(buffer: PlotBuffer):
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format, *args):  # no access log on the terminal
            pass

        def _send(self, code: int, body: bytes, ctype: str):
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, obj):
            self._send(200, json.dumps(obj, allow_nan=False, separators=(",", ":")).encode(), "application/json")

        def do_GET(self):
            u = urllib.parse.urlsplit(self.path)
            q = urllib.parse.parse_qs(u.query)
            if u.path in ("/", "/index.html"):
                return self._file(STATIC / "index.html")
            if u.path == "/layout.json":
                return self._json(buffer.layout())
            if u.path == "/data":
                try:
                    run, since = int(q.get("run", ["-1"])[0]), int(q.get("since", ["0"])[0])
                except ValueError:
                    return self._send(400, b"run and since must be integers", _TYPES[""])
                current = buffer.since(since)
                return self._json(current if current["run"] == run else buffer.since(0))
            if u.path.startswith("/static/"):
                path = (STATIC / urllib.parse.unquote(u.path[len("/static/"):])).resolve()
                if STATIC in path.parents and path.is_file():
                    return self._file(path)
            self._send(404, b"not found", _TYPES[""])

        def _file(self, path: Path):
            self._send(200, path.read_bytes(), _TYPES.get(path.suffix, "application/octet-stream"))

    return Handler
