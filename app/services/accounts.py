"""Accounts: the first admin, logins (token issue/revoke), share links, the audit trail."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import timedelta
from typing import Any

from sqlalchemy.engine import Engine
from sqlmodel import Session

from app import crud
from app.core import security
from app.core.config import Settings
from app.models import AuditEvent, AuthToken, ShareLink, User, utcnow


@dataclass(frozen=True)
class Bootstrap:
    """What ``ensure_first_admin`` did: the admin's name and, when it made one up, the password."""

    username: str
    created: bool
    generated_password: str | None


def ensure_first_admin(engine: Engine, settings: Settings) -> Bootstrap:
    """With no user in the database, create the admin from ``KNEE_ADMIN_USER``/``KNEE_ADMIN_PASSWORD``,
    or with a random password (returned so the caller prints it once; it is stored only as a hash)."""
    with Session(engine) as db:
        if crud.count_users(db):
            admin = crud.first_admin(db)
            return Bootstrap(admin.username if admin else settings.admin_user, False, None)
        given = settings.admin_password.get_secret_value() if settings.admin_password else ""
        password = given or security.random_password()
        crud.create_user(
            db, username=settings.admin_user, password_hash=security.hash_password(password), is_admin=True
        )
        return Bootstrap(settings.admin_user, True, None if given else password)


def issue_token(db: Session, user: User, settings: Settings) -> tuple[str, AuthToken]:
    """A new login token for ``user`` (returned once; the database keeps its hash)."""
    assert user.id is not None
    token = security.new_token()
    row = AuthToken(
        user_id=user.id,
        token_hash=security.token_hash(token),
        csrf_token=security.new_token(),
        expires_at=utcnow() + timedelta(seconds=settings.token_ttl_s),
    )
    crud.delete_expired_tokens(db)
    return token, crud.add_token(db, row)


def create_share_link(
    db: Session, *, session_id: int, user: User, expires_in_s: int, note: str
) -> tuple[str, ShareLink]:
    token = security.new_token()
    link = ShareLink(
        session_id=session_id,
        token_hash=security.token_hash(token),
        created_by=user.id,
        expires_at=utcnow() + timedelta(seconds=expires_in_s),
        note=note,
    )
    return token, crud.add_share_link(db, link)


def audit(
    db: Session,
    action: str,
    *,
    user: User | None,
    client: str = "",
    session_id: int | None = None,
    username: str | None = None,
    **detail: Any,
) -> None:
    """Append one audit event (who, when, what)."""
    crud.add_audit(
        db,
        AuditEvent(
            user_id=user.id if user else None,
            username=(user.username if user else username or "")[:64],
            action=action,
            session_id=session_id,
            client=client[:100],
            detail=detail,
        ),
    )
