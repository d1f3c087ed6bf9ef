"""``/viser/{session_id}/``: the session's 3-D leg view, proxied same-origin to its viser server.

The viser server of a session listens on 127.0.0.1 only (``app.services.viewer``); this route serves its
page and relays its WebSocket, so the dashboard needs one port and the same access rules as the rest.
viser's client derives its WebSocket URL from the page URL without the trailing slash
(``ws://HOST/viser/{id}``) and offers the subprotocol ``viser-v<version>``; the relay offers the
browser's subprotocols upstream and accepts the browser with the one the viser server chose.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

import httpx
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response
from websockets.asyncio.client import ClientConnection, connect

from app.api.deps import Principal, PrincipalDep
from app.api.routes.ws import RECHECK_S
from app.services.viewer import LegScene, SceneManager

router = APIRouter(tags=["3-D view"], include_in_schema=False)
_PASS_HEADERS = ("content-type", "content-encoding")


def _scenes(app: Any) -> SceneManager:
    scenes: SceneManager = app.state.scenes
    return scenes


async def _scene_or_404(app: Any, session_id: int) -> LegScene:
    scene = await _scenes(app).ensure(session_id)
    if scene is None:
        raise HTTPException(
            status_code=404,
            detail=f"session {session_id} is not running: the 3-D view exists only while live",
        )
    return scene


@router.get("/viser/{session_id}")
async def viser_page_redirect(session_id: int) -> RedirectResponse:
    return RedirectResponse(f"/viser/{session_id}/", status_code=307)


@router.get("/viser/{session_id}/{path:path}")
async def viser_page(request: Request, session_id: int, path: str) -> Response:
    scene = await _scene_or_404(request.app, session_id)
    headers = {"accept-encoding": request.headers.get("accept-encoding", "identity")}
    async with (
        httpx.AsyncClient(timeout=10.0) as client,
        client.stream("GET", f"http://127.0.0.1:{scene.port}/{path}", headers=headers) as upstream,
    ):
        body = b"".join([chunk async for chunk in upstream.aiter_raw()])  # still gzip-encoded
    out = {k: v for k, v in upstream.headers.items() if k.lower() in _PASS_HEADERS}
    out["cache-control"] = "no-store"
    return Response(content=body, status_code=upstream.status_code, headers=out)


async def _to_upstream(ws: WebSocket, upstream: ClientConnection) -> None:
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return
        if msg.get("bytes") is not None:
            await upstream.send(msg["bytes"])
        elif msg.get("text") is not None:
            await upstream.send(msg["text"])


async def _to_browser(ws: WebSocket, upstream: ClientConnection) -> None:
    async for data in upstream:
        if isinstance(data, bytes):
            await ws.send_bytes(data)
        else:
            await ws.send_text(data)


async def _recheck(ws: WebSocket, principal: Principal) -> None:
    """Return (ending the relay) once the login is gone or the share link was revoked or expired,
    as the session stream does: the access checked at the handshake must keep holding."""
    while True:
        await asyncio.sleep(RECHECK_S)
        if not await run_in_threadpool(principal.still_valid, ws.app.state.engine):
            with contextlib.suppress(RuntimeError, WebSocketDisconnect):
                await ws.close(code=4401, reason="signed out, or the share link was revoked or expired")
            return


@router.websocket("/viser/{session_id}")
@router.websocket("/viser/{session_id}/")
async def viser_socket(ws: WebSocket, session_id: int, principal: PrincipalDep) -> None:
    scene = await _scenes(ws.app).ensure(session_id)
    if scene is None:
        await ws.close(code=4404, reason=f"session {session_id} is not running")
        return
    offered = list(ws.scope.get("subprotocols") or [])
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{scene.port}",
            subprotocols=[websockets.Subprotocol(p) for p in offered] or None,
            max_size=None,
            compression=None,
            open_timeout=10,
        )
    except (OSError, websockets.InvalidHandshake, TimeoutError):
        await ws.close(code=1011, reason="the 3-D view server is not reachable")
        return
    await ws.accept(subprotocol=upstream.subprotocol)
    tasks = [
        asyncio.create_task(_to_upstream(ws, upstream)),
        asyncio.create_task(_to_browser(ws, upstream)),
        asyncio.create_task(_recheck(ws, principal)),
    ]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(
                asyncio.CancelledError, WebSocketDisconnect, RuntimeError, websockets.ConnectionClosed
            ):
                await task
        code, reason = upstream.close_code or 1000, upstream.close_reason or ""
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):  # the browser may be gone already
            await ws.close(code=code if code in (1000, 1001, 1002, 1011) else 1000, reason=reason[:120])
