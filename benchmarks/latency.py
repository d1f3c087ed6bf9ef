"""Sample-in → WebSocket-frame-out latency, CPU share and drops with N live sessions × 3 viewers.

Starts the real server (``python -m app``) as a subprocess on a free loopback port with a fresh SQLite
file, creates N simulated 100 Hz sessions, attaches 3 binary WebSocket viewers to each and measures for
a fixed time. Latency per frame = viewer receive time - the frame's ``t_wall`` (the instant the sample
came to exist at the source; same machine clock). CPU share = CPU time of the server and its pipeline
host processes / wall time / cores. Also the round trip of ``GET /healthz`` (event-loop responsiveness).

    python benchmarks/latency.py --sessions 1 10 20 --seconds 10 --workers 2 0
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
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np
import websockets

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.services import wire

TICK = os.sysconf("SC_CLK_TCK")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _process_tree(root_pid: int) -> Iterator[tuple[int, list[str]]]:
    """(pid, /proc/pid/stat fields after the command name) of ``root_pid`` and its direct children."""
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        pid, ppid = int(name), int(fields[1])
        if pid == root_pid or ppid == root_pid:
            yield pid, fields


def _cpu_seconds(root_pid: int) -> float:
    """utime+stime of ``root_pid`` and its direct children (the pipeline hosts), in s."""
    return sum(int(fields[11]) + int(fields[12]) for _, fields in _process_tree(root_pid)) / TICK


@dataclass
class Viewer:
    latencies: list[float] = field(default_factory=list)
    indices: list[np.ndarray] = field(default_factory=list)

    def dropped(self) -> int:
        if not self.indices:
            return 0
        idx = np.unique(np.concatenate(self.indices))
        return int(idx.max() - idx.min() + 1 - len(idx))


async def _view(url: str, viewer: Viewer, stop: asyncio.Event, measuring: asyncio.Event) -> None:
    async with websockets.connect(url, max_size=None) as ws:
        while not stop.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            now = time.time()
            if isinstance(msg, bytes) and msg[:4] == wire.TAG_ANGLES and measuring.is_set():
                rec = wire.decode_angles(msg)
                viewer.latencies.extend((now - rec["t_wall"]).tolist())
                viewer.indices.append(rec["index"].copy())


async def _probe(base: str, stop: asyncio.Event, measuring: asyncio.Event, out: list[float]) -> None:
    async with httpx.AsyncClient(base_url=base, timeout=10) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            await c.get("/healthz")
            if measuring.is_set():
                out.append(time.perf_counter() - t0)
            await asyncio.sleep(0.1)


async def run_one(
    n_sessions: int, workers: int, seconds: float, warmup: float, viewers: int
) -> dict[str, float]:
    port = _free_port()
    data = tempfile.mkdtemp(prefix="knee-bench-")
    env = {
        **os.environ,
        "KNEE_PORT": str(port),
        "KNEE_DATA_DIR": data,
        "KNEE_DEFAULT_SOURCE": "none",
        "KNEE_WORKER_PROCESSES": str(workers),
        "KNEE_LOG_LEVEL": "warning",
        "KNEE_ADMIN_USER": "admin",
        "KNEE_ADMIN_PASSWORD": "latency-benchmark-password",
        "PYTHONPATH": str(ROOT),
    }
    proc = subprocess.Popen([sys.executable, "-m", "app"], cwd=ROOT, env=env)
    base = f"http://127.0.0.1:{port}"
    try:
        async with httpx.AsyncClient(base_url=base, timeout=60) as c:
            deadline = time.monotonic() + 60
            while True:
                try:
                    h = (await c.get("/healthz")).json()
                    if all(x["alive"] for x in h["hosts"]):
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError("server did not come up")
                await asyncio.sleep(0.2)
            await asyncio.sleep(2.0)  # host processes finish importing the pipeline
            login = {"username": "admin", "password": "latency-benchmark-password"}
            token = (await c.post("/api/auth/login", json=login)).json()["access_token"]
            c.headers["Authorization"] = f"Bearer {token}"
            sids = []
            for _ in range(n_sessions):
                r = await c.post(
                    "/api/sessions?start=true", json={"exercise": "squats", "source": {"kind": "simulator"}}
                )
                sids.append(r.json()["id"])
            stop, measuring = asyncio.Event(), asyncio.Event()
            vs = [Viewer() for _ in range(n_sessions * viewers)]
            tasks = [
                asyncio.create_task(
                    _view(
                        f"ws://127.0.0.1:{port}/ws/sessions/{sid}?token={token}",
                        vs[i * viewers + j],
                        stop,
                        measuring,
                    )
                )
                for i, sid in enumerate(sids)
                for j in range(viewers)
            ]
            probes: list[float] = []
            tasks.append(asyncio.create_task(_probe(base, stop, measuring, probes)))
            await asyncio.sleep(warmup)
            cpu0, t0 = _cpu_seconds(proc.pid), time.monotonic()
            measuring.set()
            await asyncio.sleep(seconds)
            measuring.clear()
            cpu1, t1 = _cpu_seconds(proc.pid), time.monotonic()
            stop.set()
            await asyncio.gather(*tasks, return_exceptions=True)
            for sid in sids:
                await c.post(f"/api/sessions/{sid}/stop")
    finally:
        proc.terminate()
        proc.wait(timeout=60)
    lat = np.concatenate([np.asarray(v.latencies) for v in vs]) * 1e3
    drops = [v.dropped() for v in vs]
    frames = sum(len(v.latencies) for v in vs)
    return {
        "sessions": n_sessions,
        "workers": workers,
        "viewers": len(vs),
        "frames_per_s": frames / (t1 - t0),
        "p50_ms": float(np.percentile(lat, 50)),
        "p99_ms": float(np.percentile(lat, 99)),
        "max_ms": float(lat.max()),
        "cpu_share": (cpu1 - cpu0) / (t1 - t0) / (os.cpu_count() or 1),
        "dropped_max": max(drops),
        "dropped_total": sum(drops),
        "healthz_p50_ms": float(np.percentile(probes, 50) * 1e3) if probes else float("nan"),
        "healthz_p99_ms": float(np.percentile(probes, 99) * 1e3) if probes else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, nargs="+", default=[1, 10, 20])
    ap.add_argument(
        "--workers", type=int, nargs="+", default=[2], help="KNEE_WORKER_PROCESSES values (0 = thread)"
    )
    ap.add_argument("--viewers", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=3.0)
    args = ap.parse_args()
    print(
        f"# {platform.node()} · {platform.processor() or platform.machine()} · {os.cpu_count()} cores · "
        f"Python {platform.python_version()} · {args.seconds:.0f} s per run after {args.warmup:.0f} s warm-up"
    )
    print(
        "| workers | sessions | viewers | frames/s received | p50 ms | p99 ms | max ms | CPU share (server) |"
        " dropped/viewer max | dropped total | /healthz p50 ms | /healthz p99 ms |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for w in args.workers:
        for n in args.sessions:
            r = asyncio.run(run_one(n, w, args.seconds, args.warmup, args.viewers))
            print(
                f"| {w} | {n} | {r['viewers']} | {r['frames_per_s']:.0f} | {r['p50_ms']:.1f} | {r['p99_ms']:.1f} |"
                f" {r['max_ms']:.1f} | {100 * r['cpu_share']:.0f} % | {r['dropped_max']} | {r['dropped_total']} |"
                f" {r['healthz_p50_ms']:.1f} | {r['healthz_p99_ms']:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
