"""All routers, collected in one place."""

from fastapi import APIRouter

from app.api.routes import health, recordings, sessions, subjects, ws

api_router = APIRouter()
for module in (health, subjects, sessions, recordings, ws):
    api_router.include_router(module.router)
