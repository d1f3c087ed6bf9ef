"""FastAPI dependencies, as ``Annotated`` aliases, and the one permission check: ``authorize``.

``authorize`` is applied once per router (``app.api.main``), never copied into routes. It finds who is
asking, from the first credential present:

1. ``Authorization: Bearer <token>`` — a login token (or a share-link token);
2. ``?share=<token>`` or ``X-Share-Token`` — a share link;
3. ``?token=<token>`` — WebSockets only (browsers cannot set headers there);
4. the ``knee_session`` cookie — a login token; state-changing requests must then echo the login's CSRF
   token in ``X-CSRF-Token`` (double submit: the ``knee_csrf`` cookie holds it for the page's script), and
   a WebSocket's ``Origin`` must be this server.

and then what they may do: a share link only the routes in ``SHARE_ROUTES`` (GET/WebSocket) of its own
session; a clinician only their own subjects and sessions; an admin everything. A route with a
``session_id`` path parameter is checked against that session here: not visible → 404 (WebSocket:
handshake refused), the same answer as a missing session, so ids of other clinicians' sessions leak
nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated, Any
from urllib.parse import urlsplit

from annotated_types import Ge, Le
from fastapi import Depends, HTTPException, WebSocketException, status
from sqlalchemy.engine import Engine
from sqlmodel import Session
from starlette.requests import HTTPConnection

from app import crud
from app.core import security
from app.core.config import Settings
from app.core.db import session_scope
from app.models import MAX_ID, KneeSession, ShareLink, Subject, User, utcnow
from app.services import accounts
from app.services.hub import Hub
from app.services.sessions import SessionManager

COOKIE_NAME = "knee_session"
CSRF_COOKIE = "knee_csrf"
CSRF_HEADER = "X-CSRF-Token"
SHARE_HEADER = "X-Share-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
SHARE_ROUTES = frozenset(
    {"get_session", "session_stream", "viser_page_redirect", "viser_page", "viser_socket"}
)
"""Route (endpoint) names a share link may use: watch the session, its live stream, its 3-D view."""


def get_settings(conn: HTTPConnection) -> Settings:
    settings: Settings = conn.app.state.settings
    return settings


def get_engine(conn: HTTPConnection) -> Engine:
    engine: Engine = conn.app.state.engine
    return engine


def get_db(conn: HTTPConnection) -> Iterator[Session]:
    yield from session_scope(conn.app.state.engine)


def get_manager(conn: HTTPConnection) -> SessionManager:
    manager: SessionManager = conn.app.state.manager
    return manager


def get_hub(conn: HTTPConnection) -> Hub:
    hub: Hub = conn.app.state.hub
    return hub


SettingsDep = Annotated[Settings, Depends(get_settings)]
EngineDep = Annotated[Engine, Depends(get_engine)]
DbDep = Annotated[Session, Depends(get_db)]
ManagerDep = Annotated[SessionManager, Depends(get_manager)]
HubDep = Annotated[Hub, Depends(get_hub)]

# Bounds as plain constraints, not a shared ``Path()`` FieldInfo: FastAPI 0.168 builds a route's
# parameters lazily, at its first request, from copies of the alias's FieldInfo. Once in CI (a cold
# numba cache: a live session compiling its kernels, the test taking 60 s) that build met a plain
# FieldInfo carrying the share-link route's alias "link_id", which pydantic warns about and the tests
# treat as an error; why only then is not known. Without a FieldInfo in the alias there is none to
# share. The routes' paths make these path parameters either way; the 422 for 0 or 2**31 is the same.
IdPath = Annotated[int, Ge(1), Le(MAX_ID)]


# --- who is asking ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Principal:
    """A signed-in user (``user``), or a share link watching one session (``share``)."""

    user: User | None = None
    share: ShareLink | None = None
    token_id: int | None = None
    csrf_token: str | None = None
    via_cookie: bool = False

    @property
    def is_admin(self) -> bool:
        return self.user is not None and self.user.is_admin

    @property
    def owner_filter(self) -> int | None:
        """``owner_id`` to filter lists by: None for an admin (everything)."""
        assert self.user is not None
        return None if self.user.is_admin else self.user.id

    def can_see_session(self, row: KneeSession) -> bool:
        if self.share is not None:
            return row.id == self.share.session_id
        return self.is_admin or (self.user is not None and row.owner_id == self.user.id)

    def can_see_subject(self, subject: Subject) -> bool:
        return self.is_admin or (self.user is not None and subject.owner_id == self.user.id)

    def still_valid(self, engine: Engine) -> bool:
        """Re-check against the database (long WebSockets: logout, revocation, expiry end them)."""
        with Session(engine) as db:
            if self.share is not None:
                link = crud.get_share_link(db, self.share.id or 0)
                return link is not None and _share_ok(link)
            tok = crud.get_token(db, self.token_id or 0)
            return tok is not None and _aware(tok.expires_at) > utcnow()


def _aware(dt: datetime) -> datetime:
    # SQLite returns naive datetimes for timezone=True columns: they were written in UTC.
    return dt if dt.tzinfo is not None else dt.replace(tzinfo=UTC)


def _share_ok(link: ShareLink) -> bool:
    return link.revoked_at is None and _aware(link.expires_at) > utcnow()


def _credential(conn: HTTPConnection) -> tuple[str, str] | None:
    """(kind, token) of the first credential present: kind is bearer, share, query or cookie."""
    auth = conn.headers.get("authorization")
    if auth:
        scheme, _, value = auth.partition(" ")
        return ("bearer", value.strip()) if scheme.lower() == "bearer" else ("invalid", "")
    share = conn.query_params.get("share") or conn.headers.get(SHARE_HEADER)
    if share:
        return "share", share
    if conn.scope["type"] == "websocket" and conn.query_params.get("token"):
        return "query", conn.query_params["token"]
    cookie = conn.cookies.get(COOKIE_NAME)
    if cookie:
        return "cookie", cookie
    return None


def resolve_principal(db: Session, conn: HTTPConnection) -> Principal | None:
    """The principal behind the request's credential, or None (no credential, or not valid)."""
    cred = _credential(conn)
    if cred is None or not cred[1] or len(cred[1]) > 200:
        return None
    kind, token = cred
    digest = security.token_hash(token)
    if kind != "share":
        found = crud.token_with_user(db, digest)
        if found is not None:
            tok, user = found
            if not user.is_active or _aware(tok.expires_at) <= utcnow():
                return None
            return Principal(
                user=user, token_id=tok.id, csrf_token=tok.csrf_token, via_cookie=kind == "cookie"
            )
        if kind == "cookie":
            return None
    link = crud.share_link_by_hash(db, digest)
    if link is None or not _share_ok(link):
        return None
    return Principal(share=link)


def _deny(conn: HTTPConnection, code: int, detail: str) -> Exception:
    if conn.scope["type"] == "websocket":
        return WebSocketException(code=status.WS_1008_POLICY_VIOLATION, reason=detail[:120])
    headers = {"WWW-Authenticate": "Bearer"} if code == 401 else None
    return HTTPException(status_code=code, detail=detail, headers=headers)


def _same_origin(conn: HTTPConnection) -> bool:
    origin = conn.headers.get("origin")
    if origin is None:
        return True  # not a browser
    return urlsplit(origin).netloc.lower() == conn.headers.get("host", "").lower()


def authorize(conn: HTTPConnection) -> Principal:
    """The permission dependency (see the module docstring). Raises 401/403/404 or refuses a WebSocket."""
    engine: Engine = conn.app.state.engine
    # A short-lived DB session of its own: a WebSocket must not hold a pooled connection for its lifetime.
    with Session(engine, expire_on_commit=False) as db:
        principal = resolve_principal(db, conn)
        if principal is None:
            raise _deny(conn, 401, "not signed in (or the login/share link expired): POST /api/auth/login")
        is_ws = conn.scope["type"] == "websocket"
        method = "GET" if is_ws else conn.scope.get("method", "GET")
        if principal.share is not None:
            endpoint = conn.scope.get("endpoint")
            if method not in SAFE_METHODS or getattr(endpoint, "__name__", "") not in SHARE_ROUTES:
                raise _deny(conn, 403, "a share link can only watch its session (no export, no control)")
        if principal.via_cookie:
            if is_ws and not _same_origin(conn):
                raise _deny(conn, 403, "WebSocket from another origin")
            if method not in SAFE_METHODS and not security.same(
                conn.headers.get(CSRF_HEADER, ""), principal.csrf_token or "-"
            ):
                raise _deny(conn, 403, f"missing or wrong {CSRF_HEADER} header (cookie sessions need it)")
        raw_sid = conn.path_params.get("session_id")
        if raw_sid is not None:
            try:
                sid = int(raw_sid)
            except (TypeError, ValueError):
                sid = None  # the route's own validation answers 422
            if sid is not None and 1 <= sid <= MAX_ID:
                row = crud.get_session(db, sid)
                visible = row is not None and principal.can_see_session(row)
                if not visible and not (is_ws and row is None and principal.is_admin):
                    raise _deny(conn, 404, f"session {sid} not found")
        return principal


PrincipalDep = Annotated[Principal, Depends(authorize)]


def current_user(principal: PrincipalDep) -> User:
    if principal.user is None:
        raise HTTPException(status_code=403, detail="sign in as a user for this")
    return principal.user


CurrentUser = Annotated[User, Depends(current_user)]


def require_admin(user: CurrentUser) -> User:
    if not user.is_admin:
        raise HTTPException(status_code=403, detail="admins only")
    return user


AdminUser = Annotated[User, Depends(require_admin)]


# --- rows the principal may see ---------------------------------------------------------------------


def get_session_row(session_id: IdPath, db: DbDep, principal: PrincipalDep) -> KneeSession:
    row = crud.get_session(db, session_id)
    if row is None or not principal.can_see_session(row):
        raise HTTPException(status_code=404, detail=f"session {session_id} not found")
    return row


def get_subject_row(subject_id: IdPath, db: DbDep, principal: PrincipalDep) -> Subject:
    row = crud.get_subject(db, subject_id)
    if row is None or not principal.can_see_subject(row):
        raise HTTPException(status_code=404, detail=f"subject {subject_id} not found")
    return row


SessionRowDep = Annotated[KneeSession, Depends(get_session_row)]
SubjectRowDep = Annotated[Subject, Depends(get_subject_row)]


# --- audit ------------------------------------------------------------------------------------------


def client_address(conn: HTTPConnection) -> str:
    return conn.client.host if conn.client else ""


def get_auditor(conn: HTTPConnection, db: DbDep, principal: PrincipalDep) -> Callable[..., None]:
    """``audit(action, session_id=..., **detail)`` records who (this principal), when and what."""

    def audit(action: str, *, session_id: int | None = None, **detail: Any) -> None:
        if principal.share is not None:
            detail.setdefault("share_link_id", principal.share.id)
        accounts.audit(
            db, action, user=principal.user, client=client_address(conn), session_id=session_id, **detail
        )

    return audit


AuditDep = Annotated[Callable[..., None], Depends(get_auditor)]
