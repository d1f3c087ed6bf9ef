"""``app.services.storage.ChunkStore`` on a real SQLite file with the real migrations.

What the pipeline host relies on: one transaction per flush keeps ``n_samples`` equal to the stored
chunks; a locked database keeps the chunks and stores them on a later flush; a chunk that can never be
stored (its session is gone) is dropped and reported without taking the other sessions' chunks down.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
from sqlalchemy import create_engine
from sqlalchemy.engine import Engine
from sqlmodel import Session

from app import crud
from app.core.db import make_engine
from app.core.migrations import upgrade_to_head
from app.crud import ChunkRow
from app.models import KneeSession
from app.services import storage
from app.services.storage import ChunkStore


def _db(tmp_path: Path) -> tuple[str, Engine]:
    path = tmp_path / "k.db"
    url = f"sqlite:///{path.as_posix()}"
    upgrade_to_head(url)
    return str(path), make_engine(url)


def _session(engine: Engine) -> int:
    with Session(engine) as db:
        row = crud.create_session(db, KneeSession(exercise="squats", source_kind="simulator", source={}))
        assert row.id is not None
        return row.id


def _chunk(sid: int, seq: int, n: int = 50, *, has_mag: bool = False) -> ChunkRow:
    t = np.arange(seq * n, (seq + 1) * n, dtype="<f8") / 100.0
    raw = t.tobytes() + np.zeros((n, 18), dtype="<f4").tobytes()
    return ChunkRow(sid, seq, float(t[0]), n, raw, np.zeros((n, 2), dtype="<f4").tobytes(), has_mag)


def _stored(path: str, sid: int) -> tuple[int, int, int]:
    """(n_samples, sum of raw chunk counts, angle chunks) as another process would read them."""
    db = sqlite3.connect(path)
    try:
        n = db.execute("SELECT n_samples FROM sessions WHERE id=?", (sid,)).fetchone()[0]
        raw = db.execute("SELECT COALESCE(SUM(count), 0) FROM sample_chunks WHERE session_id=?", (sid,))
        angle = db.execute("SELECT COUNT(*) FROM angle_chunks WHERE session_id=?", (sid,))
        return int(n), int(raw.fetchone()[0]), int(angle.fetchone()[0])
    finally:
        db.close()


def test_one_flush_stores_every_sessions_chunks_and_counts(tmp_path: Path) -> None:
    path, engine = _db(tmp_path)
    a, b = _session(engine), _session(engine)
    store = ChunkStore(lambda: engine)
    store.add(_chunk(a, 0), 10.0)
    store.add(_chunk(b, 0, 30, has_mag=True), 10.2)
    store.add(_chunk(a, 1), 10.5)
    out: list[object] = []
    written = store.flush(out)
    assert out == [] and store.pending == 0
    assert written == {a: (10.5, 100), b: (10.2, 30)}
    assert _stored(path, a) == (100, 100, 2)
    assert _stored(path, b) == (30, 30, 1)
    with Session(engine) as db:
        assert [crud.get_session(db, s).has_mag for s in (a, b)] == [False, True]  # type: ignore[union-attr]


def test_a_locked_database_keeps_the_chunks_for_a_later_flush(tmp_path: Path) -> None:
    path, engine = _db(tmp_path)
    sid = _session(engine)
    impatient = create_engine(f"sqlite:///{path}", connect_args={"timeout": 0.05})  # no 10 s busy wait
    store = ChunkStore(lambda: impatient)
    locker = sqlite3.connect(path, isolation_level=None)
    locker.execute("BEGIN EXCLUSIVE")
    try:
        store.add(_chunk(sid, 0), 1.0)
        out: list[tuple[object, ...]] = []
        assert store.flush(out, now=100.0) == {}
        assert store.pending == 1
        assert [m[0] for m in out] == ["store_error"] and "locked" in str(out[0][2]) and out[0][3] == 0
        assert store.flush(out, now=100.0 + storage.RETRY_S / 2) == {}  # not before RETRY_S ...
        assert len(out) == 1
    finally:
        locker.execute("ROLLBACK")
        locker.close()
    assert store.flush(out, now=100.0 + storage.RETRY_S) == {sid: (1.0, 50)}  # ... then stored once
    assert store.pending == 0 and len(out) == 1
    assert _stored(path, sid) == (50, 50, 1)


def test_a_chunk_of_a_deleted_session_is_dropped_and_reported_the_others_stored(tmp_path: Path) -> None:
    path, engine = _db(tmp_path)
    keep, gone = _session(engine), _session(engine)
    with Session(engine) as db:
        crud.delete_session(db, gone)
    store = ChunkStore(lambda: engine)
    store.add(_chunk(keep, 0), 1.0)
    store.add(_chunk(gone, 0), 1.0)
    store.add(_chunk(keep, 1), 1.5)
    out: list[tuple[object, ...]] = []
    assert store.flush(out) == {keep: (1.5, 100)}
    assert store.pending == 0
    assert [(m[0], m[1], m[3]) for m in out] == [("store_error", gone, 50)]
    assert _stored(path, keep) == (100, 100, 2)
