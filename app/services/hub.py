"""Per-session fan-out to WebSocket viewers, each with a bounded drop-oldest queue.

Lives on the event loop (the session manager hands messages over with ``call_soon_threadsafe``). A viewer
that cannot keep up loses its oldest messages, counted in ``Viewer.dropped``; it never slows the worker
or the other viewers. Encoded forms are computed once per message and shared by all viewers.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from typing import Any

import numpy as np

from app.services import wire


class AnglesMessage:
    """A batch of frames (``wire.FRAME_DTYPE`` records as bytes)."""

    kind = "angles"
    __slots__ = ("_binary", "_texts", "raw")

    def __init__(self, raw: bytes) -> None:
        self.raw = raw
        self._binary: bytes | None = None
        self._texts: list[str] | None = None

    @property
    def count(self) -> int:
        return len(self.raw) // wire.FRAME_DTYPE.itemsize

    def binary(self) -> bytes:
        if self._binary is None:
            self._binary = wire.encode_angles(np.frombuffer(self.raw, dtype=wire.FRAME_DTYPE))
        return self._binary

    def texts(self) -> list[str]:
        if self._texts is None:
            self._texts = wire.angles_json(np.frombuffer(self.raw, dtype=wire.FRAME_DTYPE))
        return self._texts


class ParticlesMessage:
    kind = "particles"
    __slots__ = ("_binary", "_texts", "raw", "t")

    def __init__(self, t: float, raw: bytes) -> None:
        self.t, self.raw = t, raw
        self._binary: bytes | None = None
        self._texts: list[str] | None = None

    def binary(self) -> bytes:
        if self._binary is None:
            self._binary = wire.encode_particles(self.t, np.frombuffer(self.raw, dtype=wire.PARTICLE_DTYPE))
        return self._binary

    def texts(self) -> list[str]:
        if self._texts is None:
            self._texts = [wire.particles_json(self.t, np.frombuffer(self.raw, dtype=wire.PARTICLE_DTYPE))]
        return self._texts


class TextMessage:
    """A JSON message (``status``, ``event``, ...): sent as text in both formats."""

    kind = "text"
    __slots__ = ("body",)

    def __init__(self, body: dict[str, Any]) -> None:
        self.body = body

    def binary(self) -> None:
        return None

    def texts(self) -> list[str]:
        return [wire.json_text(self.body)]


Message = AnglesMessage | ParticlesMessage | TextMessage


class Viewer:
    """One WebSocket client's queue.

    The viewer is *behind* from the first message dropped for it until its queue is next empty (it has
    caught up with the live stream); ``behind_s`` says for how long, so the WebSocket route can close a
    viewer that stays behind (``KNEE_VIEWER_STALL_CLOSE_S``).
    """

    def __init__(self, maxlen: int) -> None:
        self.queue: deque[Message] = deque(maxlen=maxlen)
        self.dropped = 0
        self.dropped_frames = 0
        self.sent_frames = 0
        self.behind_since: float | None = None  # time.monotonic() of the first drop since last caught up
        self._ready = asyncio.Event()

    def put(self, msg: Message) -> None:
        if len(self.queue) == self.queue.maxlen:
            old = self.queue[0]
            self.dropped += 1
            if isinstance(old, AnglesMessage):
                self.dropped_frames += old.count
            if self.behind_since is None:
                self.behind_since = time.monotonic()
        self.queue.append(msg)
        self._ready.set()

    async def get(self) -> Message:
        while not self.queue:
            self._ready.clear()
            await self._ready.wait()
        msg = self.queue.popleft()
        if not self.queue:
            self.behind_since = None  # caught up
        return msg

    def behind_s(self, now: float | None = None) -> float:
        """Seconds since the first drop this viewer has not caught up from (0 when it is not behind)."""
        if self.behind_since is None:
            return 0.0
        return (time.monotonic() if now is None else now) - self.behind_since


class Hub:
    def __init__(self) -> None:
        self._viewers: dict[int, set[Viewer]] = {}

    def subscribe(self, session_id: int, *, maxlen: int) -> Viewer:
        viewer = Viewer(maxlen)
        self._viewers.setdefault(session_id, set()).add(viewer)
        return viewer

    def unsubscribe(self, session_id: int, viewer: Viewer) -> None:
        viewers = self._viewers.get(session_id)
        if viewers is not None:
            viewers.discard(viewer)
            if not viewers:
                del self._viewers[session_id]

    def viewer_count(self, session_id: int) -> int:
        return len(self._viewers.get(session_id, ()))

    def publish(self, session_id: int, msg: Message) -> None:
        for viewer in self._viewers.get(session_id, ()):
            viewer.put(msg)

    def publish_many(self, items: list[tuple[int, Message]]) -> None:
        for session_id, msg in items:
            self.publish(session_id, msg)
