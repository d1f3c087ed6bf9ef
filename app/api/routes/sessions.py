"""Sessions: create, list, inspect, start/stop, zero pose, export, delete."""

from __future__ import annotations

import concurrent.futures
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, status
from fastapi.responses import StreamingResponse

from app import crud
from app.api.deps import AuditDep, CurrentUser, DbDep, EngineDep, ManagerDep, SessionRowDep, SettingsDep
from app.models import (
    MAX_ID,
    ErrorBody,
    KneeSession,
    SessionCreate,
    SessionEventPublic,
    SessionPublic,
    SessionStatus,
    User,
    ZeroPoseResult,
)
from app.services import export
from app.services.host import build_params
from app.services.sessions import SessionError, SessionManager

router = APIRouter(prefix="/api/sessions", tags=["sessions"])
ERRORS: dict[int | str, dict[str, Any]] = {
    404: {"model": ErrorBody, "description": "No such session"},
    409: {"model": ErrorBody, "description": "Not possible in the session's current state"},
    422: {"model": ErrorBody, "description": "Invalid input"},
}


def to_public(row: KneeSession, manager: SessionManager) -> SessionPublic:
    out = SessionPublic.model_validate(row)
    if row.id is not None:
        out.live = manager.live_info(row.id)
    return out


def create_row(
    db: DbDep,
    data: SessionCreate,
    *,
    user: User,
    source: dict[str, Any] | None = None,
    has_mag: bool = False,
) -> KneeSession:
    """Validate a session request (subject exists and is the user's, pipeline params) and store it as
    'created', owned by the subject's clinician (or by the user when there is no subject)."""
    owner_id = user.id
    if data.subject_id is not None:
        subject = crud.get_subject(db, data.subject_id)
        if subject is None or not (user.is_admin or subject.owner_id == user.id):
            raise HTTPException(status_code=422, detail=f"subject_id {data.subject_id} does not exist")
        owner_id = subject.owner_id if subject.owner_id is not None else user.id
    try:
        build_params(data.params)
    except ValueError as err:
        raise HTTPException(status_code=422, detail=str(err)) from err
    src = source if source is not None else data.source.model_dump()
    row = KneeSession(
        subject_id=data.subject_id,
        owner_id=owner_id,
        exercise=data.exercise,
        placement=data.placement,
        notes=data.notes,
        source_kind=str(src["kind"]),
        source=src,
        params=data.params,
        seed=data.seed,
        has_mag=has_mag,
    )
    return crud.create_session(db, row)


def start_row(row: KneeSession, manager: SessionManager) -> None:
    if row.status != SessionStatus.created.value or manager.is_live(row.id or 0):
        raise HTTPException(
            status_code=409, detail=f"session {row.id} is {row.status}; only a 'created' session can start"
        )
    try:
        manager.start(row)
    except SessionError as err:
        raise HTTPException(status_code=409, detail=str(err)) from err
    except ValueError as err:
        raise HTTPException(status_code=422, detail=str(err)) from err


@router.post("", status_code=status.HTTP_201_CREATED, response_model=SessionPublic, responses=ERRORS)
def create_session(
    data: SessionCreate,
    db: DbDep,
    manager: ManagerDep,
    user: CurrentUser,
    start: bool = Query(False, description="Start the worker at once."),
) -> SessionPublic:
    """Create a session, e.g. ``{"exercise": "squats", "source": {"kind": "simulator"}}``."""
    row = create_row(db, data, user=user)
    if start:
        start_row(row, manager)
        db.refresh(row)
    return to_public(row, manager)


@router.get("", response_model=list[SessionPublic])
def list_sessions(
    db: DbDep,
    manager: ManagerDep,
    user: CurrentUser,
    status_: Annotated[SessionStatus | None, Query(alias="status")] = None,
    subject_id: int | None = Query(None, ge=1, le=MAX_ID),
    offset: int = Query(0, ge=0, le=MAX_ID),
    limit: int = Query(100, ge=1, le=1000),
) -> list[SessionPublic]:
    """Newest first; a clinician sees their own sessions only, an admin all."""
    rows = crud.list_sessions(
        db,
        status=status_.value if status_ else None,
        subject_id=subject_id,
        owner_id=None if user.is_admin else user.id,
        offset=offset,
        limit=limit,
    )
    return [to_public(r, manager) for r in rows]


@router.get("/{session_id}", response_model=SessionPublic, responses=ERRORS)
def get_session(row: SessionRowDep, manager: ManagerDep) -> SessionPublic:
    """Status, summary (zero_pose_bias_deg, rom_min_deg, rom_max_deg, reps, j1, j2, ...) and live values."""
    return to_public(row, manager)


@router.post("/{session_id}/start", response_model=SessionPublic, responses=ERRORS)
def start_session(row: SessionRowDep, db: DbDep, manager: ManagerDep) -> SessionPublic:
    start_row(row, manager)
    db.refresh(row)
    return to_public(row, manager)


@router.post("/{session_id}/stop", response_model=SessionPublic, responses=ERRORS)
def stop_session(row: SessionRowDep, db: DbDep, manager: ManagerDep) -> SessionPublic:
    """Stop the worker; returns once the summary (ROM, bias, axes) is written."""
    try:
        manager.stop(row.id or 0)
    except SessionError as err:
        raise HTTPException(status_code=409, detail=str(err)) from err
    db.refresh(row)
    return to_public(row, manager)


@router.post("/{session_id}/zero-pose", response_model=ZeroPoseResult, responses=ERRORS)
def zero_pose(row: SessionRowDep, manager: ManagerDep) -> ZeroPoseResult:
    """Take the current (last still window's) pose as 0° flexion."""
    try:
        bias = manager.zero_pose(row.id or 0).result(timeout=5.0)
    except SessionError as err:
        raise HTTPException(status_code=409, detail=str(err)) from err
    except concurrent.futures.TimeoutError as err:
        raise HTTPException(status_code=409, detail="the worker did not answer within 5 s") from err
    return ZeroPoseResult(zero_pose_bias_deg=bias)


@router.get("/{session_id}/events", response_model=list[SessionEventPublic], responses=ERRORS)
def list_events(row: SessionRowDep, db: DbDep) -> list[SessionEventPublic]:
    return [SessionEventPublic.model_validate(e) for e in crud.list_events(db, row.id or 0)]


@router.get(
    "/{session_id}/export.csv",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/csv": {}}}, **ERRORS},
)
def export_csv(row: SessionRowDep, engine: EngineDep, audit: AuditDep) -> StreamingResponse:
    """The raw samples in the recording CSV format plus ``angle_deg`` and ``axis_spread_deg``, streamed."""
    audit("export.csv", session_id=row.id, n_samples=row.n_samples, subject_id=row.subject_id)
    return StreamingResponse(
        export.iter_csv(engine, row.id or 0, has_mag=row.has_mag),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="session-{row.id}.csv"'},
    )


@router.get(
    "/{session_id}/export.json",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/json": {}}}, **ERRORS},
)
def export_json(row: SessionRowDep, engine: EngineDep, audit: AuditDep) -> StreamingResponse:
    """Session row, events and the angle series ``[t, angle_deg, axis_spread_deg]``, streamed."""
    audit("export.json", session_id=row.id, n_samples=row.n_samples, subject_id=row.subject_id)
    return StreamingResponse(
        export.iter_json(engine, row.id or 0),
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="session-{row.id}.json"'},
    )


@router.delete("/{session_id}", status_code=status.HTTP_204_NO_CONTENT, responses=ERRORS)
def delete_session(
    row: SessionRowDep,
    db: DbDep,
    manager: ManagerDep,
    settings: SettingsDep,
    audit: AuditDep,
    confirm: bool = Query(False, description="Must be true: samples, angles and events are deleted."),
) -> None:
    """Delete a session with all its data. Refused while running; needs ``?confirm=true``."""
    sid = row.id or 0
    if manager.is_live(sid):
        raise HTTPException(status_code=409, detail=f"session {sid} is running; stop it first")
    if not confirm:
        n = crud.count_chunks(db, sid)
        raise HTTPException(
            status_code=409,
            detail=f"deleting session {sid} removes {row.n_samples} samples in {n} chunks and its events; "
            "repeat with ?confirm=true",
        )
    crud.delete_session(db, sid)
    audit("session.delete", session_id=sid, n_samples=row.n_samples, subject_id=row.subject_id)
    path = row.source.get("path") if row.source_kind == "replay" else None
    if path:
        p = Path(path).resolve()
        if p.is_file() and settings.upload_dir.resolve() in p.parents:
            p.unlink()
