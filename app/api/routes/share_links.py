"""Share links: read-only remote monitoring of one session (watch angle, ROM, 3-D view; no export or
control), expiring and revocable. The token is shown once, at creation."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import APIRouter, HTTPException, status

from app import crud
from app.api.deps import AuditDep, CurrentUser, DbDep, IdPath, PrincipalDep, SessionRowDep
from app.models import ErrorBody, SessionStatus, ShareLink, ShareLinkCreate, ShareLinkCreated, ShareLinkPublic
from app.services import accounts

router = APIRouter(tags=["share links"])
ERRORS: dict[int | str, dict[str, Any]] = {404: {"model": ErrorBody}, 409: {"model": ErrorBody}}
WATCHABLE = frozenset({SessionStatus.created.value, SessionStatus.running.value})


@router.post(
    "/api/sessions/{session_id}/share-links",
    status_code=status.HTTP_201_CREATED,
    response_model=ShareLinkCreated,
    responses=ERRORS,
)
def create_share_link(
    row: SessionRowDep, data: ShareLinkCreate, db: DbDep, user: CurrentUser, audit: AuditDep
) -> ShareLinkCreated:
    """A link to watch this session live until it expires or is revoked: ``/?session=ID&share=TOKEN``."""
    if row.status not in WATCHABLE:
        raise HTTPException(status_code=409, detail=f"session {row.id} is {row.status}; only a live session")
    assert row.id is not None
    token, link = accounts.create_share_link(
        db, session_id=row.id, user=user, expires_in_s=data.expires_in_s, note=data.note
    )
    audit(
        "share_link.create", session_id=row.id, share_link_id=link.id, expires_at=link.expires_at.isoformat()
    )
    return ShareLinkCreated(
        **ShareLinkPublic.model_validate(link).model_dump(),
        token=token,
        url=f"/?session={row.id}&share={token}",
    )


@router.get("/api/sessions/{session_id}/share-links", response_model=list[ShareLinkPublic], responses=ERRORS)
def list_share_links(row: SessionRowDep, db: DbDep, user: CurrentUser) -> Sequence[ShareLink]:
    return crud.list_share_links(db, row.id or 0)


@router.delete("/api/share-links/{link_id}", response_model=ShareLinkPublic, responses=ERRORS)
def revoke_share_link(
    link_id: IdPath, db: DbDep, principal: PrincipalDep, user: CurrentUser, audit: AuditDep
) -> ShareLink:
    """Revoke at once: REST and WebSocket access through it end (open streams within seconds)."""
    link = crud.get_share_link(db, link_id)
    session = crud.get_session(db, link.session_id) if link is not None else None
    if link is None or session is None or not principal.can_see_session(session):
        raise HTTPException(status_code=404, detail=f"share link {link_id} not found")
    link = crud.revoke_share_link(db, link)
    audit("share_link.revoke", session_id=link.session_id, share_link_id=link.id)
    return link
