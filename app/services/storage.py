"""Raw samples go to the database from the pipeline host itself, not through the server process.

The host that computes a session's frames also stores its chunks: once per tick, every chunk completed
in that tick goes into one transaction (``crud.add_chunks``), before the tick's results are handed to
the server. So storage never waits for the server process, whose event loop is the busiest part under
many viewers (BENCHMARKS.md "Load"), and a ``kill -9`` loses at most the chunk being filled (at most
``host.STORE_PERIOD_S`` of samples, plus what the host has not processed yet).

Failures: an ``OperationalError`` (database locked past the busy timeout, disk full, I/O) keeps the
chunks and retries them after ``RETRY_S``; any other error (the session row is gone, a duplicate
``seq``) retries the chunks one at a time and drops those that fail again. Every failure is reported
as ``("store_error", sid, reason, dropped_samples)`` for the server to log.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from sqlalchemy.engine import Engine
from sqlalchemy.exc import OperationalError
from sqlmodel import Session

from app import crud
from app.crud import ChunkRow

RETRY_S = 1.0


class ChunkStore:
    """Chunks waiting for the end of the tick, written in one transaction by ``flush``.

    ``engine`` is called once, at the first write: a host process builds its own engine there.
    """

    def __init__(self, engine: Callable[[], Engine]) -> None:
        self._make_engine = engine
        self._engine: Engine | None = None
        self._pending: list[tuple[ChunkRow, float]] = []
        self._retry_at = 0.0

    @property
    def pending(self) -> int:
        """Chunks not written yet."""
        return len(self._pending)

    def add(self, chunk: ChunkRow, t_wall_last: float) -> None:
        """Queue ``chunk``; ``t_wall_last`` is the wall-clock arrival of its newest sample (s, epoch)."""
        self._pending.append((chunk, t_wall_last))

    def flush(self, out: list[Any], *, now: float | None = None) -> dict[int, tuple[float, int]]:
        """Write what is pending; returns, per session written, the arrival time of its newest stored
        sample and the number of samples stored now. Errors are appended to ``out`` as ``store_error``
        messages."""
        now = time.time() if now is None else now
        if not self._pending or now < self._retry_at:
            return {}
        if self._engine is None:
            self._engine = self._make_engine()
        batch, self._pending = self._pending, []
        try:
            self._write([c for c, _ in batch])
            return _newest(batch)
        except OperationalError as err:
            self._pending = batch + self._pending
            self._retry_at = now + RETRY_S
            out.append(("store_error", None, _describe(err, len(batch)), 0))
            return {}
        except Exception:
            pass  # one bad chunk must not take the others down: try them one at a time
        stored: list[tuple[ChunkRow, float]] = []
        for item in batch:
            try:
                self._write([item[0]])
                stored.append(item)
            except OperationalError as err:
                self._pending.append(item)
                self._retry_at = now + RETRY_S
                out.append(("store_error", item[0].session_id, _describe(err, 1), 0))
            except Exception as err:
                out.append(("store_error", item[0].session_id, _describe(err, 1), item[0].count))
        return _newest(stored)

    def _write(self, chunks: list[ChunkRow]) -> None:
        assert self._engine is not None
        with Session(self._engine) as db:
            crud.add_chunks(db, chunks)


def _newest(items: list[tuple[ChunkRow, float]]) -> dict[int, tuple[float, int]]:
    out: dict[int, tuple[float, int]] = {}
    for chunk, t_wall in items:
        t_prev, n_prev = out.get(chunk.session_id, (t_wall, 0))
        out[chunk.session_id] = (max(t_prev, t_wall), n_prev + chunk.count)
    return out


def _describe(err: BaseException, n: int) -> str:
    first = str(err).splitlines()[0] if str(err) else ""
    return f"storing {n} chunk(s) failed: {type(err).__name__}: {first}"
