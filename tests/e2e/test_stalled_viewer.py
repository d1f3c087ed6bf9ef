"""End to end: a viewer that stops reading (its TCP window closes) never slows the others.

Real uvicorn, real worker processes, one simulated 100 Hz session, two reading ``websockets`` viewers and
one STALLED viewer: a raw socket with a 4 KiB ``SO_RCVBUF`` (set before connecting, so the window it
advertises stays tiny) that completes the WebSocket handshake and then never reads. The server's send
path to it fills (kernel buffers, then the transport's write buffer, then the viewer's bounded hub queue),
and from then on the hub drops that viewer's oldest messages. The test checks that

- the reading viewers still get >= 95 % of the session's frames, with bounded latency;
- the worker kept writing samples at ~100 Hz (``n_samples`` of the stored session grows);
- the server really dropped for the stalled viewer: when it finally reads, the backlog stops at a low
  frame index, then jumps (an ``index`` gap), and its ``status`` messages report ``dropped_messages > 0``
  (the only place the server exposes a viewer's drop counters).

And with a small ``KNEE_VIEWER_STALL_CLOSE_S``: a viewer that stays behind is closed with 4408 and can
reconnect, while the reading viewer of the same session stays connected.
"""

from __future__ import annotations

import asyncio
import fcntl
import itertools
import socket
import struct
import termios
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

from app.services import wire
from tests.e2e.conftest import LiveServer, run_server

TARGET = 1200  # frames 0..1199: 12 s of the 100 Hz session


@dataclass
class Reader:
    indices: list[np.ndarray] = field(default_factory=list)
    latencies: list[np.ndarray] = field(default_factory=list)
    bytes_in: int = 0


async def _read(url: str, out: Reader, *, timeout_s: float = 90.0) -> None:
    """A normal viewer: read until frame ``TARGET - 1`` arrived (or the generous timeout)."""
    async with websockets.connect(url, max_size=None) as ws:
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=left)
            except TimeoutError:
                return
            now = time.time()
            out.bytes_in += len(msg)
            if isinstance(msg, bytes) and msg[:4] == wire.TAG_ANGLES:
                rec = wire.decode_angles(msg)
                out.indices.append(rec["index"].astype(np.int64))
                out.latencies.append(now - rec["t_wall"])
                if int(rec["index"][-1]) >= TARGET - 1:
                    return


async def _handshake(url: str) -> tuple[socket.socket, ClientProtocol]:
    """Open a raw socket with a tiny receive buffer and complete the WebSocket handshake on it, reading
    the server's answer byte by byte so that not one byte past the 101 response leaves the kernel.

    Returns the socket and websockets' own protocol state machine (sans I/O) that parsed the
    handshake and parses the frames that follow: the socket's reads stay in the test's hands."""
    u = urlsplit(url)
    assert u.hostname is not None and u.port is not None
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connect: fixes the window scale
    # An Ethernet-sized MSS, as any client off this machine has. Over loopback the MSS is ~64 KiB, the
    # kernel then grows the server's send buffer to its 4 MiB limit, and ~2.7 MB (all of the 12 s and
    # more) sat in the kernel without one drop: the stall never reached the server's own send path.
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_MAXSEG, 1460)
    sock.setblocking(False)
    loop = asyncio.get_running_loop()
    await loop.sock_connect(sock, (u.hostname, u.port))
    # no extensions offered: the server sends uncompressed, the most bytes per frame
    proto = ClientProtocol(parse_uri(url), max_size=None)
    proto.send_request(proto.connect())
    for data in proto.data_to_send():
        await loop.sock_sendall(sock, data)
    while proto.state is State.CONNECTING:
        byte = await asyncio.wait_for(loop.sock_recv(sock, 1), timeout=30)
        assert byte, "server closed during the handshake"
        proto.receive_data(byte)
    assert proto.state is State.OPEN, proto.handshake_exc  # a 101 with the right Sec-WebSocket-Accept
    proto.events_received()  # the response
    return sock, proto


def _received(proto: ClientProtocol, chunk: bytes) -> list[Frame]:
    """The server frames completed by ``chunk`` (a protocol error, e.g. a masked frame, fails the test)."""
    proto.receive_data(chunk)
    assert proto.parser_exc is None, proto.parser_exc
    return [f for f in proto.events_received() if isinstance(f, Frame)]


@dataclass
class Stalled:
    queued_at_resume: int = 0  # bytes waiting in its kernel receive buffer when it starts reading
    bytes_in: int = 0
    indices: list[np.ndarray] = field(default_factory=list)
    bytes_before_gap: int = 0  # bytes that left the server before its send path blocked
    statuses: list[dict[str, Any]] = field(default_factory=list)


async def _drain(
    sock: socket.socket, proto: ClientProtocol, out: Stalled, *, timeout_s: float = 20.0
) -> None:
    """Read what the stalled viewer missed, until it is live again and a status message came after it."""
    out.queued_at_resume = struct.unpack("i", fcntl.ioctl(sock, termios.FIONREAD, b"\0\0\0\0"))[0]
    loop = asyncio.get_running_loop()
    last = -1
    live = False
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        try:
            chunk = await asyncio.wait_for(loop.sock_recv(sock, 65536), timeout=left)
        except TimeoutError:
            return
        if not chunk:
            return
        out.bytes_in += len(chunk)
        for frame in _received(proto, chunk):
            payload = bytes(frame.data)
            if frame.opcode is Opcode.BINARY and payload[:4] == wire.TAG_ANGLES:
                idx = wire.decode_angles(payload)["index"].astype(np.int64)
                if out.bytes_before_gap == 0 and last >= 0 and idx[0] > last + 1:
                    out.bytes_before_gap = out.bytes_in - len(chunk)
                out.indices.append(idx)
                last = int(idx[-1])
                live = live or last >= TARGET
            elif frame.opcode is Opcode.TEXT:
                body = orjson.loads(payload)
                if body.get("type") == "status":
                    out.statuses.append(body)
                    if live and body.get("viewer", {}).get("dropped_messages", 0) > 0:
                        return
            elif frame.opcode is Opcode.CLOSE:
                return


async def _poll_samples(
    c: httpx.AsyncClient, sid: int, stop: asyncio.Event, out: list[tuple[float, int]]
) -> None:
    while not stop.is_set():
        r = await c.get(f"/api/sessions/{sid}")
        r.raise_for_status()
        out.append((time.monotonic(), int(r.json()["n_samples"])))
        await asyncio.sleep(1.0)


def test_stalled_viewer_does_not_slow_the_others(live_server: LiveServer) -> None:
    with live_server.client() as c:
        r = c.post("/api/sessions", json={"exercise": "squats", "source": {"kind": "simulator"}})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
    url = live_server.ws(f"/ws/sessions/{sid}")

    async def run() -> tuple[list[Reader], Stalled, list[tuple[float, int]], dict[str, Any]]:
        async with httpx.AsyncClient(base_url=live_server.base, headers=live_server.headers, timeout=30) as c:
            sock, proto = await _handshake(url)
            try:
                readers = [Reader(), Reader()]
                tasks = [asyncio.create_task(_read(url, rd)) for rd in readers]
                await asyncio.sleep(0.5)  # all three subscribed before the first sample exists
                r = await c.post(f"/api/sessions/{sid}/start")
                assert r.status_code == 200, r.text
                stop = asyncio.Event()
                samples: list[tuple[float, int]] = []
                poller = asyncio.create_task(_poll_samples(c, sid, stop, samples))
                await asyncio.gather(*tasks)
                stop.set()
                await poller
                stalled = Stalled()
                await _drain(sock, proto, stalled)  # the session still runs: the viewer catches up to live
            finally:
                sock.close()
            stopped = (await c.post(f"/api/sessions/{sid}/stop")).json()
        return readers, stalled, samples, stopped

    readers, stalled, samples, stopped = asyncio.run(run())

    # The reading viewers: complete enough and timely, although the third viewer never read.
    for rd in readers:
        print(
            f"\nreading viewer: {len(np.unique(np.concatenate(rd.indices)))} frames, latency p50/p99/max ms"
            f" {np.round(np.percentile(np.concatenate(rd.latencies), [50, 99, 100]) * 1e3, 1)}"
        )
        idx = np.unique(np.concatenate(rd.indices))
        assert len(idx[idx < TARGET]) >= 0.95 * TARGET, (len(idx[idx < TARGET]), TARGET)
        lat = np.concatenate(rd.latencies)
        assert np.percentile(lat, 99) < 2.0, np.percentile(lat, [50, 99, 100])

    # The worker kept writing samples at ~100 Hz (stored 4 times a second) the whole time.
    (t0, n0), (t1, n1) = samples[1], samples[-1]
    assert t1 - t0 >= 8.0, samples
    rate = (n1 - n0) / (t1 - t0)
    print(f"\nstored samples: {n0} -> {n1} in {t1 - t0:.1f} s = {rate:.1f} Hz")
    assert 80.0 <= rate <= 120.0, (rate, samples)
    assert all(b[1] >= a[1] for a, b in itertools.pairwise(samples))
    assert stopped["n_samples"] >= TARGET

    # The stalled viewer: the server's send path to it really filled, and the hub dropped for it only.
    got = np.concatenate(stalled.indices)
    output = readers[0].bytes_in  # what the session sent a reading viewer meanwhile (decompressed)
    print(
        f"\nstalled viewer: {stalled.queued_at_resume} B in its receive buffer after the stall,"
        f" {stalled.bytes_before_gap} B arrived before its first index gap, {stalled.bytes_in} B in all;"
        f" a reading viewer got {output} B ({TARGET} frames); stalled got {len(np.unique(got))} frames,"
        f" index {int(got.min())}..{int(got.max())}; last status viewer counters:"
        f" {stalled.statuses[-1].get('viewer') if stalled.statuses else None}"
    )
    assert np.all(np.diff(got) > 0)  # in order, never duplicated
    assert 0 < stalled.bytes_before_gap < 0.5 * output  # blocked long before the session's output
    missing = int(got.max() - got.min() + 1 - len(np.unique(got)))
    assert missing >= 0.5 * TARGET, missing  # the hub dropped most of the stall for this viewer
    counters = [s["viewer"] for s in stalled.statuses if "viewer" in s]
    assert counters and counters[-1]["dropped_messages"] > 0 and counters[-1]["dropped_frames"] > 0
    assert counters[-1]["dropped_frames"] >= 0.5 * TARGET


STALL_CLOSE_S = 2.0


async def _until_closed(
    sock: socket.socket, proto: ClientProtocol, *, timeout_s: float = 60.0
) -> tuple[int | None, str, int]:
    """Read everything the server sent the stalled viewer; returns (close code, reason, frames before it)."""
    loop = asyncio.get_running_loop()
    frames = 0
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        try:
            chunk = await asyncio.wait_for(loop.sock_recv(sock, 65536), timeout=left)
        except TimeoutError:
            break
        if not chunk:
            break
        for frame in _received(proto, chunk):
            if frame.opcode is Opcode.BINARY and frame.data[:4] == wire.TAG_ANGLES:
                frames += len(wire.decode_angles(bytes(frame.data)))
            elif frame.opcode is Opcode.CLOSE:
                close = proto.close_rcvd
                return (close.code, close.reason, frames) if close else (None, "", frames)
    return None, "", frames


def test_a_viewer_that_stays_behind_is_closed_with_4408_and_can_reconnect(tmp_path: Path) -> None:
    """KNEE_VIEWER_STALL_CLOSE_S (small here): the stalled viewer is unsubscribed and gets close code
    4408 behind its buffered data; the reading viewer of the same session stays connected throughout,
    and a new connection of the closed viewer streams live frames again."""
    with run_server(tmp_path, worker_processes=1, viewer_stall_close_s=STALL_CLOSE_S) as srv:
        # generous: a fresh host compiles the pipeline first when its numba cache is stale
        with httpx.Client(base_url=srv.base, headers=srv.headers, timeout=120) as c:
            sid = c.post("/api/sessions?start=true", json={"exercise": "squats"}).json()["id"]
        url = srv.ws(f"/ws/sessions/{sid}")

        async def run() -> tuple[tuple[int | None, str, int], list[int], Reader, Reader]:
            async with httpx.AsyncClient(base_url=srv.base, headers=srv.headers, timeout=30) as c:

                async def viewers() -> int:
                    return int((await c.get(f"/api/sessions/{sid}")).json()["live"]["viewers"])

                reader = Reader()
                async with websockets.connect(url, max_size=None) as ws:
                    sock, proto = await _handshake(url)
                    try:
                        counts = [await viewers()]  # both subscribed
                        end = time.monotonic() + 60
                        while counts[-1] > 1 and time.monotonic() < end:  # until the server lets go
                            try:
                                msg = await asyncio.wait_for(ws.recv(), timeout=0.2)
                            except TimeoutError:
                                continue
                            if isinstance(msg, bytes) and msg[:4] == wire.TAG_ANGLES:
                                reader.indices.append(wire.decode_angles(msg)["index"].astype(np.int64))
                                if len(reader.indices) % 5 == 0:
                                    counts.append(await viewers())
                        closed = await _until_closed(sock, proto)
                    finally:
                        sock.close()
                    await ws.send('{"type": "ping"}')  # the reading viewer is still connected
                    pong = False
                    while not pong:
                        msg = await asyncio.wait_for(ws.recv(), timeout=30)
                        pong = isinstance(msg, str) and orjson.loads(msg).get("type") == "pong"
                again = Reader()
                await _read_frames(url, again, 50)
            return closed, counts, reader, again

        (code, reason, frames), counts, reader, again = asyncio.run(run())
    print(f"\nviewers seen {counts}; stalled viewer: {frames} frames, then close {code} {reason!r}")
    assert counts[0] == 2 and counts[-1] == 1
    assert code == 4408 and "too slow" in reason
    idx = np.unique(np.concatenate(reader.indices))
    assert len(idx) >= 0.95 * (idx.max() - idx.min() + 1)  # the reading viewer kept its frames
    got = np.concatenate(again.indices)
    assert len(got) >= 50 and got.min() > idx.max()  # the reconnected viewer streams new frames


async def _read_frames(url: str, out: Reader, n: int, *, timeout_s: float = 60.0) -> None:
    async with websockets.connect(url, max_size=None) as ws:
        end = time.monotonic() + timeout_s
        while sum(len(i) for i in out.indices) < n and (left := end - time.monotonic()) > 0:
            msg = await asyncio.wait_for(ws.recv(), timeout=left)
            if isinstance(msg, bytes) and msg[:4] == wire.TAG_ANGLES:
                out.indices.append(wire.decode_angles(msg)["index"].astype(np.int64))
