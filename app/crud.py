"""All reads and writes of the database; the only code that commits."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

from sqlalchemy import delete, func, update
from sqlalchemy.exc import IntegrityError
from sqlmodel import Session, col, select

from app.models import (
    AngleChunk,
    KneeSession,
    SampleChunk,
    SessionEvent,
    SessionStatus,
    Subject,
    SubjectCreate,
    SubjectUpdate,
    utcnow,
)


class ConflictError(Exception):
    """A write that would violate a uniqueness rule (message names the field and value)."""


# --- subjects ---------------------------------------------------------------------------------------


def create_subject(db: Session, data: SubjectCreate) -> Subject:
    subject = Subject.model_validate(data)
    db.add(subject)
    try:
        db.commit()
    except IntegrityError as err:
        db.rollback()
        raise ConflictError(f"a subject with code {data.code!r} already exists") from err
    db.refresh(subject)
    return subject


def list_subjects(db: Session, *, offset: int = 0, limit: int = 100) -> Sequence[Subject]:
    return db.exec(select(Subject).order_by(col(Subject.id)).offset(offset).limit(limit)).all()


def get_subject(db: Session, subject_id: int) -> Subject | None:
    return db.get(Subject, subject_id)


def update_subject(db: Session, subject: Subject, data: SubjectUpdate) -> Subject:
    subject.sqlmodel_update(data.model_dump(exclude_unset=True))
    db.add(subject)
    try:
        db.commit()
    except IntegrityError as err:
        db.rollback()
        raise ConflictError(f"a subject with code {data.code!r} already exists") from err
    db.refresh(subject)
    return subject


def count_subject_sessions(db: Session, subject_id: int) -> int:
    stmt = select(func.count()).select_from(KneeSession).where(KneeSession.subject_id == subject_id)
    return int(db.exec(stmt).one())


def delete_subject(db: Session, subject: Subject) -> None:
    # Explicit rather than relying on ON DELETE SET NULL, so it also holds where FKs are not enforced.
    db.exec(update(KneeSession).where(col(KneeSession.subject_id) == subject.id).values(subject_id=None))
    db.delete(subject)
    db.commit()


# --- sessions ---------------------------------------------------------------------------------------


def create_session(db: Session, row: KneeSession) -> KneeSession:
    db.add(row)
    db.commit()
    db.refresh(row)
    return row


def list_sessions(
    db: Session,
    *,
    status: str | None = None,
    subject_id: int | None = None,
    offset: int = 0,
    limit: int = 100,
) -> Sequence[KneeSession]:
    stmt = select(KneeSession)
    if status is not None:
        stmt = stmt.where(KneeSession.status == status)
    if subject_id is not None:
        stmt = stmt.where(KneeSession.subject_id == subject_id)
    return db.exec(stmt.order_by(col(KneeSession.id).desc()).offset(offset).limit(limit)).all()


def get_session(db: Session, session_id: int) -> KneeSession | None:
    return db.get(KneeSession, session_id)


def update_session(db: Session, session_id: int, **values: Any) -> None:
    """Set columns of one session row (used by the worker lifecycle: status, times, summary)."""
    db.exec(update(KneeSession).where(col(KneeSession.id) == session_id).values(**values))
    db.commit()


def mark_started(db: Session, session_id: int, *, params: dict[str, Any], seed: int) -> None:
    update_session(
        db, session_id, status=SessionStatus.running.value, started_at=utcnow(), params=params, seed=seed
    )


def finish_session(
    db: Session, session_id: int, *, status: SessionStatus, summary: dict[str, Any], reason: str | None
) -> None:
    """Write the end status, the failure reason (if any) and the pipeline summary fields."""
    update_session(db, session_id, status=status.value, ended_at=utcnow(), failure_reason=reason, **summary)


def fail_interrupted_sessions(db: Session, reason: str) -> int:
    """Sessions left 'running' by a server that died: mark them failed. Returns how many."""
    stmt = (
        update(KneeSession)
        .where(col(KneeSession.status) == SessionStatus.running.value)
        .values(status=SessionStatus.failed.value, failure_reason=reason, ended_at=utcnow())
    )
    n = db.exec(stmt).rowcount
    db.commit()
    return int(n or 0)


def delete_session(db: Session, session_id: int) -> None:
    # Children first: correct on any backend, whether or not ON DELETE CASCADE is enforced.
    for table in (SampleChunk, AngleChunk, SessionEvent):
        db.exec(delete(table).where(col(table.session_id) == session_id))
    db.exec(delete(KneeSession).where(col(KneeSession.id) == session_id))
    db.commit()


# --- chunks and events ------------------------------------------------------------------------------


def add_chunk(
    db: Session, session_id: int, *, seq: int, t0: float, count: int, raw: bytes, angle: bytes, has_mag: bool
) -> None:
    """Store one raw chunk and its angle chunk together and bump the session's sample count."""
    db.add(SampleChunk(session_id=session_id, seq=seq, t0=t0, count=count, data=raw))
    db.add(AngleChunk(session_id=session_id, seq=seq, t0=t0, count=count, data=angle))
    values: dict[str, Any] = {"n_samples": KneeSession.n_samples + count}
    if has_mag:
        values["has_mag"] = True
    db.exec(update(KneeSession).where(col(KneeSession.id) == session_id).values(**values))
    db.commit()


def add_event(db: Session, session_id: int, *, kind: str, t: float | None, detail: dict[str, Any]) -> None:
    db.add(SessionEvent(session_id=session_id, kind=kind, t=t, detail=detail))
    db.commit()


def list_events(db: Session, session_id: int) -> Sequence[SessionEvent]:
    stmt = select(SessionEvent).where(SessionEvent.session_id == session_id).order_by(col(SessionEvent.id))
    return db.exec(stmt).all()


def count_chunks(db: Session, session_id: int) -> int:
    stmt = select(func.count()).select_from(SampleChunk).where(SampleChunk.session_id == session_id)
    return int(db.exec(stmt).one())


def iter_chunk_pairs(
    db: Session, session_id: int, *, batch: int = 64
) -> Iterator[tuple[SampleChunk, AngleChunk | None]]:
    """Raw chunks in ``seq`` order with their angle chunks, fetched ``batch`` at a time (for exports)."""
    last = -1
    while True:
        raws = db.exec(
            select(SampleChunk)
            .where(SampleChunk.session_id == session_id, col(SampleChunk.seq) > last)
            .order_by(col(SampleChunk.seq))
            .limit(batch)
        ).all()
        if not raws:
            return
        seqs = [r.seq for r in raws]
        angles = {
            a.seq: a
            for a in db.exec(
                select(AngleChunk).where(AngleChunk.session_id == session_id, col(AngleChunk.seq).in_(seqs))
            ).all()
        }
        for r in raws:
            yield r, angles.get(r.seq)
        last = seqs[-1]
        db.expunge_all()
