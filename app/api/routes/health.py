"""Liveness/readiness probe."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from sqlalchemy import text

from app.api.deps import DbDep, ManagerDep

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="Liveness and readiness")
def healthz(db: DbDep, manager: ManagerDep) -> dict[str, Any]:
    """200 when the database answers; also reports the live sessions and pipeline hosts."""
    db.exec(text("SELECT 1"))  # type: ignore[call-overload]
    return {
        "status": "ok",
        "live_sessions": len(manager.live_ids()),
        "hosts": [{"name": h.name, "alive": h.alive(), "sessions": len(h.sessions)} for h in manager.hosts],
    }
