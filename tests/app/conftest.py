"""Fixtures for the server tests: a real SQLite file in tmp_path with the real migrations."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from starlette.exceptions import StarletteDeprecationWarning

with warnings.catch_warnings():
    # starlette 1.10 prefers httpx2 for its TestClient; the pinned httpx works the same (see report).
    warnings.filterwarnings("ignore", "Using `httpx` with", StarletteDeprecationWarning)
    from fastapi.testclient import TestClient

from app.core.config import Settings
from app.main import create_app
from pipeline.recording import Recording
from pipeline.simulate import SimParams, simulate

ADMIN_USER = "admin"
ADMIN_PASSWORD = "admin-password-for-tests"


def make_settings(tmp_path: Path, **overrides: object) -> Settings:
    values: dict[str, object] = {
        "admin_user": ADMIN_USER,
        "admin_password": ADMIN_PASSWORD,
        "data_dir": tmp_path / "data",
        "database_url": "",
        "default_source": "none",
        "worker_processes": 0,
        "frontend_dir": tmp_path / "no-frontend",
        "log_level": "warning",
    }
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return make_settings(tmp_path)


def login(client: TestClient, username: str = ADMIN_USER, password: str = ADMIN_PASSWORD) -> dict[str, str]:
    """Log in; returns the Authorization header of the new bearer token (the cookies are cleared, so a
    client using these headers is a plain API client: no CSRF token needed)."""
    r = client.post("/api/auth/login", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    client.cookies.clear()
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def add_user(admin: TestClient, username: str, password: str = "clinician-password", **kw: object) -> None:
    r = admin.post("/api/users", json={"username": username, "password": password, **kw})
    assert r.status_code == 201, r.text


@contextlib.contextmanager
def authed_client(settings: Settings) -> Iterator[TestClient]:
    """A TestClient on a fresh app, signed in as the admin with a bearer token."""
    with TestClient(create_app(settings)) as c:
        c.headers.update(login(c))
        yield c


def plain_client(client: TestClient) -> TestClient:
    """Another client of the same running app, with no credentials and no second lifespan.

    It shares the app's event loop (the portal its lifespan runs on), as every connection to a real server
    does. A TestClient that is not entered runs each request on a new loop of its own; the app's loop-bound
    state (a 3-D scene's feed task, the hub's viewer queues) would then be created on one loop and awaited
    or woken from another.
    """
    other = TestClient(client.app)
    other.portal = client.portal
    return other


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """Signed in as the admin (bearer token)."""
    with authed_client(settings) as c:
        yield c


@pytest.fixture
def anon(settings: Settings) -> Iterator[TestClient]:
    """Not signed in."""
    with TestClient(create_app(settings)) as c:
        yield c


def small_recording(
    seconds: float = 4.0, *, seed: int = 0, magnetometer: bool = True, exercise: str = "squats"
) -> Recording:
    """A simulated recording (squats by default), sensor values rounded to 4 decimals like a real sensor
    log."""
    sim = simulate(
        SimParams(exercise=exercise, duration_s=seconds, magnetometer=magnetometer),  # type: ignore[arg-type]
        np.random.default_rng(seed),
    )
    rec = sim.recording

    def r(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.round(a, 4)

    return Recording(
        t=np.round(rec.t, 6),
        gyr1=r(rec.gyr1),  # type: ignore[arg-type]
        acc1=r(rec.acc1),  # type: ignore[arg-type]
        gyr2=r(rec.gyr2),  # type: ignore[arg-type]
        acc2=r(rec.acc2),  # type: ignore[arg-type]
        mag1=r(rec.mag1),
        mag2=r(rec.mag2),
    )
