"""Fixtures for the server tests: a real SQLite file in tmp_path with the real migrations."""

from __future__ import annotations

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


def make_settings(tmp_path: Path, **overrides: object) -> Settings:
    values: dict[str, object] = {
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


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


def small_recording(seconds: float = 4.0, *, seed: int = 0, magnetometer: bool = True) -> Recording:
    """A simulated squat recording, sensor values rounded to 4 decimals like a real sensor log."""
    sim = simulate(
        SimParams(exercise="squats", duration_s=seconds, magnetometer=magnetometer),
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
