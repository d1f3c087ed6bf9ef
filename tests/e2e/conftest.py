"""A real uvicorn server on a free loopback port, with a real SQLite file and real worker processes.

``LiveServer`` is signed in as the admin: ``srv.client()`` is an ``httpx.Client`` with the bearer token,
``srv.ws(path)`` a WebSocket URL with ``?token=``, ``srv.cookies`` the browser cookies of the login (for
browser tests: ``context.add_cookies(srv.browser_cookies())``). ``srv.login(user, password)`` signs in
anyone else.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn

from app.core.config import UVICORN_OPTIONS, Settings
from app.main import create_app

ADMIN_USER = "admin"
ADMIN_PASSWORD = "admin-password-for-tests"


@dataclass
class LiveServer:
    base: str
    ws_base: str
    settings: Settings
    token: str = ""
    cookies: dict[str, str] = field(default_factory=dict)

    def login(self, username: str = ADMIN_USER, password: str = ADMIN_PASSWORD) -> httpx.Response:
        with httpx.Client(base_url=self.base, timeout=30) as c:
            return c.post("/api/auth/login", json={"username": username, "password": password})

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    def client(self, **kw: Any) -> httpx.Client:
        """An API client signed in as the admin (bearer token)."""
        return httpx.Client(base_url=self.base, timeout=30, headers=self.headers, **kw)

    def ws(self, path: str) -> str:
        """``ws://.../path`` with the admin's ``?token=``."""
        sep = "&" if "?" in path else "?"
        return f"{self.ws_base}{path}{sep}token={self.token}"

    def browser_cookies(self) -> list[dict[str, Any]]:
        """The login cookies in Playwright's ``BrowserContext.add_cookies`` format."""
        return [
            {"name": k, "value": v, "url": self.base, "sameSite": "Strict", "httpOnly": k == "knee_session"}
            for k, v in self.cookies.items()
        ]


def free_port() -> int:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def run_server(tmp_path: Path, *, worker_processes: int = 2, **settings: Any) -> Iterator[LiveServer]:
    """The real server on a free port, signed in as the admin; ``settings`` override ``Settings`` fields."""
    port = free_port()
    config = Settings(
        data_dir=tmp_path / "data",
        default_source="none",
        worker_processes=worker_processes,
        frontend_dir=tmp_path / "no-frontend",
        host="127.0.0.1",
        port=port,
        log_level="warning",
        admin_user=ADMIN_USER,
        admin_password=ADMIN_PASSWORD,  # type: ignore[arg-type]
        **settings,
    )
    server = uvicorn.Server(
        uvicorn.Config(
            create_app(config), host="127.0.0.1", port=port, log_level="warning", **UVICORN_OPTIONS
        )
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.05)
    try:
        srv = LiveServer(f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}", config)
        r = srv.login()
        r.raise_for_status()
        srv.token = r.json()["access_token"]
        srv.cookies = dict(r.cookies)
        yield srv
    finally:
        server.should_exit = True
        thread.join(timeout=60)


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with run_server(tmp_path_factory.mktemp("server")) as srv:
        # Both hosts import the pipeline before the first test measures anything.
        with srv.client() as c:
            deadline = time.monotonic() + 60
            while not all(h["alive"] for h in c.get("/healthz").json()["hosts"]):
                assert time.monotonic() < deadline
                time.sleep(0.1)
        yield srv
