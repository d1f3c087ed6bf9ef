"""A failing session is marked failed with its reason; the server and the other sessions carry on."""

from __future__ import annotations

import itertools
import os
import signal
import socket
import threading
import time
from pathlib import Path

from sqlmodel import Session

from app import crud
from app.models import KneeSession
from app.services.serial_protocol import format_line
from app.services.sources import SerialSource
from tests.app.conftest import authed_client, make_settings
from tests.app.test_serial_protocol import ROW


def _wait(pred, timeout_s: float = 60.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_killed_host_process_fails_only_its_sessions(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, worker_processes=2)
    with authed_client(settings) as c:
        a = c.post("/api/sessions?start=true", json={"source": {"kind": "simulator"}}).json()["id"]
        b = c.post("/api/sessions?start=true", json={"source": {"kind": "simulator"}}).json()["id"]
        manager = c.app.state.manager  # type: ignore[attr-defined]
        host_a = next(h for h in manager.hosts if a in h.sessions)
        assert b not in host_a.sessions  # spread over the two hosts
        _wait(lambda: (c.get(f"/api/sessions/{b}").json()["live"] or {}).get("samples", 0) > 50)
        os.kill(host_a.worker.pid, signal.SIGKILL)
        _wait(lambda: c.get(f"/api/sessions/{a}").json()["status"] == "failed")
        failed = c.get(f"/api/sessions/{a}").json()
        assert "died" in failed["failure_reason"]
        n_before = c.get(f"/api/sessions/{b}").json()["live"]["samples"]
        _wait(lambda: c.get(f"/api/sessions/{b}").json()["live"]["samples"] > n_before + 50)
        _wait(lambda: host_a.alive())  # restarted
        again = c.post("/api/sessions?start=true", json={"source": {"kind": "simulator"}}).json()
        assert again["status"] == "running"
        assert c.post(f"/api/sessions/{b}/stop").json()["status"] == "stopped"
        assert c.get("/healthz").status_code == 200


def test_source_that_cannot_start_fails_with_reason(tmp_path: Path) -> None:
    settings = make_settings(tmp_path)
    with authed_client(settings) as c:
        ok = c.post("/api/sessions?start=true", json={"source": {"kind": "simulator"}}).json()["id"]
        csv = tmp_path / "gone.csv"
        # A replay whose file vanished between upload and start (stored directly, as the upload route does).
        with Session(c.app.state.engine) as db:  # type: ignore[attr-defined]
            row = crud.create_session(
                db,
                KneeSession(
                    exercise="free", source_kind="replay", source={"kind": "replay", "path": str(csv)}
                ),
            )
        r = c.post(f"/api/sessions/{row.id}/start")
        assert r.status_code == 200
        _wait(lambda: c.get(f"/api/sessions/{row.id}").json()["status"] == "failed")
        assert "gone.csv" in c.get(f"/api/sessions/{row.id}").json()["failure_reason"]
        assert c.get(f"/api/sessions/{ok}").json()["status"] == "running"
        assert c.post(f"/api/sessions/{ok}/stop").json()["status"] == "stopped"


def test_serial_source_reconnects_after_the_port_goes_away() -> None:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]

    def serve() -> None:
        # Two connections streaming at ~100 Hz; the first is dropped after 0.3 s. (pyserial discards what
        # arrived before its open() finished, like a real port: a bridge streams continuously anyway.)
        for t0 in (1.0, 2.0):
            try:
                conn, _ = srv.accept()
            except OSError:  # the test closed the listening socket
                return
            with conn:
                for k in range(30):
                    try:
                        conn.sendall(format_line([t0 + k * 0.01, *ROW[1:]]))
                    except OSError:  # the client went away first
                        break
                    time.sleep(0.01)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    src = SerialSource(f"socket://127.0.0.1:{port}")
    got: list[float] = []
    events: list[str] = []

    def progress() -> bool:
        got.extend(s.t for _, s in src.poll(100))
        events.extend(k for k, _ in src.drain_events())
        return any(t >= 2.0 for t in got) and "source_regained" in events

    try:
        _wait(progress, timeout_s=30)
    finally:
        src.close()
        srv.close()
        th.join(timeout=10)
    assert any(1.0 <= t < 2.0 for t in got) and all(b > a for a, b in itertools.pairwise(got))
    assert "source_lost" in events and "source_regained" in events
    assert src.counters()["disconnects"] >= 1 and src.counters()["connects"] >= 2
