"""Subjects: pseudonymous codes, leg, notes."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import APIRouter, HTTPException, Query, status

from app import crud
from app.api.deps import AuditDep, CurrentUser, DbDep, SubjectRowDep
from app.models import ErrorBody, Subject, SubjectCreate, SubjectPublic, SubjectUpdate

router = APIRouter(prefix="/api/subjects", tags=["subjects"])
ERRORS: dict[int | str, dict[str, Any]] = {404: {"model": ErrorBody}, 409: {"model": ErrorBody}}


@router.post("", status_code=status.HTTP_201_CREATED, response_model=SubjectPublic, responses=ERRORS)
def create_subject(data: SubjectCreate, db: DbDep, user: CurrentUser) -> Subject:
    """A new subject, owned by the clinician creating it."""
    try:
        return crud.create_subject(db, data, owner_id=user.id)
    except crud.ConflictError as err:
        raise HTTPException(status_code=409, detail=str(err)) from err


@router.get("", response_model=list[SubjectPublic])
def list_subjects(
    db: DbDep,
    user: CurrentUser,
    offset: int = Query(0, ge=0, le=2**31 - 1),
    limit: int = Query(100, ge=1, le=1000),
) -> Sequence[Subject]:
    """A clinician's own subjects; an admin sees all."""
    return crud.list_subjects(db, owner_id=None if user.is_admin else user.id, offset=offset, limit=limit)


@router.get("/{subject_id}", response_model=SubjectPublic, responses=ERRORS)
def get_subject(subject: SubjectRowDep) -> Subject:
    return subject


@router.patch("/{subject_id}", response_model=SubjectPublic, responses=ERRORS)
def update_subject(subject: SubjectRowDep, data: SubjectUpdate, db: DbDep) -> Subject:
    try:
        return crud.update_subject(db, subject, data)
    except crud.ConflictError as err:
        raise HTTPException(status_code=409, detail=str(err)) from err


@router.delete("/{subject_id}", status_code=status.HTTP_204_NO_CONTENT, responses=ERRORS)
def delete_subject(
    subject: SubjectRowDep,
    db: DbDep,
    audit: AuditDep,
    confirm: bool = Query(False, description="Must be true: the delete cannot be undone."),
) -> None:
    """Delete a subject; its sessions are kept and lose their subject link. Needs ``?confirm=true``."""
    if not confirm:
        n = crud.count_subject_sessions(db, subject.id or 0)
        raise HTTPException(
            status_code=409,
            detail=f"deleting subject {subject.id} ({subject.code!r}) unlinks {n} session(s); "
            "repeat with ?confirm=true",
        )
    sid = subject.id
    crud.delete_subject(db, subject)
    audit("subject.delete", subject_id=sid)
