"""A live session's pipeline takes the nominal rate of its source when the source knows it, and what
its stamps are."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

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


def test_an_upload_stamped_by_a_host_in_packets_is_processed_as_the_cli_would(tmp_path: Path) -> None:
    """Packets of 4 samples stamped on arrival: the session takes the rate and the kind of stamps from
    the whole file, as ``process`` does (it took 10 kHz from the median interval and integrated the
    stamps' intervals before)."""
    rec = small_recording(4.0)
    k = np.arange(len(rec))
    t = rec.t[np.minimum((k // 4) * 4 + 3, len(rec) - 1)] + (k % 4) * 1e-4
    path = tmp_path / "bursts.csv"
    write_csv(dataclasses.replace(rec, t=t), path)
    live = _live({"kind": "replay", "path": str(path)})
    assert live.pipe.params.timestamps == "arrival"
    assert abs(live.pipe.rate_hz - 100.0) < 0.5
    plain = tmp_path / "plain.csv"
    write_csv(rec, plain)
    assert _live({"kind": "replay", "path": str(plain)}).pipe.params.timestamps == "sample"
    assert _live({"kind": "simulator"}).pipe.params.timestamps == "sample"
    # a serial bridge's stamps are judged on its first intervals, as its rate is
    source = build_source({"kind": "serial", "url": "loop://"}, "squats")
    try:
        assert source.timestamps == "auto"
    finally:
        source.close()
