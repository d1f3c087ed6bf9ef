"""End to end: real uvicorn, real worker processes, a real ``websockets`` client."""

from __future__ import annotations

import asyncio
import io
import time

import numpy as np
import orjson
import websockets

from app.services import wire
from pipeline.recording import write_csv
from pipeline.simulate import SimParams, simulate
from tests.e2e.conftest import LiveServer


async def _collect(
    url: str, *, until_index: int, timeout_s: float = 60.0
) -> tuple[list[np.ndarray], list[dict], list[bytes]]:
    """Receive until a frame with ``index >= until_index`` arrived (or the generous timeout)."""
    frames: list[np.ndarray] = []
    texts: list[dict] = []
    particles: list[bytes] = []
    async with websockets.connect(url, max_size=None) as ws:
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=left)
            except TimeoutError:
                break
            if isinstance(msg, bytes):
                if msg[:4] == wire.TAG_ANGLES:
                    frames.append(wire.decode_angles(msg))
                    if int(frames[-1]["index"][-1]) >= until_index:
                        break
                else:
                    particles.append(msg)
            else:
                texts.append(orjson.loads(msg))
    return frames, texts, particles


def test_binary_viewer_gets_at_least_95_percent_of_a_100hz_session(live_server: LiveServer) -> None:
    with live_server.client() as c:
        sid = c.post("/api/sessions", json={"exercise": "squats", "source": {"kind": "simulator"}}).json()[
            "id"
        ]

        async def run() -> tuple[list[np.ndarray], list[dict], list[bytes]]:
            task = asyncio.create_task(_collect(live_server.ws(f"/ws/sessions/{sid}"), until_index=399))
            await asyncio.sleep(0.3)  # subscribed before the first sample exists
            r = await asyncio.to_thread(c.post, f"/api/sessions/{sid}/start")
            assert r.status_code == 200, r.text
            return await task

        frames, texts, particles = asyncio.run(run())
        stopped = c.post(f"/api/sessions/{sid}/stop").json()
    records = np.concatenate(frames)
    records = records[records["index"] < 400]  # the last batch may overshoot
    idx = records["index"].astype(np.int64)
    expected = 400  # 4 s at 100 Hz
    assert len(np.unique(idx)) >= 0.95 * expected
    assert np.all(np.diff(idx) > 0)  # in order, no duplicates
    assert np.allclose(np.diff(records["t"]), 0.01, atol=1e-6)
    assert np.isfinite(records["angle_deg"][-100:]).all()
    assert np.allclose(np.linalg.norm(records["j1"][-1]), 1.0, atol=1e-6)
    assert len(frames) < expected / 2  # batched, several samples per message
    assert texts[0]["type"] == "status"
    assert len(particles) >= 15  # ~10 Hz for 4 s
    _t, cloud = wire.decode_particles(particles[-1])
    assert 0 < len(cloud) <= 256 and np.isclose(cloud["weight"].sum(), 1.0, atol=1e-3)
    assert stopped["status"] == "stopped"
    assert stopped["n_samples"] >= expected
    assert stopped["j1"] is not None and len(stopped["j1"]) == 3


def test_json_viewer_and_zero_pose_control(live_server: LiveServer) -> None:
    with live_server.client() as c:
        sid = c.post(
            "/api/sessions?start=true", json={"exercise": "squats", "source": {"kind": "simulator"}}
        ).json()["id"]

        async def run() -> tuple[list[dict], dict]:
            got: list[dict] = []
            async with websockets.connect(live_server.ws(f"/ws/sessions/{sid}?format=json")) as ws:
                n_angles = n_particles = 0
                while n_angles < 150 or n_particles < 1:
                    got.append(orjson.loads(await asyncio.wait_for(ws.recv(), timeout=10)))
                    n_angles += got[-1]["type"] == "angle"
                    n_particles += got[-1]["type"] == "particles"
                await ws.send('{"type": "zero_pose"}')
                await ws.send("not json")
                reply: dict = {}
                errors = 0
                while not reply or not errors:
                    m = orjson.loads(await asyncio.wait_for(ws.recv(), timeout=5))
                    if m["type"] == "zero_pose":
                        reply = m
                    errors += m["type"] == "error"
            return got, reply

        got, reply = asyncio.run(run())
        c.post(f"/api/sessions/{sid}/stop")
        events = c.get(f"/api/sessions/{sid}/events").json()
    angles = [m for m in got if m["type"] == "angle"]
    assert np.all(np.diff([m["index"] for m in angles]) > 0)
    a = angles[-1]
    assert set(a) >= {"t", "angle_deg", "j1", "j2", "axis_spread_deg", "rom_min_deg", "rom_max_deg", "reps"}
    assert len(a["j1"]) == 3 and len(a["j2"]) == 3
    assert any(m["type"] == "particles" and len(m["j1"]) <= 256 for m in got)
    assert reply["ok"] is True and isinstance(reply["zero_pose_bias_deg"], float)
    assert any(e["kind"] == "zero_pose_set" for e in events)


def test_a_slip_in_an_uploaded_walk_reaches_the_viewer_as_zero_pending(live_server: LiveServer) -> None:
    """The shank sensor slips at 25 s: every frame from the re-initialisation until the zero is
    re-anchored on the new axis says so, and none before. (An upload's pipeline seed is random: over
    seeds 0-19 the zero came back at 30.4-35.1 s, session 18; the re-anchoring waits at most 15 s of
    converged axis.)"""
    sim = simulate(SimParams(exercise="walking", duration_s=50.0, slip_at_s=25.0), np.random.default_rng(1))
    buf = io.StringIO()
    write_csv(sim.recording, buf)
    with live_server.client() as c:
        r = c.post("/api/recordings?start=false", files={"file": ("slip.csv", buf.getvalue().encode())})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]

        async def run() -> list[dict]:
            got: list[dict] = []
            async with websockets.connect(live_server.ws(f"/ws/sessions/{sid}?format=json")) as ws:
                # (run alone on a cold numba cache, the worker compiles the kernels first)
                await asyncio.to_thread(c.post, f"/api/sessions/{sid}/start", timeout=120)
                while True:
                    m = orjson.loads(await asyncio.wait_for(ws.recv(), timeout=120))
                    got.append(m)
                    if m["type"] == "status" and m["status"] in ("completed", "failed"):
                        return got

        got = asyncio.run(run())
        latest = c.get(f"/api/sessions/{sid}").json()
    assert got[-1]["status"] == "completed", got[-1]
    angles = [m for m in got if m["type"] == "angle"]
    assert len(angles) >= 0.95 * len(sim.recording)
    t = np.array([m["t"] for m in angles])
    pending = np.array([m["zero_pending"] for m in angles])
    assert pending.any() and not pending[t < 25.0].any()
    assert 25.0 < t[pending].min() < 29.0 and t[pending].max() < 45.0 and not pending[-1]
    assert any(m["type"] == "event" and m["event"] == "axis_reinitialised" for m in got)
    assert latest["status"] == "completed"


def test_unknown_session_websocket_closes_with_4404(live_server: LiveServer) -> None:
    async def run() -> tuple[dict, int | None]:
        async with websockets.connect(live_server.ws("/ws/sessions/999999")) as ws:
            first = orjson.loads(await ws.recv())
            try:
                await asyncio.wait_for(ws.recv(), timeout=5)
            except websockets.ConnectionClosed as err:
                return first, err.rcvd.code if err.rcvd else None
        return first, None

    first, code = asyncio.run(run())
    assert first["type"] == "error" and "999999" in first["detail"]
    assert code == 4404
