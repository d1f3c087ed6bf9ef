"""All reads and writes of the database; the only code that commits."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Table, bindparam, delete, func, insert, update
from sqlalchemy.exc import IntegrityError
from sqlmodel import Session, col, select

from app.models import (
    AngleChunk,
    AuditEvent,
    AuthToken,
    KneeSession,
    SampleChunk,
    SessionEvent,
    SessionStatus,
    ShareLink,
    Subject,
    SubjectCreate,
    SubjectUpdate,
    User,
    utcnow,
)


class ConflictError(Exception):
    """A write that would violate a uniqueness rule (message names the field and value)."""


# --- subjects ---------------------------------------------------------------------------------------


def create_subject(db: Session, data: SubjectCreate, *, owner_id: int | None = None) -> Subject:
    subject = Subject.model_validate(data, update={"owner_id": owner_id})
    db.add(subject)
    try:
        db.commit()
    except IntegrityError as err:
        db.rollback()
        raise ConflictError(f"a subject with code {data.code!r} already exists") from err
    db.refresh(subject)
    return subject


def list_subjects(
    db: Session, *, owner_id: int | None = None, offset: int = 0, limit: int = 100
) -> Sequence[Subject]:
    """Subjects by id; only those of ``owner_id`` when given (a clinician's view)."""
    stmt = select(Subject)
    if owner_id is not None:
        stmt = stmt.where(Subject.owner_id == owner_id)
    return db.exec(stmt.order_by(col(Subject.id)).offset(offset).limit(limit)).all()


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
    owner_id: int | None = None,
    offset: int = 0,
    limit: int = 100,
) -> Sequence[KneeSession]:
    stmt = select(KneeSession)
    if owner_id is not None:
        stmt = stmt.where(KneeSession.owner_id == owner_id)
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


def interrupt_running_sessions(db: Session, reason: str) -> int:
    """Sessions left 'running' by a server that died: mark them 'interrupted'. Returns how many."""
    stmt = (
        update(KneeSession)
        .where(col(KneeSession.status) == SessionStatus.running.value)
        .values(status=SessionStatus.interrupted.value, failure_reason=reason, ended_at=utcnow())
    )
    n = db.exec(stmt).rowcount
    db.commit()
    return int(n or 0)


def delete_session(db: Session, session_id: int) -> None:
    # Children first: correct on any backend, whether or not ON DELETE CASCADE is enforced.
    for table in (SampleChunk, AngleChunk, SessionEvent, ShareLink):
        db.exec(delete(table).where(col(table.session_id) == session_id))
    db.exec(delete(KneeSession).where(col(KneeSession.id) == session_id))
    db.commit()


# --- chunks and events ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ChunkRow:
    """One raw chunk and its angle chunk, as the pipeline host stores them (layouts in ``app.models``)."""

    session_id: int
    seq: int
    t0: float
    count: int
    raw: bytes
    angle: bytes
    has_mag: bool


def add_chunks(db: Session, chunks: Sequence[ChunkRow]) -> None:
    """Store many chunks (any sessions) in one transaction: the raw and angle rows, each session's
    ``n_samples`` bumped by its chunks' counts (and ``has_mag`` set). Core ``executemany`` statements,
    no ORM objects: this runs in the pipeline host, once per tick with chunks."""
    if not chunks:
        return
    rows = [{"session_id": c.session_id, "seq": c.seq, "t0": c.t0, "count": c.count} for c in chunks]
    db.execute(insert(SampleChunk), [{**r, "data": c.raw} for r, c in zip(rows, chunks, strict=True)])
    db.execute(insert(AngleChunk), [{**r, "data": c.angle} for r, c in zip(rows, chunks, strict=True)])
    per_session: dict[int, list[int]] = {}
    for c in chunks:
        n_mag = per_session.setdefault(c.session_id, [0, 0])
        n_mag[0] += c.count
        n_mag[1] |= c.has_mag
    sessions: Table = KneeSession.__table__  # type: ignore[attr-defined]
    bump = (
        update(sessions)
        .where(sessions.c.id == bindparam("sid"))
        .values(n_samples=sessions.c.n_samples + bindparam("n"))
    )
    db.execute(bump, [{"sid": sid, "n": n} for sid, (n, _) in per_session.items()])
    mag = [sid for sid, (_, m) in per_session.items() if m]
    if mag:
        db.execute(update(KneeSession).where(col(KneeSession.id).in_(mag)).values(has_mag=True))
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


# --- users, login tokens, share links, audit --------------------------------------------------------


def count_users(db: Session) -> int:
    return int(db.exec(select(func.count()).select_from(User)).one())


def get_user_by_name(db: Session, username: str) -> User | None:
    return db.exec(select(User).where(User.username == username)).first()


def create_user(db: Session, *, username: str, password_hash: str, is_admin: bool = False) -> User:
    user = User(username=username, password_hash=password_hash, is_admin=is_admin)
    db.add(user)
    try:
        db.commit()
    except IntegrityError as err:
        db.rollback()
        raise ConflictError(f"a user named {username!r} already exists") from err
    db.refresh(user)
    return user


def list_users(db: Session) -> Sequence[User]:
    return db.exec(select(User).order_by(col(User.id))).all()


def set_password_hash(db: Session, user: User, password_hash: str) -> None:
    user.password_hash = password_hash
    db.add(user)
    db.commit()


def first_admin(db: Session) -> User | None:
    return db.exec(select(User).where(col(User.is_admin).is_(True)).order_by(col(User.id))).first()


def add_token(db: Session, token: AuthToken) -> AuthToken:
    db.add(token)
    db.commit()
    db.refresh(token)
    return token


def token_with_user(db: Session, token_hash: str) -> tuple[AuthToken, User] | None:
    row = db.exec(select(AuthToken, User).join(User).where(AuthToken.token_hash == token_hash)).first()
    return None if row is None else (row[0], row[1])


def get_token(db: Session, token_id: int) -> AuthToken | None:
    return db.get(AuthToken, token_id)


def delete_token(db: Session, token_id: int) -> None:
    db.exec(delete(AuthToken).where(col(AuthToken.id) == token_id))
    db.commit()


def delete_expired_tokens(db: Session) -> int:
    n = db.exec(delete(AuthToken).where(col(AuthToken.expires_at) < utcnow())).rowcount
    db.commit()
    return int(n or 0)


def add_share_link(db: Session, link: ShareLink) -> ShareLink:
    db.add(link)
    db.commit()
    db.refresh(link)
    return link


def share_link_by_hash(db: Session, token_hash: str) -> ShareLink | None:
    return db.exec(select(ShareLink).where(ShareLink.token_hash == token_hash)).first()


def get_share_link(db: Session, link_id: int) -> ShareLink | None:
    return db.get(ShareLink, link_id)


def list_share_links(db: Session, session_id: int) -> Sequence[ShareLink]:
    stmt = select(ShareLink).where(ShareLink.session_id == session_id).order_by(col(ShareLink.id))
    return db.exec(stmt).all()


def revoke_share_link(db: Session, link: ShareLink) -> ShareLink:
    if link.revoked_at is None:
        link.revoked_at = utcnow()
        db.add(link)
        db.commit()
        db.refresh(link)
    return link


def add_audit(db: Session, event: AuditEvent) -> None:
    db.add(event)
    db.commit()


def list_audit(
    db: Session,
    *,
    session_id: int | None = None,
    action: str | None = None,
    offset: int = 0,
    limit: int = 100,
) -> Sequence[AuditEvent]:
    """Newest first."""
    stmt = select(AuditEvent)
    if session_id is not None:
        stmt = stmt.where(AuditEvent.session_id == session_id)
    if action is not None:
        stmt = stmt.where(AuditEvent.action == action)
    return db.exec(stmt.order_by(col(AuditEvent.id).desc()).offset(offset).limit(limit)).all()
