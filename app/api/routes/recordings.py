"""Uploads: a recording CSV becomes a new session, processed offline (progress on its WebSocket)."""

from __future__ import annotations

import shutil
import uuid
from typing import Annotated

from fastapi import APIRouter, File, Form, HTTPException, Query, UploadFile, status
from fastapi.responses import JSONResponse

from app.api.deps import DbDep, ManagerDep, SettingsDep
from app.api.routes.sessions import ERRORS, create_row, start_row, to_public
from app.models import Exercise, SessionCreate, SessionPublic
from pipeline.recording import RecordingError, read_csv

router = APIRouter(prefix="/api/recordings", tags=["recordings"])
MAX_UPLOAD_BYTES = 512 * 1024 * 1024


@router.post("", status_code=status.HTTP_201_CREATED, response_model=SessionPublic, responses=ERRORS)
def upload_recording(
    file: Annotated[UploadFile, File(description="A recording CSV (pipeline.recording contract).")],
    db: DbDep,
    manager: ManagerDep,
    settings: SettingsDep,
    exercise: Annotated[Exercise, Form()] = "free",
    subject_id: Annotated[int | None, Form()] = None,
    placement: Annotated[str, Form(max_length=200)] = "",
    notes: Annotated[str, Form(max_length=4000)] = "",
    realtime: Annotated[
        bool, Form(description="Replay at the recording's pace instead of flat out.")
    ] = False,
    start: bool = Query(True, description="Start processing at once."),
) -> SessionPublic | JSONResponse:
    """Validate the CSV first: a bad file is a 422 naming row, column and value, and nothing is stored."""
    settings.upload_dir.mkdir(parents=True, exist_ok=True)
    path = settings.upload_dir / f"{uuid.uuid4().hex}.csv"
    try:
        with path.open("wb") as out:
            shutil.copyfileobj(file.file, out, length=1 << 20)
        if path.stat().st_size > MAX_UPLOAD_BYTES:
            raise HTTPException(status_code=413, detail=f"upload larger than {MAX_UPLOAD_BYTES} bytes")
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
        source = {"kind": "replay", "path": str(path), "realtime": realtime, "filename": file.filename}
        row = create_row(db, data, source=source, has_mag=rec.has_mag)
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    if start:
        start_row(row, manager)
        db.refresh(row)
    return to_public(row, manager)
