"""``WS /ws/sessions/{id}``: live frames, particle clouds, status; control messages from the client.

Binary by default (layouts in docs/websocket.md and ``app.services.wire``), ``?format=json`` for JSON
text messages. Each viewer has its own bounded drop-oldest queue (``KNEE_VIEWER_QUEUE_LEN`` messages).
Client → server: ``{"type": "zero_pose"}`` (answered by ``{"type": "zero_pose", "ok": ...}``) and
``{"type": "ping"}`` (answered by ``{"type": "pong"}``).
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any, Literal

import orjson
from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect
from sqlmodel import Session
from starlette.concurrency import run_in_threadpool

from app import crud
from app.services import wire
from app.services.hub import Hub, TextMessage, Viewer
from app.services.sessions import SessionError, SessionManager

router = APIRouter(tags=["websocket"])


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


async def _control(ws: WebSocket, manager: SessionManager, session_id: int, text: str) -> dict[str, Any]:
    try:
        msg = orjson.loads(text)
    except orjson.JSONDecodeError as err:
        return {"type": "error", "detail": f"control message is not JSON: {err}"}
    kind = msg.get("type") if isinstance(msg, dict) else None
    if kind == "ping":
        return {"type": "pong"}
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
    ws: WebSocket, session_id: int, format: Literal["binary", "json"] = Query("binary")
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
    try:
        await ws.send_text(wire.json_text({**status, "format": format}))
        while True:
            text = await ws.receive_text()
            reply = await _control(ws, manager, session_id, text)
            viewer.put(TextMessage(reply))
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        hub.unsubscribe(session_id, viewer)
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            await sender
