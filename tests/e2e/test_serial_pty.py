"""A serial session through a pseudo-terminal pair, fed by a writer thread that also sends garbage."""

from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

import numpy as np

from app.services.serial_protocol import format_line
from tests.app.conftest import small_recording
from tests.e2e.conftest import run_server

GARBAGE = [
    b"\x00\xff\xfe garbage bytes\n",
    b"# bridge v1.0 booting\n",
    b"1.0,2.0,3.0*00\n",  # bad checksum
    b"1.0,2.0*"
    + b"%02X" % (ord("1") ^ ord(".") ^ ord("0") ^ ord(",") ^ ord("2") ^ ord(".") ^ ord("0"))
    + b"\n",
    b"nan,0,0,0,0,0,9.81,0,0,0,0,0,9.81*" + b"00\n",
    b"partial line without end",
]


def _writer(fd: int, lines: list[bytes], stop: threading.Event) -> None:
    for k, line in enumerate(lines):
        if stop.is_set():
            return
        os.write(fd, line)
        if k % 10 == 0:
            time.sleep(0.01)  # ~100 Hz in bursts of 10


def test_serial_session_over_a_pty_counts_and_skips_bad_lines(tmp_path: Path) -> None:
    rec = small_recording(3.0, seed=3)
    n = len(rec)
    lines: list[bytes] = []
    for k in range(n):
        s = rec.sample(k)
        mag1 = [None] * 3 if s.mag1 is None else list(s.mag1)
        mag2 = [None] * 3 if s.mag2 is None else list(s.mag2)
        lines.append(format_line([s.t, *s.gyr1, *s.acc1, *mag1, *s.gyr2, *s.acc2, *mag2]))
        if k % 50 == 25:
            lines.append(GARBAGE[(k // 50) % len(GARBAGE)])
    n_garbage = sum(1 for k in range(n) if k % 50 == 25)
    # An unterminated fragment glues onto the next good line, which is then lost too (bad checksum).
    n_glued = sum(1 for k in range(n) if k % 50 == 25 and GARBAGE[(k // 50) % len(GARBAGE)][-1:] != b"\n")
    n_ok = n - n_glued
    assert n_glued >= 1
    master, slave = os.openpty()
    tty.setraw(slave)
    slave_path = os.ttyname(slave)
    stop = threading.Event()
    try:
        with (
            run_server(tmp_path, worker_processes=1) as srv,
            srv.client() as c,
        ):
            r = c.post(
                "/api/sessions?start=true",
                json={
                    "exercise": "squats",
                    "source": {"kind": "serial", "url": slave_path, "baudrate": 115200},
                },
            )
            assert r.status_code == 201, r.text
            sid = r.json()["id"]
            deadline = time.monotonic() + 30
            while not (c.get(f"/api/sessions/{sid}").json()["live"] or {}).get("source", {}).get("connected"):
                assert time.monotonic() < deadline, "the serial source never connected"
                time.sleep(0.05)
            writer = threading.Thread(target=_writer, args=(master, lines, stop), daemon=True)
            writer.start()
            writer.join(timeout=60)
            deadline = time.monotonic() + 30
            while (c.get(f"/api/sessions/{sid}").json()["live"] or {}).get("t", 0.0) < rec.t[-1]:
                assert time.monotonic() < deadline, c.get(f"/api/sessions/{sid}").json()["live"]
                time.sleep(0.05)
            time.sleep(1.2)  # one status period, so the counters are current
            live = c.get(f"/api/sessions/{sid}").json()["live"]
            stopped = c.post(f"/api/sessions/{sid}/stop").json()
            export = c.get(f"/api/sessions/{sid}/export.csv").text.splitlines()
    finally:
        stop.set()
        os.close(master)
        os.close(slave)
    counters = live["source"]
    assert counters["lines_ok"] == n_ok
    bad = sum(counters[k] for k in ("garbage", "bad_checksum", "bad_field_count", "non_finite", "comments"))
    assert bad + counters["partial"] + counters["overlong"] >= n_garbage - 1
    assert counters["bad_checksum"] >= 1 and counters["comments"] >= 1
    assert stopped["status"] == "stopped" and stopped["n_samples"] == n_ok
    assert len(export) == n_ok + 1
    t = np.array([float(row.split(",")[0]) for row in export[1:]])
    assert np.isin(t, rec.t).all() and np.all(np.diff(t) > 0)  # every stored sample is a sent one
