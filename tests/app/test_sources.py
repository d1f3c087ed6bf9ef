"""A live session's pipeline takes the nominal rate of its source when the source knows it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.services.host import LiveSession, build_source
from pipeline.recording import write_csv
from tests.app.conftest import small_recording


def _live(source: dict[str, Any], params: dict[str, Any] | None = None) -> LiveSession:
    spec = {"source": source, "exercise": "squats", "seed": 1, "params": params or {}}
    live = LiveSession(1, spec, [], store=None)
    live.source.close()
    return live


def test_simulator_and_recording_sessions_run_at_their_own_rate(tmp_path: Path) -> None:
    assert build_source({"kind": "simulator", "rate_hz": 40.0}, "squats").rate_hz == 40.0
    assert _live({"kind": "simulator", "rate_hz": 40.0}).pipe.rate_hz == 40.0
    assert _live({"kind": "simulator", "rate_hz": 40.0}, {"rate_hz": 50.0}).pipe.rate_hz == 50.0  # asked for
    path = tmp_path / "rec.csv"
    write_csv(small_recording(2.0), path)
    live = _live({"kind": "replay", "path": str(path)})
    assert abs(live.pipe.rate_hz - 100.0) < 1e-6


def test_a_serial_bridge_does_not_say_its_rate() -> None:
    source = build_source({"kind": "serial", "url": "loop://"}, "squats")
    try:
        assert source.rate_hz is None
    finally:
        source.close()
