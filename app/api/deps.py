"""FastAPI dependencies, as ``Annotated`` aliases."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy.engine import Engine
from sqlmodel import Session

from app import crud
from app.core.config import Settings
from app.core.db import session_scope
from app.models import KneeSession, Subject
from app.services.hub import Hub
from app.services.sessions import SessionManager


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_engine(request: Request) -> Engine:
    engine: Engine = request.app.state.engine
    return engine


def get_db(request: Request) -> Iterator[Session]:
    yield from session_scope(request.app.state.engine)


def get_manager(request: Request) -> SessionManager:
    manager: SessionManager = request.app.state.manager
    return manager


def get_hub(request: Request) -> Hub:
    hub: Hub = request.app.state.hub
    return hub


SettingsDep = Annotated[Settings, Depends(get_settings)]
EngineDep = Annotated[Engine, Depends(get_engine)]
DbDep = Annotated[Session, Depends(get_db)]
ManagerDep = Annotated[SessionManager, Depends(get_manager)]
HubDep = Annotated[Hub, Depends(get_hub)]


def get_session_row(session_id: int, db: DbDep) -> KneeSession:
    row = crud.get_session(db, session_id)
    if row is None:
        raise HTTPException(status_code=404, detail=f"session {session_id} not found")
    return row


def get_subject_row(subject_id: int, db: DbDep) -> Subject:
    row = crud.get_subject(db, subject_id)
    if row is None:
        raise HTTPException(status_code=404, detail=f"subject {subject_id} not found")
    return row


SessionRowDep = Annotated[KneeSession, Depends(get_session_row)]
SubjectRowDep = Annotated[Subject, Depends(get_subject_row)]
