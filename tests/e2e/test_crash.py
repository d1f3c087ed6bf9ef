"""Crash safety with a real process: ``kill -9`` the server (``python -m app``) during a live session.

On restart the SQLite file passes ``PRAGMA integrity_check``, the session is marked 'interrupted', its
stored samples are whole and consistent (``n_samples`` = rows exported = chunk counts), at most the last
1 s of samples before the kill is missing, and the restarted server serves new sessions. And the
samples keep being stored while the server process itself gets no CPU at all (SIGSTOP).
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import httpx

from tests.e2e.conftest import ADMIN_PASSWORD, ADMIN_USER, free_port

ROOT = Path(__file__).resolve().parents[2]


@contextmanager
def _server(data_dir: Path, port: int) -> Iterator[subprocess.Popen[bytes]]:
    env = {
        **os.environ,
        "KNEE_DATA_DIR": str(data_dir),
        "KNEE_PORT": str(port),
        "KNEE_DEFAULT_SOURCE": "none",
        "KNEE_WORKER_PROCESSES": "1",
        "KNEE_FRONTEND_DIR": str(data_dir / "no-frontend"),
        "KNEE_ADMIN_USER": ADMIN_USER,
        "KNEE_ADMIN_PASSWORD": ADMIN_PASSWORD,
        "KNEE_LOG_LEVEL": "warning",
    }
    proc = subprocess.Popen(
        [sys.executable, "-m", "app"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: the pipeline host goes with it
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        _kill_group(proc.pid)


def _kill_group(pgid: int) -> None:
    with suppress(ProcessLookupError):
        os.killpg(pgid, signal.SIGKILL)


def _client(port: int) -> httpx.Client:
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        try:
            with httpx.Client(base_url=base, timeout=5) as c:
                if all(h["alive"] for h in c.get("/healthz").json()["hosts"]):
                    r = c.post("/api/auth/login", json={"username": ADMIN_USER, "password": ADMIN_PASSWORD})
                    r.raise_for_status()
                    token = r.json()["access_token"]
                    break
        except httpx.HTTPError:
            pass
        assert time.monotonic() < deadline, "the server did not come up"
        time.sleep(0.2)
    # generous: the first session of a fresh host may compile the pipeline (numba) before it starts
    return httpx.Client(base_url=base, timeout=120, headers={"Authorization": f"Bearer {token}"})


def test_kill_9_during_a_live_session_loses_at_most_the_last_second(tmp_path: Path) -> None:
    data = tmp_path / "data"
    port = free_port()
    with _server(data, port) as proc, _client(port) as c:
        sid = c.post("/api/sessions?start=true", json={"exercise": "squats"}).json()["id"]
        deadline = time.monotonic() + 60
        while (c.get(f"/api/sessions/{sid}").json()["live"] or {}).get("samples", 0) < 500:
            assert time.monotonic() < deadline
            time.sleep(0.1)
        t_live = c.get(f"/api/sessions/{sid}").json()["live"]["t"]  # the newest sample the server had
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        _kill_group(proc.pid)
    assert proc.returncode == -signal.SIGKILL

    db = sqlite3.connect(data / "kneetrack.db")
    try:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        status, n_samples = db.execute("SELECT status, n_samples FROM sessions WHERE id=?", (sid,)).fetchone()
        chunk_total = db.execute(
            "SELECT SUM(count) FROM sample_chunks WHERE session_id=?", (sid,)
        ).fetchone()[0]
    finally:
        db.close()
    assert status == "running"  # as the dead server left it ...
    assert n_samples == chunk_total > 0

    port = free_port()
    with _server(data, port), _client(port) as c:
        row = c.get(f"/api/sessions/{sid}").json()
        assert row["status"] == "interrupted" and "stopped" in row["failure_reason"]  # ... until restarted
        assert row["n_samples"] == n_samples
        lines = c.get(f"/api/sessions/{sid}/export.csv").text.splitlines()
        assert len(lines) == n_samples + 1
        t_stored = float(lines[-1].split(",")[0])
        missing_s = t_live - t_stored
        print(f"kill -9: {n_samples} samples stored, newest {t_stored:.2f} s, live was {t_live:.2f} s")
        assert missing_s <= 1.0, f"{missing_s:.3f} s of samples lost"
        # The restarted server serves: a new session runs.
        new = c.post("/api/sessions?start=true", json={"exercise": "walking"}).json()
        assert new["status"] == "running"
        assert c.post(f"/api/sessions/{new['id']}/stop").json()["status"] == "stopped"


def _stored_samples(db_path: Path, sid: int) -> int:
    db = sqlite3.connect(db_path, timeout=30)
    try:
        row = db.execute("SELECT COALESCE(SUM(count), 0) FROM sample_chunks WHERE session_id=?", (sid,))
        return int(row.fetchone()[0])
    finally:
        db.close()


def _host_storage(c: httpx.Client, sid: int) -> dict[str, float]:
    live = c.get(f"/api/sessions/{sid}").json()["live"] or {}
    return dict(live.get("storage", {}))


def test_samples_are_stored_while_the_server_process_is_stopped(tmp_path: Path) -> None:
    """The pipeline host stores its samples itself: a server process that gets no CPU (here: SIGSTOP,
    the extreme of a saturated event loop) does not hold storage up."""
    data = tmp_path / "data"
    port = free_port()
    with _server(data, port) as proc, _client(port) as c:
        sid = c.post("/api/sessions?start=true", json={"exercise": "squats"}).json()["id"]
        db_path = data / "kneetrack.db"
        deadline = time.monotonic() + 60
        while _stored_samples(db_path, sid) < 100:
            assert time.monotonic() < deadline, "no samples stored"
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            before = _stored_samples(db_path, sid)
            deadline = time.monotonic() + 60
            while (stored := _stored_samples(db_path, sid)) < before + 300:  # 3 s of the 100 Hz session
                assert time.monotonic() < deadline, f"storage stopped with the server at {stored} samples"
                time.sleep(0.1)
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        # The host's own account of it (status messages, shown in live info) counts committed samples only.
        deadline = time.monotonic() + 60
        while (storage := _host_storage(c, sid)).get("stored_samples", 0) < stored:
            assert time.monotonic() < deadline, storage
            time.sleep(0.2)
        assert storage["stored_samples"] <= _stored_samples(db_path, sid)
        assert storage["lag_s"] >= 0.0 and storage["lag_max_s"] > 0.0
        end = c.post(f"/api/sessions/{sid}/stop").json()
        assert end["status"] == "stopped"
        lines = c.get(f"/api/sessions/{sid}/export.csv").text.splitlines()
        assert end["n_samples"] == len(lines) - 1 == _stored_samples(db_path, sid) >= before + 300
