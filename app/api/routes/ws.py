"""``WS /ws/sessions/{id}``: live frames, particle clouds, status; control messages from the client.

Binary by default (layouts in docs/websocket.md and ``app.services.wire``), ``?format=json`` for JSON
text messages. Each viewer has its own bounded drop-oldest queue (``KNEE_VIEWER_QUEUE_LEN`` messages).
Client → server: ``{"type": "zero_pose"}`` (answered by ``{"type": "zero_pose", "ok": ...}``) and
``{"type": "ping"}`` (answered by ``{"type": "pong"}``). A share-link viewer may only ping.

Sign-in (``app.api.deps.authorize``): the session cookie, ``?token=<access_token>`` or ``?share=<token>``;
without one the handshake is refused (HTTP 403). Every ``RECHECK_S`` the login or share link is checked
again, so logout, revocation and expiry close an open stream (code 4401).

A viewer that stays behind (its queue keeps dropping and never empties) for more than
``KNEE_VIEWER_STALL_CLOSE_S`` is unsubscribed and closed with ``CLOSE_TOO_SLOW`` (4408): it should
reconnect, and then starts from the live stream instead of from whatever is still stuck in its network
buffers. The close frame goes out behind the data already buffered for it (``CLOSE_WAIT_S`` at most).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any, Literal

import orjson
from fastapi import APIRouter, Path, Query, WebSocket, WebSocketDisconnect
from sqlmodel import Session
from starlette.concurrency import run_in_threadpool

from app import crud
from app.api.deps import Principal, PrincipalDep
from app.models import MAX_ID
from app.services import wire
from app.services.hub import Hub, TextMessage, Viewer
from app.services.sessions import SessionError, SessionManager

router = APIRouter(tags=["websocket"])
log = logging.getLogger(__name__)
RECHECK_S = 5.0
CLOSE_TOO_SLOW = 4408
CLOSE_WAIT_S = 10.0


def _session_status(ws: WebSocket, session_id: int) -> dict[str, Any] | None:
    with Session(ws.app.state.engine) as db:
        row = crud.get_session(db, session_id)
        if row is None:
            return None
        return {
            "type": "status",
            "session_id": session_id,
            "status": row.status,
            "reason": row.failure_reason,
        }


async def _sender(ws: WebSocket, viewer: Viewer, binary: bool) -> None:
    while True:
        msg = await viewer.get()
        if isinstance(msg, TextMessage) and msg.body.get("type") == "status":
            body = {
                **msg.body,
                "viewer": {"dropped_messages": viewer.dropped, "dropped_frames": viewer.dropped_frames},
            }
            await ws.send_text(wire.json_text(body))
            continue
        data = msg.binary() if binary else None
        if data is not None:
            await ws.send_bytes(data)
        else:
            for text in msg.texts():
                await ws.send_text(text)


async def _control(
    manager: SessionManager, principal: Principal, session_id: int, text: str
) -> dict[str, Any]:
    try:
        msg = orjson.loads(text)
    except orjson.JSONDecodeError as err:
        return {"type": "error", "detail": f"control message is not JSON: {err}"}
    kind = msg.get("type") if isinstance(msg, dict) else None
    if kind == "ping":
        return {"type": "pong"}
    if kind == "zero_pose" and principal.share is not None:
        return {"type": "zero_pose", "ok": False, "detail": "a share link can only watch (no control)"}
    if kind == "zero_pose":
        try:
            bias = await asyncio.wait_for(asyncio.wrap_future(manager.zero_pose(session_id)), timeout=5.0)
        except (SessionError, TimeoutError) as err:
            return {"type": "zero_pose", "ok": False, "detail": str(err) or "timed out"}
        return {"type": "zero_pose", "ok": True, "zero_pose_bias_deg": bias}
    return {
        "type": "error",
        "detail": f"unknown control message type {kind!r}; expected 'zero_pose' or 'ping'",
    }


@router.websocket("/ws/sessions/{session_id}")
async def session_stream(
    ws: WebSocket,
    principal: PrincipalDep,
    session_id: int = Path(ge=1, le=MAX_ID),
    format: Literal["binary", "json"] = Query("binary"),
) -> None:
    hub: Hub = ws.app.state.hub
    manager: SessionManager = ws.app.state.manager
    await ws.accept()
    status = await run_in_threadpool(_session_status, ws, session_id)
    if status is None:
        await ws.send_text(wire.json_text({"type": "error", "detail": f"session {session_id} not found"}))
        await ws.close(code=4404)
        return
    viewer = hub.subscribe(session_id, maxlen=ws.app.state.settings.viewer_queue_len)
    sender = asyncio.create_task(_sender(ws, viewer, binary=format == "binary"))
    stall_s: float = ws.app.state.settings.viewer_stall_close_s
    loop = asyncio.get_running_loop()
    next_recheck = loop.time() + RECHECK_S
    too_slow = False
    try:
        await ws.send_text(wire.json_text({**status, "format": format}))
        while True:
            try:
                text = await asyncio.wait_for(ws.receive_text(), timeout=min(RECHECK_S, stall_s / 4))
            except TimeoutError:
                text = None
            if viewer.behind_s() > stall_s:
                too_slow = True
                break
            if loop.time() >= next_recheck:
                next_recheck = loop.time() + RECHECK_S
                if not await run_in_threadpool(principal.still_valid, ws.app.state.engine):
                    await ws.close(code=4401, reason="signed out, or the share link was revoked or expired")
                    break
            if text is not None:
                reply = await _control(manager, principal, session_id, text)
                viewer.put(TextMessage(reply))
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        hub.unsubscribe(session_id, viewer)
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            await sender
    if too_slow:
        log.info(
            "viewer of session %s closed: behind for %.0f s, %d messages dropped",
            session_id,
            viewer.behind_s(),
            viewer.dropped,
        )
        reason = f"viewer too slow: behind for more than {stall_s:g} s; reconnect to resync"
        with contextlib.suppress(TimeoutError, WebSocketDisconnect, RuntimeError):
            await asyncio.wait_for(ws.close(code=CLOSE_TOO_SLOW, reason=reason), timeout=CLOSE_WAIT_S)
