"""The live viewer: meshcat's ZMQ/websocket bridge run in a background thread of this
process, bound to loopback addresses only (another interface only when asked for with
``allow_remote=True``), stopped cleanly; and the meshcat window that talks to it."""

from __future__ import annotations

import functools
import signal
import threading
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import meshcat

#: Where the live viewer listens.
HOST = "127.0.0.1"


def _is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is a loopback address (127.0.0.0/8, ::1)."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LiveServer:
    """meshcat's ZMQ/websocket bridge in a background thread, bound to 127.0.0.1 only.

    meshcat's own ``Visualizer()`` starts the bridge as a subprocess whose web server
    listens on every interface; this one binds both its HTTP/websocket port and its ZMQ
    port to ``host`` and owns no process. Use as a context manager or call :meth:`stop`.

    Attributes
    ----------
    web_url : str
        The viewer page, ``http://127.0.0.1:<port>/static/``.
    zmq_url : str
        Where :class:`meshcat.Visualizer` clients connect (``tcp://127.0.0.1:<port>``).
    """

    def __init__(self, host: str = HOST, start_timeout: float = 20.0, *, allow_remote: bool = False) -> None:
        if not (allow_remote or _is_loopback(host)):
            # A programming choice, not the user's input (no command exposes the host).
            raise ValueError(f"the preview server binds loopback addresses only, not {host!r} "
                             "(a viewer on other interfaces must be asked for explicitly: allow_remote=True)")
        self.host = host
        self.web_url: str = ""
        self.zmq_url: str = ""
        self._bridge = None
        self._http_servers: list = []
        self._loop = None
        self._error: BaseException | None = None
        self._ready = threading.Event()
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="meshcat-bridge", daemon=True)
        self._thread.start()
        if not self._ready.wait(start_timeout):
            raise RuntimeError("the meshcat bridge did not start in time")
        if self._error is not None:
            raise RuntimeError(f"the meshcat bridge failed to start: {self._error}") from self._error

    def _run(self) -> None:
        import asyncio

        import tornado.ioloop
        import tornado.web
        from meshcat.servers import zmqserver

        asyncio.set_event_loop(asyncio.new_event_loop())
        servers = self._http_servers
        host = self.host

        class _LoopbackApp(tornado.web.Application):
            def listen(self, port, address=host, **kwargs):
                server = super().listen(port, address=address, **kwargs)
                servers.append(server)
                return server

        class _LoopbackBridge(zmqserver.ZMQWebSocketBridge):
            def make_app(self):
                return _LoopbackApp([
                    (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
                     {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
                    (r"/", zmqserver.WebSocketHandler, {"bridge": self}),
                ])

        try:
            self._bridge = _LoopbackBridge(host=host)
            self._loop = tornado.ioloop.IOLoop.current()
            self.web_url = self._bridge.web_url
            self.zmq_url = self._bridge.zmq_url
        except BaseException as e:  # reported to the starting thread
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        try:
            self._loop.start()
        finally:
            self._loop.close(all_fds=True)
            self._stopped.set()

    def _shutdown(self) -> None:
        for server in self._http_servers:
            server.stop()
        for ws in list(self._bridge.websocket_pool):
            ws.close()
        self._bridge.zmq_stream.close(linger=0)
        self._loop.stop()

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stopped.is_set()

    @property
    def port(self) -> int:
        """The HTTP/websocket port."""
        return int(self._bridge.fileserver_port)

    def visualizer(self) -> meshcat.Visualizer:
        """A :class:`meshcat.Visualizer` connected to this server; ``close()`` stops it."""
        import meshcat

        return meshcat.Visualizer(window=_live_window(self))

    def stop(self, timeout: float = 10.0) -> None:
        """Close the sockets and end the bridge thread (idempotent)."""
        if self._loop is not None and self._thread.is_alive():
            self._loop.add_callback(self._shutdown)
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError("the meshcat bridge did not stop in time")

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


@functools.cache
def _live_window_class():
    # Defined on first use: meshcat (and zmq) are imported only by the code that needs them.
    from meshcat.visualizer import ViewerWindow

    class _Window(ViewerWindow):
        """A meshcat window on a :class:`LiveServer` (no subprocess, no URL printout)."""

        def __init__(self, server: LiveServer) -> None:
            self.server = server
            self.server_proc = None
            self.zmq_url = server.zmq_url
            self.web_url = server.web_url
            self.connect_zmq()

        def connect_zmq(self) -> None:
            import zmq

            self.zmq_socket = self.context.socket(zmq.REQ)
            # A stopped server must not hang the caller forever.
            self.zmq_socket.setsockopt(zmq.RCVTIMEO, 60_000)
            self.zmq_socket.setsockopt(zmq.LINGER, 0)
            self.zmq_socket.connect(self.zmq_url)

        def close(self) -> None:
            self.zmq_socket.close(linger=0)
            self.server.stop()

    return _Window


def _live_window(server: LiveServer) -> meshcat.visualizer.ViewerWindow:
    return _live_window_class()(server)



def wait_for_stop(server: LiveServer) -> None:
    """Block until Ctrl-C (SIGINT) or SIGTERM, or until the server dies; return normally
    then (SIGTERM is handled like Ctrl-C while waiting, in the main thread)."""
    def _term(signum, frame):
        raise KeyboardInterrupt

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _term)
    try:
        while server.running:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)

