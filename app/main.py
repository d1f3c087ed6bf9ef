"""The ASGI app: ``app.main:app``, built by ``create_app()``.

Start-up (lifespan): apply the Alembic migrations, mark sessions a dead server left 'running' as failed,
start the pipeline hosts and, with ``KNEE_DEFAULT_SOURCE=simulator``, one demo simulated session so a
newcomer sees a live knee at once. Shutdown stops every live session (summaries written) and the hosts.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.engine import Engine
from sqlmodel import Session
from starlette.concurrency import run_in_threadpool

from app import crud
from app.api.main import PROTECTED, api_router
from app.api.routes import viser_proxy
from app.core.config import Settings, get_settings
from app.core.db import make_engine
from app.core.migrations import upgrade_to_head
from app.core.security import LoginLimiter
from app.models import KneeSession, SimulatorSourceSpec
from app.services import accounts
from app.services.hub import Hub
from app.services.sessions import SessionManager
from app.services.viewer import SceneManager

log = logging.getLogger("app")


def _start_demo(manager: SessionManager, engine: Engine, exercise: str) -> int:
    with Session(engine) as db:
        admin = crud.first_admin(db)
        row = crud.create_session(
            db,
            KneeSession(
                owner_id=admin.id if admin else None,
                exercise=exercise,
                notes="demo session created at start-up (KNEE_DEFAULT_SOURCE=simulator)",
                source_kind="simulator",
                source=SimulatorSourceSpec().model_dump(),
            ),
        )
    manager.start(row, wait=False)
    assert row.id is not None
    return row.id


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: Settings = app.state.settings
    if settings.migrate_on_start:
        await run_in_threadpool(upgrade_to_head, settings.database_url)
    engine = make_engine(settings.database_url)
    with Session(engine) as db:
        n = crud.interrupt_running_sessions(db, "the server stopped while the session was running")
    if n:
        log.warning("marked %d session(s) interrupted (the server had stopped while they ran)", n)
    _announce_login(settings, await run_in_threadpool(accounts.ensure_first_admin, engine, settings))
    hub = Hub()
    manager = SessionManager(
        engine=engine, hub=hub, loop=asyncio.get_running_loop(), worker_processes=settings.worker_processes
    )
    app.state.engine, app.state.hub, app.state.manager = engine, hub, manager
    app.state.scenes = SceneManager(hub, is_live=manager.is_live, queue_len=settings.viewer_queue_len)
    try:
        if settings.default_source == "simulator":
            sid = await run_in_threadpool(_start_demo, manager, engine, settings.demo_exercise)
            log.info(
                "demo session %d started: ws://%s:%d/ws/sessions/%d", sid, settings.host, settings.port, sid
            )
        yield
    finally:
        await app.state.scenes.close()
        await run_in_threadpool(manager.shutdown)
        engine.dispose()


def _announce_login(settings: Settings, boot: accounts.Bootstrap) -> None:
    """Tell whoever started the server how to log in (``make run`` shows this); a generated password is
    printed this once and never again (only its hash is stored)."""
    url = f"http://{settings.host}:{settings.port}/login.html"
    lines = [f"KneeTrack: log in at {url} as {boot.username!r}"]
    if boot.generated_password:
        lines.append(
            f"  first start: created admin {boot.username!r} with password {boot.generated_password}"
        )
        lines.append(
            "  (shown only now; set KNEE_ADMIN_USER/KNEE_ADMIN_PASSWORD before the first start to choose)"
        )
    elif boot.created:
        lines.append("  first start: created that admin with the password from KNEE_ADMIN_PASSWORD")
    print("\n".join(lines), flush=True)


async def _validation_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = exc.errors()
    parts = []
    for e in errors:
        loc = ".".join(str(x) for x in e.get("loc", ()) if x != "body") or "request"
        parts.append(f"{loc}: {e.get('msg', 'invalid')}")
    body = {"detail": "; ".join(parts) or "invalid request", "errors": _jsonable_errors(errors)}
    return JSONResponse(status_code=422, content=body)


def _jsonable_errors(errors: object) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for e in errors if isinstance(errors, list | tuple) else []:
        out.append(
            {"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
        )
    return out


async def _http_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, HTTPException)
    return JSONResponse(status_code=exc.status_code, content={"detail": exc.detail}, headers=exc.headers)


async def _unexpected(_request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error", exc_info=exc)
    return JSONResponse(status_code=500, content={"detail": f"internal error: {type(exc).__name__}"})


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(
        title="KneeTrack",
        summary="Knee flexion angles from two IMUs: live sessions, recordings, exports.",
        version="0.1.0",
        lifespan=lifespan,
        max_body_size=settings.max_body_bytes,
    )
    app.state.settings = settings
    app.state.login_limiter = LoginLimiter(
        window_s=settings.login_window_s,
        limits={"ip": settings.login_max_failures_ip, "user": settings.login_max_failures_user},
    )
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(HTTPException, _http_error)
    app.add_exception_handler(Exception, _unexpected)
    app.include_router(api_router)
    app.include_router(viser_proxy.router, dependencies=PROTECTED)  # same access rules as the API
    index = settings.frontend_dir / "index.html"
    session_page = settings.frontend_dir / "session.html"
    if session_page.is_file():

        async def _session_page(session_id: int) -> FileResponse:
            return FileResponse(session_page, media_type="text/html")

        app.add_api_route("/sessions/{session_id}", _session_page, include_in_schema=False)
    if index.is_file():
        app.mount("/", StaticFiles(directory=settings.frontend_dir, html=True), name="frontend")
    else:
        app.add_api_route("/", _fallback_page, include_in_schema=False, response_class=HTMLResponse)
    return app


_FALLBACK = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>KneeTrack live</title>
<style>body{font-family:system-ui,sans-serif;margin:2rem}#angle{font-size:6rem;font-variant-numeric:tabular-nums}
small{color:#666}</style></head>
<body><h1>KneeTrack</h1><p>Session <span id="sid">…</span> <small id="status"></small></p>
<div><span id="angle">–</span>°</div><p>ROM <span id="rom">–</span> · reps <span id="reps">–</span></p>
<p><button id="zero">Zero pose</button> <small>API docs: <a href="/docs">/docs</a></small></p>
<script>
const $ = (id) => document.getElementById(id);
const fmt = (x) => (x === null || x === undefined) ? "–" : x.toFixed(1);
async function main() {
  const q = new URLSearchParams(location.search).get("session");
  let sid = q;
  if (!sid) {
    const running = await (await fetch("/api/sessions?status=running&limit=1")).json();
    if (!running.length) { $("status").textContent = "no running session"; return; }
    sid = running[0].id;
  }
  $("sid").textContent = sid;
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/sessions/${sid}?format=json`);
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "angle") {
      $("angle").textContent = fmt(m.angle_deg);
      $("rom").textContent = `${fmt(m.rom_min_deg)} … ${fmt(m.rom_max_deg)}°`;
      $("reps").textContent = m.reps;
    } else if (m.type === "status") { $("status").textContent = m.status; }
  };
  ws.onclose = () => { $("status").textContent = "disconnected"; };
  $("zero").onclick = () => ws.send(JSON.stringify({type: "zero_pose"}));
}
main();
</script></body></html>
"""


async def _fallback_page() -> HTMLResponse:
    return HTMLResponse(_FALLBACK)


app = create_app()
