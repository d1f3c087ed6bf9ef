"""CPU cost of the 3-D leg scenes: N viser servers (``app.services.viewer.LegScene``), each fed frames
and particle clouds like the hub does (25 + 10 Hz) and watched by one WebSocket client that reads and
discards what viser sends. Reports the process CPU per scene (update threads + viser's own send loops),
the scene update rate, and the same with nobody watching (the scenes then only track the reference axis).

    python benchmarks/viser_scenes.py --scenes 1 20 --seconds 10
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import threading
import time
from pathlib import Path

import msgspec  # viser's own wire format (a dependency of viser)
import numpy as np
import viser
import websockets

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.services import wire
from app.services.viewer import LegScene
from benchmarks.machine import machine

CAMERA = msgspec.msgpack.encode(
    {
        "type": "ViewerCameraMessage",
        "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [1.4, -1.2, 0.9],
        "fov": 1.0,
        "near": 0.01,
        "far": 100.0,
        "image_height": 600,
        "image_width": 800,
        "look_at": [0.0, 0.0, 0.5],
        "up_direction": [0.0, 0.0, 1.0],
    }
)


def _frames(n: int) -> np.ndarray:
    """``n`` plausible frames: a converged axis, a knee bending 0-90°."""
    rec = np.zeros(n, dtype=wire.FRAME_DTYPE)
    rec["t"] = np.arange(n) / 100.0
    rec["angle_deg"] = 45.0 + 45.0 * np.sin(rec["t"])
    rec["j1"], rec["j2"] = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    rec["q1"], rec["q2"] = (1.0, 0.0, 0.0, 0.0), (0.7071, 0.7071, 0.0, 0.0)
    rec["flags"] = wire.FLAG_CONVERGED
    return rec


def _cloud(rng: np.random.Generator) -> np.ndarray:
    p = np.zeros(256, dtype=wire.PARTICLE_DTYPE)
    j1 = rng.normal(size=(256, 3))
    p["j1"] = j1 / np.linalg.norm(j1, axis=1, keepdims=True)
    p["weight"] = 1.0 / 256
    return p


async def _watch(port: int, stop: asyncio.Event, counts: list[int], i: int) -> None:
    proto = websockets.Subprotocol(f"viser-v{viser.__version__}")
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[proto], max_size=None) as ws:
        await ws.send(CAMERA)  # viser counts a client as connected from its first camera message
        while not stop.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=0.2)
            except TimeoutError:
                continue
            counts[i] += len(msg)


def _feed(scenes: list[LegScene], seconds: float) -> None:
    rng = np.random.default_rng(0)
    frames = _frames(int(seconds * 25) + 1)
    clouds = [_cloud(rng) for _ in range(8)]
    t0 = time.monotonic()
    k = 0
    while (now := time.monotonic()) - t0 < seconds:
        for s in scenes:
            s.offer(frame=frames[k % len(frames)], particles=clouds[k % 8] if k % 2 == 0 else None)
        k += 1
        time.sleep(max(0.0, t0 + k * 0.04 - now))


def measure(n: int, seconds: float, *, watched: bool) -> dict[str, float]:
    scenes = [LegScene(i) for i in range(n)]
    try:
        stop = asyncio.Event()
        received = [0] * n
        loop = asyncio.new_event_loop()

        async def clients() -> None:
            await asyncio.gather(*(_watch(s.port, stop, received, i) for i, s in enumerate(scenes)))

        runner = threading.Thread(target=lambda: loop.run_until_complete(clients()), daemon=True)
        if watched:
            runner.start()
            deadline = time.monotonic() + 30
            while sum(len(s.server.get_clients()) for s in scenes) < n:
                assert time.monotonic() < deadline, "viser clients did not connect"
                time.sleep(0.05)
        time.sleep(1.0)
        updates0 = sum(s.updates for s in scenes)
        cpu0, wall0 = time.process_time(), time.monotonic()
        _feed(scenes, seconds)
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        updates = sum(s.updates for s in scenes) - updates0
        if watched:
            loop.call_soon_threadsafe(stop.set)
            runner.join(timeout=10)
        return {
            "cpu_pct_per_scene": 100.0 * cpu / wall / n,
            "updates_per_s_per_scene": updates / wall / n,
            "kb_per_s_per_client": sum(received) / wall / n / 1e3 if watched else 0.0,
        }
    finally:
        for s in scenes:
            s.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, nargs="+", default=[1, 20])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print(
        f"# {machine()} · load average {os.getloadavg()[0]:.1f} · {args.seconds:.0f} s per run;"
        " CPU includes this script's own feeding"
    )
    print("| scenes | watched | CPU per scene (% of one core) | scene updates/s | KB/s per client |")
    print("|---|---|---|---|---|")
    for n in args.scenes:
        for watched in (True, False):
            r = measure(n, args.seconds, watched=watched)
            print(
                f"| {n} | {'yes' if watched else 'no'} | {r['cpu_pct_per_scene']:.1f} |"
                f" {r['updates_per_s_per_scene']:.1f} | {r['kb_per_s_per_client']:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
