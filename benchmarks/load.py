"""Load: N live sessions × M viewers over loopback for a bounded time, plus really stalled viewers.

Starts the real server (``python -m app``) on a free loopback port with a fresh SQLite file, signs in,
creates N simulated 100 Hz sessions and spreads M binary WebSocket viewers per session over ``--clients``
client processes (each with its own event loop, so one loop decoding every batch does not dominate the
measurement); /healthz is probed from a process of its own. ``--stalled`` sessions also get one stalled
viewer (``_stalled``: raw socket, 4 KiB SO_RCVBUF, Ethernet MSS, no reading for ``--stall-s``, then it
catches up and stalls again), so the server's send path to it really fills and its hub queue drops.
Measures for ``--seconds`` (wall-clock window shared by all processes), stops every session, reports:

- server errors: HTTP 5xx answers, WebSocket errors, ERROR/Traceback lines in the server's log;
- frames lost per reading viewer: gaps in the frame ``index`` it received in the window (max, total);
- samples lost in storage: per session, samples expected from the stored time span at 100 Hz minus the
  rows its CSV export holds, ``n_samples`` vs the export, and the stored rate during the window (stored
  samples counted in the SQLite file at the start and the end of the window);
- latency p50/p99/max: receive time - the sample's ``t_wall``, also split into viewers on sessions with
  a stalled viewer and the others (a stalled viewer must not slow the others);
- storage lag: every ``--lag-poll-s`` a process of its own reads the SQLite file (read-only) for each
  session's newest stored sample; lag = poll time - the wall-clock arrival of that sample (its session
  time plus the session's ``t_wall - t`` offset, seen by a viewer). It is what a ``kill -9`` at that
  instant would lose, including samples the pipeline host has not processed yet; max per session;
- memory: RSS of the server and its pipeline hosts at the start and the end of the window;
- per stalled viewer: the server's drop counters for it (its last status message), the gaps it saw and
  how many bytes left the server in each stall before the first gap.

    python benchmarks/load.py --sessions 20 --viewers 5 --stalled 4 --seconds 60
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import platform
import socket
import sqlite3
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
import orjson
import websockets
from websockets.client import ClientProtocol
from websockets.frames import Frame, Opcode
from websockets.protocol import State
from websockets.uri import parse_uri

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.services import wire
from benchmarks.latency import _free_port, _process_tree

ADMIN, PASSWORD = "admin", "load-benchmark-password"


def _rss_mb(root_pid: int) -> float:
    """Resident memory of ``root_pid`` and its direct children (the pipeline hosts), MB."""
    total = 0
    for pid, _ in _process_tree(root_pid):
        try:
            with open(f"/proc/{pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024


WS_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


@dataclass
class Viewer:
    session: int
    near_stalled: bool
    latencies: list[np.ndarray] = field(default_factory=list)
    indices: list[np.ndarray] = field(default_factory=list)
    errors: int = 0
    wall_offset: float | None = None  # t_wall - t of its session's samples (the simulator is paced)

    def lost(self) -> int:
        if not self.indices:
            return 0
        idx = np.unique(np.concatenate(self.indices))
        return int(idx.max() - idx.min() + 1 - len(idx))


async def _view(url: str, v: Viewer, t_start: float, t_end: float) -> None:
    """A reading viewer: keeps the frames that arrive between ``t_start`` and ``t_end`` (wall clock)."""
    try:
        async with websockets.connect(url, max_size=None) as ws:
            while (now := time.time()) < t_end:
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=min(0.5, t_end - now))
                except TimeoutError:
                    continue
                now = time.time()
                if isinstance(msg, bytes) and msg[:4] == wire.TAG_ANGLES and t_start <= now < t_end:
                    rec = wire.decode_angles(msg)
                    if v.wall_offset is None:
                        v.wall_offset = float(rec["t_wall"][0] - rec["t"][0])
                    v.latencies.append(((now - rec["t_wall"]) * 1e3).astype(np.float32))
                    v.indices.append(rec["index"].astype(np.int64))
    except (OSError, websockets.WebSocketException):
        v.errors += 1


@dataclass
class Stalled:
    session: int
    stalls: int = 0
    frames: int = 0
    lost: int = 0  # index gaps in what it received
    bytes_in: int = 0
    blocked_after: list[int] = field(default_factory=list)  # bytes per stall before its first gap
    dropped_messages: int = 0  # the server's own counters for this viewer (its last status message)
    dropped_frames: int = 0
    close_code: int | None = None
    errors: int = 0


async def _stalled(url: str, st: Stalled, t_end: float, stall_s: float) -> None:
    """A viewer whose TCP window closes: a raw socket with a 4 KiB ``SO_RCVBUF`` and an Ethernet MSS (set
    before connecting; over loopback's ~64 KiB MSS the kernel grows the server's send buffer to 4 MiB and
    swallows the whole stall) that completes the handshake, then does not read for ``stall_s``. Then it
    reads until it is live again (a frame < 1 s old) and has a status message with the server's drop
    counters for it, answering pings, and stalls again, until ``t_end``. Stalls are shorter than the
    server's keepalive (ping every 20 s, 20 s to answer), which disconnects a viewer that stays silent."""
    u = urlsplit(url)
    assert u.hostname is not None and u.port is not None
    loop = asyncio.get_running_loop()
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_MAXSEG, 1460)
    sock.setblocking(False)
    try:
        await loop.sock_connect(sock, (u.hostname, u.port))
        # websockets' own protocol, sans I/O, over this socket: the handshake, frame parsing and pongs
        proto = ClientProtocol(parse_uri(url), max_size=None)
        proto.send_request(proto.connect())
        for data in proto.data_to_send():
            await loop.sock_sendall(sock, data)
        while proto.state is State.CONNECTING:  # byte by byte: nothing past the 101 leaves the kernel
            byte = await asyncio.wait_for(loop.sock_recv(sock, 1), timeout=30)
            if not byte:
                raise OSError("closed during the handshake")
            proto.receive_data(byte)
        if proto.state is not State.OPEN:
            raise OSError(f"handshake failed: {proto.handshake_exc}")
        proto.events_received()  # the 101 response
        last = -1
        while time.time() < t_end:
            await asyncio.sleep(min(stall_s, max(0.0, t_end - time.time())))
            st.stalls += 1
            got, gap_at, live, counted = 0, 0, False, False
            deadline = time.monotonic() + 30.0
            while not (live and counted) and time.monotonic() < deadline:
                chunk = await asyncio.wait_for(loop.sock_recv(sock, 65536), timeout=30)
                if not chunk:
                    raise OSError("server closed the connection")
                got += len(chunk)
                proto.receive_data(chunk)
                for frame in proto.events_received():
                    assert isinstance(frame, Frame)
                    payload = bytes(frame.data)
                    if frame.opcode is Opcode.BINARY and payload[:4] == wire.TAG_ANGLES:
                        rec = wire.decode_angles(payload)
                        idx = rec["index"].astype(np.int64)
                        if last >= 0 and idx[0] > last + 1:
                            st.lost += int(idx[0] - last - 1)
                            gap_at = gap_at or got - len(chunk)
                        st.frames += len(idx)
                        last = int(idx[-1])
                        live = live or time.time() - float(rec["t_wall"][-1]) < 1.0
                    elif frame.opcode is Opcode.TEXT:
                        body = orjson.loads(payload)
                        if body.get("type") == "status" and "viewer" in body:
                            st.dropped_messages = body["viewer"]["dropped_messages"]
                            st.dropped_frames = body["viewer"]["dropped_frames"]
                            counted = live
                    elif frame.opcode is Opcode.CLOSE:
                        st.close_code = proto.close_rcvd.code if proto.close_rcvd else 1005
                        raise OSError(f"server closed the WebSocket ({st.close_code})")
                for data in proto.data_to_send():  # pongs to the server's keepalive pings
                    if data:
                        await loop.sock_sendall(sock, data)
            st.bytes_in += got
            st.blocked_after.append(gap_at)
    except (OSError, TimeoutError):
        st.errors += 1
    finally:
        sock.close()


def _client_main(
    url_t: str, viewers: list[Viewer], stalled: list[Stalled], t_start: float, t_end: float, stall_s: float
) -> tuple[list[Viewer], list[Stalled]]:
    """One client process: its share of the reading and stalled viewers on its own event loop."""

    async def go() -> None:
        tasks = [_view(url_t.format(v.session), v, t_start, t_end) for v in viewers]
        tasks += [_stalled(url_t.format(s.session), s, t_end, stall_s) for s in stalled]
        await asyncio.gather(*tasks)

    asyncio.run(go())
    return viewers, stalled


def _probe_main(base: str, t_start: float, t_end: float) -> tuple[list[float], list[int]]:
    """/healthz every 0.2 s during the measurement, in a process of its own."""
    out: list[float] = []
    codes: list[int] = []
    with httpx.Client(base_url=base, timeout=60) as c:
        time.sleep(max(0.0, t_start - time.time()))
        while time.time() < t_end:
            t0 = time.perf_counter()
            try:
                r = c.get("/healthz")
                codes.append(r.status_code)
                out.append(time.perf_counter() - t0)
            except httpx.HTTPError:
                codes.append(599)
            time.sleep(0.2)
    return out, codes


_NEWEST_STORED = """
SELECT c.session_id, substr(c.data, (c.count - 1) * 8 + 1, 8)
FROM sample_chunks AS c
JOIN (SELECT session_id, MAX(seq) AS seq FROM sample_chunks GROUP BY session_id) AS m
  ON m.session_id = c.session_id AND m.seq = c.seq
"""


_STORED_COUNTS = "SELECT session_id, SUM(count) FROM sample_chunks GROUP BY session_id"


@dataclass
class StoragePolls:
    lag: list[
        tuple[float, int, float]
    ]  # (poll wall time, session id, session time of its newest stored sample)
    counts: list[tuple[float, dict[int, int]]]  # (wall time, stored samples per session) at start and end


def _storage_main(db_path: str, t_start: float, t_end: float, period: float) -> StoragePolls:
    """The newest stored sample of every session every ``period`` s, stored counts at both ends.

    Reads the server's SQLite file read-only (WAL: never blocks the writer), not the REST API (whose
    answers take seconds when the CPUs are saturated). A chunk's data starts with its float64 sample
    times (``app.models``), so the last one is the newest stored sample."""
    out = StoragePolls([], [])
    db = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=30)

    def counts() -> None:
        out.counts.append((time.time(), {int(a): int(b) for a, b in db.execute(_STORED_COUNTS)}))

    try:
        time.sleep(max(0.0, t_start - time.time()))
        counts()
        while (now := time.time()) < t_end:
            rows = db.execute(_NEWEST_STORED).fetchall()
            out.lag += [(now, int(sid), struct.unpack("<d", raw)[0]) for sid, raw in rows]
            time.sleep(max(0.0, now + period - time.time()))
        counts()
    finally:
        db.close()
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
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
        with httpx.Client(base_url=base, timeout=60) as c:
            deadline = time.monotonic() + 90
            while True:
                try:
                    if all(h["alive"] for h in c.get("/healthz").json()["hosts"]):
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError("server did not come up")
                time.sleep(0.2)
            r = c.post("/api/auth/login", json={"username": ADMIN, "password": PASSWORD})
            token = r.json()["access_token"]
            c.headers["Authorization"] = f"Bearer {token}"
            time.sleep(2.0)
            sids = []
            for _ in range(args.sessions):
                r = c.post("/api/sessions?start=true", json={"exercise": "squats"})
                codes.append(r.status_code)
                sids.append(r.json()["id"])
            stalled_sids = set(sids[: args.stalled])
            viewers = [Viewer(sid, sid in stalled_sids) for sid in sids for _ in range(args.viewers)]
            stalled = [Stalled(sid) for sid in sids[: args.stalled]]
            url_t = f"ws://127.0.0.1:{port}/ws/sessions/{{}}?token={token}"
            k = args.clients
            t_start = time.time() + args.connect_s + args.warmup
            t_end = t_start + args.seconds
            ctx = mp.get_context("spawn")
            with ctx.Pool(k + 2) as pool:
                jobs = [
                    pool.apply_async(
                        _client_main, (url_t, viewers[i::k], stalled[i::k], t_start, t_end, args.stall_s)
                    )
                    for i in range(k)
                ]
                probe = pool.apply_async(_probe_main, (base, t_start, t_end))
                db_path = str(Path(data) / "kneetrack.db")
                lag_job = pool.apply_async(_storage_main, (db_path, t_start, t_end, args.lag_poll_s))
                time.sleep(max(0.0, t_start - time.time()))
                rss0 = _rss_mb(proc.pid)
                load0 = os.getloadavg()[0]
                time.sleep(max(0.0, t_end - time.time()))
                rss1 = _rss_mb(proc.pid)
                load1 = os.getloadavg()[0]
                results = [j.get(timeout=args.seconds + 600) for j in jobs]
                probes, probe_codes = probe.get(timeout=120)
                polls = lag_job.get(timeout=120)
            codes += probe_codes
            viewers = [v for vs, _ in results for v in vs]
            stalled = [st for _, sts in results for st in sts]
            lost_storage, n_mismatch = [], 0
            for sid in sids:
                r = c.post(f"/api/sessions/{sid}/stop")
                codes.append(r.status_code)
                n_samples = r.json()["n_samples"]
                export = c.get(f"/api/sessions/{sid}/export.csv")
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

    def lat(vs: list[Viewer]) -> np.ndarray:
        return np.concatenate([a for v in vs for a in v.latencies] or [np.zeros(0, np.float32)])

    near, far = lat([v for v in viewers if v.near_stalled]), lat([v for v in viewers if not v.near_stalled])
    allv = np.concatenate([near, far])
    lost = [v.lost() for v in viewers]
    received = [sum(len(i) for i in v.indices) for v in viewers]
    (w0, n0), (w1, n1) = polls.counts
    rates = [(n1.get(sid, 0) - n0.get(sid, 0)) / (w1 - w0) for sid in sids]
    offsets = {v.session: v.wall_offset for v in viewers if v.wall_offset is not None}
    lag_by_sid: dict[int, float] = {}
    for now, sid, t_stored in polls.lag:
        if sid in offsets:
            lag_by_sid[sid] = max(lag_by_sid.get(sid, 0.0), now - (offsets[sid] + t_stored))
    lags = [lag_by_sid.get(sid, float("nan")) for sid in sids]

    def pct(a: np.ndarray, q: float) -> float:
        return float(np.percentile(a, q)) if len(a) else float("nan")

    return {
        "sessions": args.sessions,
        "viewers": len(viewers),
        "stalled": len(stalled),
        "seconds": args.seconds,
        "frames_per_s": sum(received) / args.seconds,
        "http_5xx": sum(1 for x in codes if x >= 500),
        "ws_errors": sum(v.errors for v in viewers),
        "log_errors": log_errors,
        "lost_max": max(lost),
        "lost_total": sum(lost),
        "lost_pct": 100.0 * sum(lost) / max(1, sum(lost) + sum(received)),
        "storage_lost_total": int(sum(lost_storage)),
        "storage_lost_max": int(max(lost_storage)),
        "n_samples_mismatch": n_mismatch,
        "store_hz_min": min(rates),
        "store_hz_mean": float(np.mean(rates)),
        "storage_lag_max": float(np.nanmax(lags)) if lag_by_sid else float("nan"),
        "storage_lag_median": float(np.nanmedian(lags)) if lag_by_sid else float("nan"),
        "storage_lag_over_1s": sum(1 for x in lags if x > 1.0),
        "p50": pct(allv, 50),
        "p99": pct(allv, 99),
        "max": float(allv.max()) if len(allv) else float("nan"),
        "p50_near_stalled": pct(near, 50),
        "p99_near_stalled": pct(near, 99),
        "p50_other": pct(far, 50),
        "p99_other": pct(far, 99),
        "lost_near_stalled": sum(v.lost() for v in viewers if v.near_stalled),
        "lost_other": sum(v.lost() for v in viewers if not v.near_stalled),
        "healthz_p99": pct(np.asarray(probes) * 1e3, 99),
        "stalled_list": stalled,
        "load": (load0, load1),
        "rss0": rss0,
        "rss1": rss1,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--viewers", type=int, default=5, help="reading viewers per session")
    ap.add_argument("--stalled", type=int, default=4, help="sessions that also get one stalled viewer")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--connect-s", type=float, default=5.0, help="time the client processes get to connect")
    ap.add_argument("--stall-s", type=float, default=15.0, help="how long a stalled viewer does not read")
    ap.add_argument("--clients", type=int, default=4, help="client processes the viewers are spread over")
    ap.add_argument("--workers", type=int, default=2, help="KNEE_WORKER_PROCESSES")
    ap.add_argument("--lag-poll-s", type=float, default=0.1, help="how often the storage lag is read")
    args = ap.parse_args()
    r = run(args)
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ),
        platform.processor(),
    )
    print(
        f"# {platform.node()} · {cpu} · nproc {os.cpu_count()} · Python {platform.python_version()} ·"
        f" workers {args.workers} · {args.clients} client processes + 1 /healthz process + 1 storage reader ·"
        f" {r['seconds']:.0f} s after {args.warmup:.0f} s warm-up · stalls of {args.stall_s:.0f} s ·"
        f" load average (1 min) {r['load'][0]:.1f} at the start, {r['load'][1]:.1f} at the end of the window"
    )
    print(
        "| sessions | reading viewers | stalled viewers | frames/s delivered | HTTP 5xx | WS errors | log errors |"
        " frames lost/viewer max | frames lost total (%) | storage lost (samples) | n_samples ≠ export |"
        " stored Hz/session min (mean) | max storage lag s (median of session maxima) |"
        " sessions with storage lag > 1 s | p50 ms | p99 ms | max ms | /healthz p99 ms | RSS start→end MB |"
    )
    print("|" + "---|" * 19)
    print(
        f"| {r['sessions']} | {r['viewers']} | {r['stalled']} | {r['frames_per_s']:.0f} | {r['http_5xx']} |"
        f" {r['ws_errors']} | {r['log_errors']} | {r['lost_max']} | {r['lost_total']} ({r['lost_pct']:.2f} %) |"
        f" {r['storage_lost_total']} (max {r['storage_lost_max']}/session) | {r['n_samples_mismatch']} |"
        f" {r['store_hz_min']:.1f} ({r['store_hz_mean']:.1f}) |"
        f" {r['storage_lag_max']:.2f} ({r['storage_lag_median']:.2f}) | {r['storage_lag_over_1s']} |"
        f" {r['p50']:.1f} | {r['p99']:.1f} | {r['max']:.1f} |"
        f" {r['healthz_p99']:.1f} | {r['rss0']:.0f} → {r['rss1']:.0f} |"
    )
    print(
        f"\nviewers on sessions with a stalled viewer: p50 {r['p50_near_stalled']:.1f} ms, p99"
        f" {r['p99_near_stalled']:.1f} ms, frames lost {r['lost_near_stalled']}; other sessions' viewers: p50"
        f" {r['p50_other']:.1f} ms, p99 {r['p99_other']:.1f} ms, frames lost {r['lost_other']}"
    )
    print(
        "\n| stalled viewer (session) | stalls | server dropped messages / frames | index gaps seen |"
        " frames received | bytes before the first gap per stall | close code | errors |"
    )
    print("|" + "---|" * 8)
    for st in r["stalled_list"]:
        print(
            f"| {st.session} | {st.stalls} | {st.dropped_messages} / {st.dropped_frames} | {st.lost} | {st.frames} |"
            f" {st.blocked_after} | {st.close_code} | {st.errors} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
