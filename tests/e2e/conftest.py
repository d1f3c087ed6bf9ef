"""A real uvicorn server on a free loopback port, with a real SQLite file and real worker processes."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
import uvicorn

from app.core.config import Settings
from app.main import create_app


@dataclass
class LiveServer:
    base: str
    ws_base: str
    settings: Settings


def free_port() -> int:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def run_server(tmp_path: Path, *, worker_processes: int = 2) -> Iterator[LiveServer]:
    port = free_port()
    settings = Settings(
        data_dir=tmp_path / "data",
        default_source="none",
        worker_processes=worker_processes,
        frontend_dir=tmp_path / "no-frontend",
        host="127.0.0.1",
        port=port,
        log_level="warning",
    )
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.05)
    try:
        yield LiveServer(f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}", settings)
    finally:
        server.should_exit = True
        thread.join(timeout=60)


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with run_server(tmp_path_factory.mktemp("server")) as srv:
        # Both hosts import the pipeline before the first test measures anything.
        with httpx.Client(base_url=srv.base, timeout=30) as c:
            deadline = time.monotonic() + 60
            while not all(h["alive"] for h in c.get("/healthz").json()["hosts"]):
                assert time.monotonic() < deadline
                time.sleep(0.1)
        yield srv
