"""Database engine and the request-scoped DB session dependency.

SQLite is the embedded default; any SQLAlchemy URL works (the schema uses portable types only). On SQLite
every connection gets WAL journaling, foreign keys ON and a busy timeout, set when it connects.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sqlalchemy import event
from sqlalchemy.engine import Engine, make_url
from sqlmodel import Session, create_engine

SQLITE_BUSY_TIMEOUT_MS = 10_000
SQLITE_POOL_SIZE = 20


def make_engine(url: str, *, foreign_keys: bool = True) -> Engine:
    """An engine for ``url``; SQLite connections get the pragmas (foreign keys off only for migrations)."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True)
    file_db = bool(parsed.database and parsed.database != ":memory:")
    if file_db:
        Path(str(parsed.database)).parent.mkdir(parents=True, exist_ok=True)
    # A pool as large as the burst of threadpool reads (every open WebSocket re-checks its login every
    # few seconds, all at once after a reconnect wave): with the default 5 the overflow connections were
    # opened, given the pragmas and closed again for each burst.
    pool: dict[str, Any] = {"pool_size": SQLITE_POOL_SIZE, "max_overflow": SQLITE_POOL_SIZE}
    if not file_db:
        pool = {}  # in-memory: SQLAlchemy's single-connection pool
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 10.0}, **pool)

    @event.listens_for(engine, "connect")
    def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
        cur = dbapi_conn.cursor()
        if file_db:
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute(f"PRAGMA foreign_keys={'ON' if foreign_keys else 'OFF'}")
        cur.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cur.close()

    return engine


def session_scope(engine: Engine) -> Iterator[Session]:
    """Yield one DB session (the body of the FastAPI dependency; closed afterwards)."""
    with Session(engine, expire_on_commit=False) as session:
        yield session
