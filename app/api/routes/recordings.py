"""Uploads: a recording CSV becomes a new session, processed offline (progress on its WebSocket)."""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import IO, Annotated

from fastapi import APIRouter, File, Form, HTTPException, Query, UploadFile, status
from fastapi.responses import JSONResponse

from app.api.deps import CurrentUser, DbDep, ManagerDep, SettingsDep
from app.api.routes.sessions import ERRORS, create_row, start_row, to_public
from app.models import MAX_ID, Exercise, SessionCreate, SessionPublic
from pipeline.recording import RecordingError, read_csv

router = APIRouter(prefix="/api/recordings", tags=["recordings"])
UPLOAD_BODY_CAP = 1 << 30
"""Hard cap on the multipart body; the configured ``KNEE_MAX_UPLOAD_BYTES`` (smaller) is checked as it
streams to disk."""


def _copy_limited(src: IO[bytes], dst: IO[bytes], limit: int) -> int:
    """Copy at most ``limit`` bytes; raise 413 as soon as the source has more."""
    n = 0
    while chunk := src.read(1 << 20):
        n += len(chunk)
        if n > limit:
            raise HTTPException(
                status_code=413, detail=f"upload larger than {limit} bytes (KNEE_MAX_UPLOAD_BYTES)"
            )
        dst.write(chunk)
    return n


def _count_rows(path: Path, limit: int) -> None:
    """413 when the file has more than ``limit`` data rows (lines after the header)."""
    rows = -1
    with path.open("rb") as f:
        while block := f.read(1 << 20):
            rows += block.count(b"\n")
            if rows > limit:
                raise HTTPException(
                    status_code=413,
                    detail=f"row {limit + 2}: more than {limit} data rows (KNEE_MAX_UPLOAD_ROWS)",
                )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=SessionPublic,
    responses={413: {"description": "Upload too large (bytes or rows)"}, **ERRORS},
    max_body_size=UPLOAD_BODY_CAP,
)
def upload_recording(
    file: Annotated[UploadFile, File(description="A recording CSV (pipeline.recording contract).")],
    db: DbDep,
    manager: ManagerDep,
    settings: SettingsDep,
    user: CurrentUser,
    exercise: Annotated[Exercise, Form()] = "free",
    subject_id: Annotated[int | None, Form(ge=1, le=MAX_ID)] = None,
    placement: Annotated[str, Form(max_length=200)] = "",
    notes: Annotated[str, Form(max_length=4000)] = "",
    realtime: Annotated[
        bool, Form(description="Replay at the recording's pace instead of flat out.")
    ] = False,
    start: bool = Query(True, description="Start processing at once."),
) -> SessionPublic | JSONResponse:
    """Validate the CSV first: a bad file is a 4xx naming row, column and value, and nothing is stored
    (no session row, no file). Limits: ``KNEE_MAX_UPLOAD_BYTES``, ``KNEE_MAX_UPLOAD_ROWS`` (413)."""
    settings.upload_dir.mkdir(parents=True, exist_ok=True)
    path = settings.upload_dir / f"{uuid.uuid4().hex}.csv"
    try:
        with path.open("wb") as out:
            _copy_limited(file.file, out, settings.max_upload_bytes)
        _count_rows(path, settings.max_upload_rows)
        try:
            rec = read_csv(path)
        except UnicodeDecodeError as err:
            raise HTTPException(status_code=422, detail=f"not a UTF-8 text file: {err}") from err
        except RecordingError as err:
            path.unlink(missing_ok=True)
            return JSONResponse(
                status_code=422,
                content={"detail": str(err), "row": err.row, "column": err.column, "value": err.value},
            )
        data = SessionCreate(exercise=exercise, subject_id=subject_id, placement=placement, notes=notes)
        source = {
            "kind": "replay",
            "path": str(path),
            "realtime": realtime,
            "filename": (file.filename or "")[:200],
        }
        row = create_row(db, data, user=user, source=source, has_mag=rec.has_mag)
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    if start:
        start_row(row, manager)
        db.refresh(row)
    return to_public(row, manager)
