"""All routers, collected in one place; every one but health and login is behind ``deps.authorize``."""

from fastapi import APIRouter, Depends

from app.api.deps import authorize
from app.api.routes import auth, health, recordings, sessions, share_links, subjects, ws

PROTECTED = [Depends(authorize)]
"""The router-level dependency that guards a router (also for routers included elsewhere)."""

api_router = APIRouter()
api_router.include_router(health.router)
api_router.include_router(auth.router)
for router in (
    auth.admin_router,
    subjects.router,
    sessions.router,
    share_links.router,
    recordings.router,
    ws.router,
):
    api_router.include_router(router, dependencies=PROTECTED)
