"""Run the real app (create_app) with uvicorn in a thread, on a fixed free port so a browser
page survives a restart on the same URL."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import uvicorn


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    def __init__(self, data_dir: Path, port: int | None = None, **settings) -> None:
        self.data_dir = Path(data_dir)
        self.port = port or free_port()
        self.settings_kw = settings
        self.server: uvicorn.Server | None = None
        self.thread: threading.Thread | None = None
        self.app = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> LiveServer:
        from backend.app import create_app
        from backend.config import Settings

        settings = Settings(host="127.0.0.1", port=self.port, data_dir=self.data_dir,
                            viewer_port=0, **self.settings_kw)
        self.app = create_app(settings)
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning",
                                ws_max_size=64 * 1024 * 1024, lifespan="on")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
            self.thread.join(timeout=3)
            if self.thread.is_alive():  # open SSE streams hold a graceful shutdown
                self.server.force_exit = True
                self.thread.join(timeout=15)
            viewer = getattr(self.app.state, "viewer", None)
            if viewer is not None and viewer.server is not None:
                viewer.stop()
            self.server = None
