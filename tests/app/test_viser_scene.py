"""The 3-D leg view: pose geometry (property tests), the scene's life with its session, the /viser proxy."""

from __future__ import annotations

import socket
import time
from typing import Any

import anyio
import numpy as np
import pytest
import viser
import viser.transforms as vtf
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st
from starlette.websockets import WebSocketDisconnect

from app.services import wire
from app.services.viewer import CLOUD_M, LegScene, cloud_points, leg_pose, min_rotation, quat_to_matrix
from tests.app.conftest import plain_client

finite = st.floats(-1.0, 1.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.1)
quat = st.tuples(finite, finite, finite, finite).map(np.array).filter(lambda q: np.linalg.norm(q) > 0.1)


def _receive(ws: Any, timeout_s: float = 20.0) -> Any:
    """The next message of a TestClient WebSocket, or TimeoutError: its own ``receive()`` waits for
    ever, and a relay that never closes would hang the whole test run instead of failing this test."""

    async def within() -> Any:
        with anyio.fail_after(timeout_s):
            return await ws._send_rx.receive()

    return ws.portal.call(within)


def _receive_bytes(ws: Any, timeout_s: float = 20.0) -> bytes:
    """``ws.receive_bytes()`` within ``timeout_s``."""
    msg = _receive(ws, timeout_s)
    ws._raise_on_close(msg)
    data: bytes = msg["bytes"]
    return data


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _frame(q1: np.ndarray, q2: np.ndarray, j1: np.ndarray, j2: np.ndarray, angle: float) -> np.void:
    rec = np.zeros(1, dtype=wire.FRAME_DTYPE)[0]
    rec["q1"], rec["q2"], rec["j1"], rec["j2"], rec["angle_deg"] = q1, q2, _unit(j1), _unit(j2), angle
    return rec


@given(quat)
def test_quat_to_matrix_matches_viser(q: np.ndarray) -> None:
    np.testing.assert_allclose(quat_to_matrix(q), vtf.SO3(_unit(q)).as_matrix(), atol=1e-9)


@given(vec3, vec3)
def test_min_rotation_takes_a_onto_b(a: np.ndarray, b: np.ndarray) -> None:
    a, b = _unit(a), _unit(b)
    R = min_rotation(a, b)
    np.testing.assert_allclose(R @ a, b, atol=1e-6)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_min_rotation_of_opposite_vectors() -> None:
    a = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(min_rotation(a, -a) @ a, -a, atol=1e-12)


@settings(max_examples=200)
@given(quat, quat, vec3, vec3, st.floats(-60.0, 170.0), vec3)
def test_leg_pose_draws_the_measured_angle_about_the_knee_axis(
    q1: np.ndarray, q2: np.ndarray, j1: np.ndarray, j2: np.ndarray, angle: float, u1: np.ndarray
) -> None:
    pose = leg_pose(_frame(q1, q2, j1, j2, angle), u1)
    assert pose is not None
    R1 = quat_to_matrix(q1)
    R_thigh = vtf.SO3(pose.thigh_wxyz).as_matrix()
    R_knee = vtf.SO3(pose.shank_wxyz).as_matrix()
    axis = R1 @ _unit(j1)
    # The thigh frame's x is the knee axis in earth coordinates; its z (the thigh) is u1, made
    # orthogonal to j1, seen in the earth frame.
    np.testing.assert_allclose(R_thigh[:, 0], axis, atol=1e-6)
    u_perp = _unit(u1) - np.dot(_unit(u1), _unit(j1)) * _unit(j1)
    if np.linalg.norm(u_perp) > 1e-3:
        np.testing.assert_allclose(R_thigh[:, 2], R1 @ _unit(u_perp), atol=1e-5)
    # The shank turns away from the straight leg by the measured angle, about the knee axis.
    straight = -R_thigh[:, 2]
    shank = R_thigh @ R_knee @ np.array([0.0, 0.0, -1.0])
    signed = np.degrees(np.arctan2(np.dot(np.cross(straight, shank), axis), np.dot(straight, shank)))
    assert signed == pytest.approx(angle, abs=1e-6)
    # Sensor 1 shows its measured orientation; sensor 2 has its j2 on the drawn knee axis.
    np.testing.assert_allclose(R_thigh @ vtf.SO3(pose.imu1_wxyz).as_matrix(), R1, atol=1e-6)
    R_imu2 = R_thigh @ R_knee @ vtf.SO3(pose.imu2_wxyz).as_matrix()
    np.testing.assert_allclose(R_imu2 @ _unit(j2), axis, atol=1e-6)
    assert pose.angle_deg == angle


def test_leg_pose_is_none_before_the_first_angle() -> None:
    q, j = np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0])
    assert leg_pose(_frame(q, q, j, j, float("nan")), np.array([0.0, 0, 1])) is None


def test_cloud_points_draw_both_ends_of_every_particle_axis() -> None:
    parts = np.zeros(3, dtype=wire.PARTICLE_DTYPE)
    parts["j1"] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    parts["weight"] = [0.5, 0.3, 0.2]
    pts, colors = cloud_points(parts)
    assert pts.shape == (6, 3) and colors.shape == (6, 3) and colors.dtype == np.uint8
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), CLOUD_M, rtol=1e-6)
    np.testing.assert_allclose(pts[:3], -pts[3:])
    assert colors[0, 1] < colors[2, 1]  # the heaviest particle is drawn darkest


def test_offer_never_blocks_and_nobody_watching_costs_no_updates() -> None:
    scene = LegScene(0)
    try:
        rec = _frame(np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]), np.ones(3), np.ones(3), 30.0)
        t0 = time.perf_counter()
        for _ in range(10_000):
            scene.offer(frame=rec)
        assert time.perf_counter() - t0 < 0.5  # keeps only the newest; never waits for the scene
        time.sleep(0.3)
        assert scene.updates == 0  # no browser connected: the scene is not redrawn
    finally:
        scene.close()
    assert not _port_open(scene.port)


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _start(client: TestClient) -> int:
    r = client.post("/api/sessions?start=true", json={"exercise": "squats", "source": {"kind": "simulator"}})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_proxy_serves_the_viser_page_and_socket_then_stops_with_the_session(client: TestClient) -> None:
    sid = _start(client)
    app = client.app
    r = client.get(f"/viser/{sid}", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == f"/viser/{sid}/"
    r = client.get(f"/viser/{sid}/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "<title>Viser</title>" in r.text
    scene = app.state.scenes.get(sid)  # type: ignore[attr-defined]
    assert scene is not None and _port_open(scene.port)
    assert app.state.hub.viewer_count(sid) == 1  # type: ignore[attr-defined]  # its own bounded queue
    protocol = f"viser-v{viser.__version__}"
    with client.websocket_connect(
        f"/viser/{sid}", subprotocols=[protocol], headers=dict(client.headers)
    ) as ws:
        assert ws.accepted_subprotocol == protocol
        assert len(_receive_bytes(ws)) > 0  # the scene's first messages, relayed from the viser server
    # A client of another viser version is refused by the viser server; the relay passes its close on.
    with client.websocket_connect(
        f"/viser/{sid}", subprotocols=["viser-v0.0.1"], headers=dict(client.headers)
    ) as ws:
        msg = _receive(ws)
    assert msg["type"] == "websocket.close" and msg["code"] == 1002, msg
    assert "Version mismatch" in msg["reason"]
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    deadline = time.monotonic() + 10
    while _port_open(scene.port) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert app.state.scenes.get(sid) is None  # type: ignore[attr-defined]
    assert not _port_open(scene.port)
    assert app.state.hub.viewer_count(sid) == 0  # type: ignore[attr-defined]
    assert client.get(f"/viser/{sid}/").status_code == 404  # no 3-D view for a finished session


def test_no_scene_for_a_session_that_is_not_live(client: TestClient) -> None:
    r = client.post("/api/sessions", json={"exercise": "squats"})
    sid = r.json()["id"]
    assert client.get(f"/viser/{sid}/").status_code == 404
    with (
        pytest.raises(WebSocketDisconnect),
        client.websocket_connect(f"/viser/{sid}", headers=dict(client.headers)) as ws,
    ):
        _receive_bytes(ws)
    assert client.app.state.scenes.get(sid) is None  # type: ignore[attr-defined]


def test_the_3d_view_needs_a_login(client: TestClient, anon: TestClient) -> None:
    sid = _start(client)
    assert anon.get(f"/viser/{sid}/").status_code == 401


def test_the_3d_view_relay_ends_when_its_share_link_is_revoked(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Access is re-checked while the relay runs, as on the session stream (close code 4401)."""
    from app.api.routes import viser_proxy

    monkeypatch.setattr(viser_proxy, "RECHECK_S", 0.2)
    sid = _start(client)
    link = client.post(f"/api/sessions/{sid}/share-links", json={"expires_in_s": 600}).json()
    viewer = plain_client(client)  # no credentials: only the share token
    protocol = f"viser-v{viser.__version__}"
    with viewer.websocket_connect(f"/viser/{sid}?share={link['token']}", subprotocols=[protocol]) as ws:
        assert len(_receive_bytes(ws)) > 0
        assert client.delete(f"/api/share-links/{link['id']}").status_code == 200
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            msg = _receive(ws, max(0.1, deadline - time.monotonic()))
            if msg["type"] == "websocket.close":
                break
        assert msg["type"] == "websocket.close" and msg["code"] == 4401, msg
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
