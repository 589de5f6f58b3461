"""The panel's web server: Bokeh's server (Tornado) on a local address, the page at /, the downloads beside it.

    server = PanelServer(session, host="127.0.0.1", port=0)
    server.start_in_thread()        # tests; the command runs server.run() in its main thread
    server.url                      # http://127.0.0.1:PORT/
    server.stop()                   # the run stopped (outputs to 0), then the server

Every script the page loads is BokehJS, served by this server from the installed bokeh
package (its "server" resources): the page needs no internet. /run.csv is the run's log so
far (with t_actual, lateness and a column per knob), /diagram.yaml the diagram file with the
knobs' values written in.
"""

from __future__ import annotations

import asyncio
import os
import socket
import tempfile
import threading

DEFAULT_PORT = 5006
START_TIMEOUT_S = 10.0


def free_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _handlers(session):
    from tornado.web import RequestHandler

    class RunCsv(RequestHandler):
        def get(self):
            fd, tmp = tempfile.mkstemp(suffix=".csv")
            os.close(fd)
            try:
                session.write_csv(tmp)
                with open(tmp, "rb") as f:
                    body = f.read()
            finally:
                os.remove(tmp)
            self.set_header("Content-Type", "text/csv; charset=utf-8")
            self.set_header("Content-Disposition", f'attachment; filename="{session.checked.diagram.name}_run.csv"')
            self.write(body)

    class DiagramFile(RequestHandler):
        def get(self):
            base = os.path.splitext(os.path.basename(session.path))[0]
            self.set_header("Content-Type", "application/yaml; charset=utf-8")
            self.set_header("Content-Disposition", f'attachment; filename="{base}_panel.yaml"')
            self.write(session.diagram_text().encode("utf-8"))

    return [(r"/run\.csv", RunCsv), (r"/diagram\.yaml", DiagramFile)]


class PanelServer:
    """Bokeh's server for one session; views: the PanelView of each tab opened (for tests and figures)."""

    def __init__(self, session, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT):
        self.session = session
        self.host = host
        self.port = port or free_port(host)
        self.views: list = []
        self.server = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def _make(self):
        from bokeh.application import Application
        from bokeh.application.handlers.function import FunctionHandler
        from bokeh.server.server import Server

        from .page import PanelView

        def page(doc):
            self.views.append(PanelView(doc, self.session))

        origins = [f"{self.host}:{self.port}", f"localhost:{self.port}", f"127.0.0.1:{self.port}"]
        self.server = Server({"/": Application(FunctionHandler(page))}, port=self.port, address=self.host,
                             allow_websocket_origin=origins, extra_patterns=_handlers(self.session),
                             check_unused_sessions_milliseconds=2000, unused_session_lifetime_milliseconds=5000)
        self.server.start()
        return self.server

    def run(self, on_ready=None) -> None:
        """Serve in this thread until Ctrl-C or stop(); on_ready() once the server listens."""
        self._make()
        if on_ready is not None:
            self.server.io_loop.add_callback(on_ready)
        try:
            self.server.io_loop.start()
        finally:
            self.session.stop()

    def start_in_thread(self) -> "PanelServer":
        def serve():
            asyncio.set_event_loop(asyncio.new_event_loop())
            try:
                self._make()
            except BaseException as e:  # reported to the caller of start_in_thread
                self._error = e
                self._ready.set()
                return
            self.server.io_loop.add_callback(self._ready.set)
            self.server.io_loop.start()

        self._thread = threading.Thread(target=serve, name="gflow-panel-server", daemon=True)
        self._thread.start()
        self._ready.wait(START_TIMEOUT_S)
        if self._error is not None:
            raise self._error
        return self

    def stop(self) -> None:
        """Stop the run (outputs to 0), then the server."""
        self.session.stop()
        if self.server is None:
            return
        loop = self.server.io_loop

        def halt():
            self.server.stop()
            loop.stop()

        loop.add_callback(halt)
        if self._thread is not None:
            self._thread.join(START_TIMEOUT_S)
