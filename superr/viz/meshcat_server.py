"""The meshcat server of :class:`superr.viz.meshcat.MeshcatScene`, bound to 127.0.0.1 only.

meshcat 0.3.2's own server binds its web port to every interface; this module runs the same
zmq/web bridge in a subprocess with a loopback-only ``listen``, and a watchdog that stops it
when the parent process dies.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
import warnings


def _meshcat():
    from ..optional import require

    with warnings.catch_warnings():  # meshcat 0.3 imports the deprecated zmq.eventloop
        warnings.simplefilter("ignore", DeprecationWarning)
        meshcat = require("meshcat", "the meshcat viewer")
    for sub in ("animation", "geometry", "transformations"):
        require(f"meshcat.{sub}", "the meshcat viewer")
    return meshcat


def _serve(parent: int) -> None:  # pragma: no cover - runs in the server subprocess
    """Meshcat's ZMQ/websocket bridge with both sockets bound to 127.0.0.1; it exits when
    its ``parent`` process is gone (even if that one was killed without cleaning up)."""
    import threading

    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    def watchdog():
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watchdog, daemon=True).start()

    class _LoopbackBridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address="127.0.0.1", **kw)
            return app

    bridge = _LoopbackBridge(host="127.0.0.1")
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    sys.stdout = sys.stderr = open(os.devnull, "w")  # nobody reads the pipe from here on
    bridge.run()


def _start_server(timeout=30.0):
    cmd = [sys.executable, "-u", "-c",
           f"from superr.viz.meshcat_server import _serve; _serve({os.getpid()})"]
    env = dict(os.environ)  # superr importable in the child even when not installed
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    urls, buf, deadline = {}, b"", time.monotonic() + timeout
    while len(urls) < 2:
        left = deadline - time.monotonic()
        if left <= 0 or proc.poll() is not None:
            _stop_server(proc)
            raise RuntimeError(f"the meshcat server did not start (exit code {proc.poll()})")
        if select.select([proc.stdout], [], [], min(left, 0.5))[0]:
            chunk = os.read(proc.stdout.fileno(), 4096)
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for ln in lines:
                key, _, val = ln.decode().strip().partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = val
    return proc, urls["zmq_url"], urls["web_url"]


def _stop_server(proc) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()
