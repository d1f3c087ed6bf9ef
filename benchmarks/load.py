"""Load: N live sessions × M viewers over loopback for a bounded time, plus stalled viewers.

Starts the real server (``python -m app``) on a free loopback port with a fresh SQLite file, signs in,
creates N simulated 100 Hz sessions and attaches M binary WebSocket viewers to each, plus ``--stalled``
viewers (on the first sessions) that connect and then never read, so their TCP buffers fill. Measures for
``--seconds``, stops every session, then reports:

- server errors: HTTP 5xx answers, WebSocket errors, ERROR/Traceback lines in the server's log;
- frames lost per viewer: gaps in the frame ``index`` each reading viewer received (max, total);
- samples lost in storage: per session, samples expected from the stored time span at 100 Hz minus the
  rows its CSV export holds, and ``n_samples`` vs the export;
- latency p50/p99/max: receive time - the sample's ``t_wall``, for viewers on sessions with a stalled
  viewer and for the others (a stalled viewer must not slow the others);
- memory: RSS of the server and its pipeline hosts at the start and the end of the measurement.

    python benchmarks/load.py --sessions 20 --viewers 5 --seconds 60 --stalled 4
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np
import websockets

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.services import wire
from benchmarks.latency import _free_port

ADMIN, PASSWORD = "admin", "load-benchmark-password"


def _rss_mb(root_pid: int) -> float:
    """Resident memory of ``root_pid`` and its direct children (the pipeline hosts), MB."""
    total = 0
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            if int(name) != root_pid and ppid != root_pid:
                continue
            with open(f"/proc/{name}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024


@dataclass
class Viewer:
    session: int
    near_stalled: bool
    latencies: list[float] = field(default_factory=list)
    indices: list[np.ndarray] = field(default_factory=list)
    errors: int = 0

    def lost(self) -> int:
        if not self.indices:
            return 0
        idx = np.unique(np.concatenate(self.indices))
        return int(idx.max() - idx.min() + 1 - len(idx))


async def _view(url: str, v: Viewer, stop: asyncio.Event, measuring: asyncio.Event) -> None:
    try:
        async with websockets.connect(url, max_size=None) as ws:
            while not stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                now = time.time()
                if isinstance(msg, bytes) and msg[:4] == wire.TAG_ANGLES and measuring.is_set():
                    rec = wire.decode_angles(msg)
                    v.latencies.extend((now - rec["t_wall"]).tolist())
                    v.indices.append(rec["index"].copy())
    except (OSError, websockets.WebSocketException):
        v.errors += 1


async def _stalled(url: str, stop: asyncio.Event, v: Viewer) -> None:
    """Connect, then stop reading from the socket until ``stop``: its buffers fill and the server's sends
    to this viewer block. Afterwards read what is left: the gaps in ``index`` show the server dropped
    frames for this viewer only (proof that it really stalled)."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connecting: a small window
    sock.setblocking(False)
    try:
        await asyncio.get_running_loop().sock_connect(
            sock, ("127.0.0.1", int(url.split(":")[2].split("/")[0]))
        )
        async with websockets.connect(url, sock=sock, max_size=None, max_queue=1) as ws:
            ws.transport.pause_reading()
            await stop.wait()
            ws.transport.resume_reading()
            end = time.monotonic() + 3.0  # the session still runs: read its backlog and a little more
            while time.monotonic() < end:
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
                except TimeoutError:
                    break
                if isinstance(msg, bytes) and msg[:4] == wire.TAG_ANGLES:
                    v.indices.append(wire.decode_angles(msg)["index"].copy())
    except (OSError, websockets.WebSocketException):
        v.errors += 1


async def _probe(c: httpx.AsyncClient, stop: asyncio.Event, out: list[float], codes: list[int]) -> None:
    while not stop.is_set():
        t0 = time.perf_counter()
        try:
            r = await c.get("/healthz")
            codes.append(r.status_code)
            out.append(time.perf_counter() - t0)
        except httpx.HTTPError:
            codes.append(599)
        await asyncio.sleep(0.2)


async def run(args: argparse.Namespace) -> dict[str, object]:
    port = _free_port()
    data = tempfile.mkdtemp(prefix="knee-load-")
    log_path = Path(data) / "server.log"
    env = {
        **os.environ,
        "KNEE_PORT": str(port),
        "KNEE_DATA_DIR": data,
        "KNEE_DEFAULT_SOURCE": "none",
        "KNEE_WORKER_PROCESSES": str(args.workers),
        "KNEE_LOG_LEVEL": "warning",
        "KNEE_ADMIN_USER": ADMIN,
        "KNEE_ADMIN_PASSWORD": PASSWORD,
        "PYTHONPATH": str(ROOT),
    }
    log = log_path.open("wb")
    proc = subprocess.Popen([sys.executable, "-m", "app"], cwd=ROOT, env=env, stdout=log, stderr=log)
    base = f"http://127.0.0.1:{port}"
    codes: list[int] = []
    try:
        async with httpx.AsyncClient(base_url=base, timeout=60) as c:
            deadline = time.monotonic() + 90
            while True:
                try:
                    if all(h["alive"] for h in (await c.get("/healthz")).json()["hosts"]):
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError("server did not come up")
                await asyncio.sleep(0.2)
            r = await c.post("/api/auth/login", json={"username": ADMIN, "password": PASSWORD})
            token = r.json()["access_token"]
            c.headers["Authorization"] = f"Bearer {token}"
            await asyncio.sleep(2.0)
            sids = []
            for _ in range(args.sessions):
                r = await c.post("/api/sessions?start=true", json={"exercise": "squats"})
                codes.append(r.status_code)
                sids.append(r.json()["id"])
            stalled_sids = set(sids[: args.stalled])
            stop, measuring = asyncio.Event(), asyncio.Event()
            viewers = [Viewer(sid, sid in stalled_sids) for sid in sids for _ in range(args.viewers)]
            ws = f"ws://127.0.0.1:{port}/ws/sessions/{{}}?token={token}"
            tasks = [asyncio.create_task(_view(ws.format(v.session), v, stop, measuring)) for v in viewers]
            stalled = [Viewer(sid, True) for sid in stalled_sids]
            tasks += [asyncio.create_task(_stalled(ws.format(v.session), stop, v)) for v in stalled]
            probes: list[float] = []
            tasks.append(asyncio.create_task(_probe(c, stop, probes, codes)))
            await asyncio.sleep(args.warmup)
            rss0, t0 = _rss_mb(proc.pid), time.monotonic()
            measuring.set()
            await asyncio.sleep(args.seconds)
            measuring.clear()
            rss1, t1 = _rss_mb(proc.pid), time.monotonic()
            stop.set()
            await asyncio.gather(*tasks, return_exceptions=True)
            lost_storage, n_mismatch = [], 0
            for sid in sids:
                r = await c.post(f"/api/sessions/{sid}/stop")
                codes.append(r.status_code)
                n_samples = r.json()["n_samples"]
                export = await c.get(f"/api/sessions/{sid}/export.csv")
                codes.append(export.status_code)
                t = np.array([float(line.split(",", 1)[0]) for line in export.text.splitlines()[1:]])
                expected = round((t[-1] - t[0]) * 100.0) + 1
                lost_storage.append(expected - len(t))
                n_mismatch += int(n_samples != len(t))
    finally:
        proc.terminate()
        proc.wait(timeout=60)
        log.close()
    text = log_path.read_text(errors="replace")
    log_errors = sum(1 for line in text.splitlines() if line.startswith("ERROR") or "Traceback" in line)
    reading = viewers
    near = np.concatenate([np.asarray(v.latencies) for v in reading if v.near_stalled] or [np.zeros(0)]) * 1e3
    far = (
        np.concatenate([np.asarray(v.latencies) for v in reading if not v.near_stalled] or [np.zeros(0)])
        * 1e3
    )
    allv = np.concatenate([near, far])
    lost = [v.lost() for v in reading]

    def pct(a: np.ndarray, q: float) -> float:
        return float(np.percentile(a, q)) if len(a) else float("nan")

    return {
        "sessions": args.sessions,
        "viewers": len(reading),
        "stalled": len(stalled_sids),
        "seconds": t1 - t0,
        "frames_per_s": sum(len(v.latencies) for v in reading) / (t1 - t0),
        "http_5xx": sum(1 for x in codes if x >= 500),
        "ws_errors": sum(v.errors for v in reading),
        "log_errors": log_errors,
        "lost_max": max(lost),
        "lost_total": sum(lost),
        "storage_lost_total": int(sum(lost_storage)),
        "storage_lost_max": int(max(lost_storage)),
        "n_samples_mismatch": n_mismatch,
        "p50": pct(allv, 50),
        "p99": pct(allv, 99),
        "max": float(allv.max()) if len(allv) else float("nan"),
        "p99_near_stalled": pct(near, 99),
        "p99_other": pct(far, 99),
        "healthz_p99": pct(np.asarray(probes) * 1e3, 99),
        "stalled_lost": [(v.lost(), sum(len(i) for i in v.indices), v.errors) for v in stalled],
        "rss0": rss0,
        "rss1": rss1,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--viewers", type=int, default=5, help="reading viewers per session")
    ap.add_argument("--stalled", type=int, default=4, help="sessions that also get one never-reading viewer")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--workers", type=int, default=2, help="KNEE_WORKER_PROCESSES")
    args = ap.parse_args()
    r = asyncio.run(run(args))
    print(
        f"# {platform.node()} · {platform.machine()} · {os.cpu_count()} cores · Python "
        f"{platform.python_version()} · workers {args.workers} · {r['seconds']:.0f} s after {args.warmup:.0f} s warm-up"
    )
    print(
        "| sessions | reading viewers | stalled viewers | frames/s | HTTP 5xx | WS errors | log errors |"
        " frames lost/viewer max | frames lost total | storage lost (samples) | n_samples ≠ export |"
        " p50 ms | p99 ms | max ms | p99 near stalled ms | p99 others ms | /healthz p99 ms | RSS start→end MB |"
    )
    print("|" + "---|" * 18)
    print(
        f"| {r['sessions']} | {r['viewers']} | {r['stalled']} | {r['frames_per_s']:.0f} | {r['http_5xx']} |"
        f" {r['ws_errors']} | {r['log_errors']} | {r['lost_max']} | {r['lost_total']} |"
        f" {r['storage_lost_total']} (max {r['storage_lost_max']}/session) | {r['n_samples_mismatch']} |"
        f" {r['p50']:.1f} | {r['p99']:.1f} | {r['max']:.1f} | {r['p99_near_stalled']:.1f} | {r['p99_other']:.1f} |"
        f" {r['healthz_p99']:.1f} | {r['rss0']:.0f} → {r['rss1']:.0f} |",
        flush=True,
    )
    print(
        f"\nstalled viewers (frames the server dropped for it, frames it got after resuming, errors): {r['stalled_lost']}"
    )


if __name__ == "__main__":
    main()
