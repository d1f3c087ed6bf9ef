"""Sign in and out; users and the audit log (admins).

``POST /api/auth/login`` with ``{"username", "password"}`` sets the ``knee_session`` cookie (HttpOnly,
SameSite=Strict, Secure behind TLS) and the ``knee_csrf`` cookie (readable by the page's script, which
echoes it in ``X-CSRF-Token``), and returns ``{"access_token": ...}`` for API clients (``Authorization:
Bearer``) and WebSockets (``?token=``). Failed logins are rate-limited per client and per username.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

from fastapi import APIRouter, HTTPException, Query, Request, Response, status

from app import crud
from app.api.deps import (
    COOKIE_NAME,
    CSRF_COOKIE,
    AdminUser,
    AuditDep,
    CurrentUser,
    DbDep,
    PrincipalDep,
    SettingsDep,
    client_address,
)
from app.core import security
from app.core.security import LoginLimiter
from app.models import (
    MAX_ID,
    AuditEvent,
    AuditEventPublic,
    ErrorBody,
    LoginRequest,
    LoginResponse,
    User,
    UserCreate,
    UserPublic,
)
from app.services import accounts

log = logging.getLogger(__name__)

router = APIRouter(prefix="/api/auth", tags=["auth"])
admin_router = APIRouter(tags=["admin"])
ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorBody, "description": "Wrong username or password"},
    429: {"model": ErrorBody, "description": "Too many failed logins; see Retry-After"},
}


def _limiter(request: Request) -> LoginLimiter:
    limiter: LoginLimiter = request.app.state.login_limiter
    return limiter


def _secure(request: Request, mode: str) -> bool:
    return mode == "always" or (mode == "auto" and request.url.scheme == "https")


@router.post("/login", response_model=LoginResponse, responses=ERRORS)
def login(data: LoginRequest, request: Request, response: Response, db: DbDep, settings: SettingsDep) -> Any:
    """Check the password; on success set the session cookie and return the bearer token."""
    client = client_address(request)
    keys = [f"ip:{client}", f"user:{data.username.lower()}"]
    limiter = _limiter(request)
    wait = limiter.retry_after(keys)
    if wait > 0:
        log.warning("login throttled for %r from %s", data.username, client)
        raise HTTPException(
            status_code=429,
            detail=f"too many failed logins; try again in {math.ceil(wait)} s",
            headers={"Retry-After": str(math.ceil(wait))},
        )
    user = crud.get_user_by_name(db, data.username)
    ok = security.verify_password(user.password_hash if user else None, data.password)
    if user is None or not ok or not user.is_active:
        limiter.failed(keys)
        accounts.audit(db, "login.failed", user=None, username=data.username, client=client)
        raise HTTPException(
            status_code=401, detail="wrong username or password", headers={"WWW-Authenticate": "Bearer"}
        )
    limiter.succeeded(keys[1])
    if security.needs_rehash(user.password_hash):
        crud.set_password_hash(db, user, security.hash_password(data.password))
    token, row = accounts.issue_token(db, user, settings)
    accounts.audit(db, "login", user=user, client=client)
    secure = _secure(request, settings.cookie_secure)
    common: dict[str, Any] = {
        "max_age": settings.token_ttl_s,
        "samesite": "strict",
        "secure": secure,
        "path": "/",
    }
    response.set_cookie(COOKIE_NAME, token, httponly=True, **common)
    response.set_cookie(CSRF_COOKIE, row.csrf_token, httponly=False, **common)
    return LoginResponse(
        access_token=token,
        csrf_token=row.csrf_token,
        expires_at=row.expires_at,
        user=UserPublic.model_validate(user),
    )


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(principal: PrincipalDep, request: Request, response: Response, db: DbDep) -> None:
    """End this login (its token stops working everywhere, open WebSockets within seconds)."""
    if principal.token_id is not None:
        crud.delete_token(db, principal.token_id)
        accounts.audit(db, "logout", user=principal.user, client=client_address(request))
    response.delete_cookie(COOKIE_NAME, path="/", samesite="strict", httponly=True)
    response.delete_cookie(CSRF_COOKIE, path="/", samesite="strict")


@router.get("/me", response_model=UserPublic)
def me(user: CurrentUser) -> User:
    return user


# --- admin ------------------------------------------------------------------------------------------


@admin_router.post(
    "/api/users",
    status_code=status.HTTP_201_CREATED,
    response_model=UserPublic,
    responses={409: {"model": ErrorBody}},
)
def create_user(data: UserCreate, db: DbDep, admin: AdminUser, audit: AuditDep) -> User:
    """Create a clinician (or, with ``is_admin``, another admin)."""
    try:
        user = crud.create_user(
            db,
            username=data.username,
            password_hash=security.hash_password(data.password),
            is_admin=data.is_admin,
        )
    except crud.ConflictError as err:
        raise HTTPException(status_code=409, detail=str(err)) from err
    audit("user.create", new_user=user.username, is_admin=user.is_admin)
    return user


@admin_router.get("/api/users", response_model=list[UserPublic])
def list_users(db: DbDep, admin: AdminUser) -> Sequence[User]:
    return crud.list_users(db)


@admin_router.get("/api/audit", response_model=list[AuditEventPublic])
def list_audit(
    db: DbDep,
    admin: AdminUser,
    session_id: int | None = Query(None, ge=1, le=MAX_ID),
    action: str | None = Query(None, max_length=64, description="e.g. export.csv, login.failed"),
    offset: int = Query(0, ge=0, le=MAX_ID),
    limit: int = Query(100, ge=1, le=1000),
) -> Sequence[AuditEvent]:
    """Newest first: logins, exports, share links, deletions."""
    return crud.list_audit(db, session_id=session_id, action=action, offset=offset, limit=limit)
