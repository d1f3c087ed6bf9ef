"""Accounts and access control: login, cookies, CSRF, rate limit, first admin, every door, ownership."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text
from starlette.websockets import WebSocketDisconnect

from app.core.config import Settings
from app.main import create_app
from tests.app.conftest import ADMIN_PASSWORD, ADMIN_USER, add_user, login, make_settings, plain_client

OPEN = {("/healthz", "get"), ("/api/auth/login", "post")}


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "1", path)


def test_every_rest_route_but_health_and_login_needs_a_login(anon: TestClient) -> None:
    paths = anon.get("/openapi.json").json()["paths"]
    checked = 0
    for path, ops in paths.items():
        for method in ops:
            if (path, method) in OPEN:
                continue
            r = anon.request(method.upper(), _concrete(path), json={})
            assert r.status_code == 401, (method, path, r.status_code, r.text)
            assert r.headers["www-authenticate"] == "Bearer"
            checked += 1
    assert checked >= 20
    assert anon.get("/healthz").status_code == 200
    r = anon.get("/api/sessions", headers={"Authorization": "Bearer not-a-token"})
    assert r.status_code == 401
    assert anon.get("/api/sessions", headers={"Authorization": "Basic YTpi"}).status_code == 401


def test_websocket_refused_without_login(anon: TestClient) -> None:
    with pytest.raises(WebSocketDisconnect) as err, anon.websocket_connect("/ws/sessions/1"):
        pass
    assert err.value.code == 1008
    with pytest.raises(WebSocketDisconnect), anon.websocket_connect("/ws/sessions/1?token=wrong"):
        pass


def test_login_cookie_flags_bearer_and_logout(anon: TestClient, settings: Settings) -> None:
    assert anon.post("/api/auth/login", json={"username": ADMIN_USER, "password": "nope"}).status_code == 401
    assert anon.post("/api/auth/login", json={"username": "ghost", "password": "nope"}).status_code == 401
    r = anon.post("/api/auth/login", json={"username": ADMIN_USER, "password": ADMIN_PASSWORD})
    assert r.status_code == 200
    body = r.json()
    assert body["token_type"] == "bearer" and body["user"]["is_admin"] is True
    cookies = {c.split("=", 1)[0]: c for c in r.headers.get_list("set-cookie")}
    session_cookie = cookies["knee_session"].lower()
    assert (
        "httponly" in session_cookie
        and "samesite=strict" in session_cookie
        and "secure" not in session_cookie
    )
    assert (
        "httponly" not in cookies["knee_csrf"].lower() and "samesite=strict" in cookies["knee_csrf"].lower()
    )
    assert body["access_token"] in cookies["knee_session"]
    anon.cookies.clear()
    bearer = {"Authorization": f"Bearer {body['access_token']}"}
    assert anon.get("/api/auth/me", headers=bearer).json()["username"] == ADMIN_USER
    assert anon.post("/api/auth/logout", headers=bearer).status_code == 204
    assert anon.get("/api/auth/me", headers=bearer).status_code == 401


def test_cookie_is_secure_behind_tls(settings: Settings) -> None:
    with TestClient(create_app(settings), base_url="https://kneetrack.example") as c:
        r = c.post("/api/auth/login", json={"username": ADMIN_USER, "password": ADMIN_PASSWORD})
        assert all("secure" in h.lower() for h in r.headers.get_list("set-cookie"))


def test_cookie_session_needs_csrf_header_for_changes(anon: TestClient) -> None:
    r = anon.post("/api/auth/login", json={"username": ADMIN_USER, "password": ADMIN_PASSWORD})
    csrf = r.json()["csrf_token"]
    assert anon.cookies.get("knee_csrf") == csrf
    assert anon.get("/api/subjects").status_code == 200  # reads need no CSRF token
    r = anon.post("/api/subjects", json={"code": "S01"})
    assert r.status_code == 403 and "X-CSRF-Token" in r.json()["detail"]
    assert (
        anon.post("/api/subjects", json={"code": "S01"}, headers={"X-CSRF-Token": "x" * 43}).status_code
        == 403
    )
    assert anon.post("/api/subjects", json={"code": "S01"}, headers={"X-CSRF-Token": csrf}).status_code == 201


def test_login_rate_limit(settings: Settings) -> None:
    with TestClient(create_app(settings)) as c:
        bad = {"username": ADMIN_USER, "password": "wrong"}
        codes = [
            c.post("/api/auth/login", json=bad).status_code for _ in range(settings.login_max_failures_user)
        ]
        assert codes == [401] * settings.login_max_failures_user
        r = c.post("/api/auth/login", json=bad)
        assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
        # Even the right password is refused while throttled: guessing cannot continue.
        good = {"username": ADMIN_USER, "password": ADMIN_PASSWORD}
        assert c.post("/api/auth/login", json=good).status_code == 429
        # Other usernames from the same client are not blocked until the per-client limit.
        assert c.post("/api/auth/login", json={"username": "other", "password": "x"}).status_code == 401


def test_passwords_are_stored_as_argon2id(client: TestClient) -> None:
    add_user(client, "dr_a", "clinician-password")
    with client.app.state.engine.connect() as conn:  # type: ignore[attr-defined]
        hashes = conn.execute(text("SELECT password_hash FROM users")).scalars().all()
        tokens = conn.execute(text("SELECT token_hash FROM auth_tokens")).scalars().all()
    assert len(hashes) == 2 and all(h.startswith("$argon2id$") for h in hashes)
    assert "clinician-password" not in "".join(hashes)
    token = client.headers["Authorization"].split()[1]
    assert token not in tokens and all(len(t) == 64 for t in tokens)  # only SHA-256 digests are stored


def test_first_admin_gets_a_random_password_printed_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    settings = make_settings(tmp_path, admin_password=None, admin_user="boss")
    with TestClient(create_app(settings)):
        pass
    out = capsys.readouterr().out
    m = re.search(r"created admin 'boss' with password (\S+)", out)
    assert m, out
    assert "login.html" in out
    with TestClient(create_app(settings)) as c:
        assert c.post("/api/auth/login", json={"username": "boss", "password": m.group(1)}).status_code == 200
    again = capsys.readouterr().out
    assert m.group(1) not in again and "log in at" in again


def test_admin_from_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("KNEE_ADMIN_USER", "chief")
    monkeypatch.setenv("KNEE_ADMIN_PASSWORD", "from-the-environment")
    settings = Settings(data_dir=tmp_path / "d", default_source="none", worker_processes=0)  # type: ignore[call-arg]
    with TestClient(create_app(settings)) as c:
        r = c.post("/api/auth/login", json={"username": "chief", "password": "from-the-environment"})
        assert r.status_code == 200 and r.json()["user"]["is_admin"]


def test_clinicians_see_only_their_own_subjects_and_sessions(client: TestClient, settings: Settings) -> None:
    add_user(client, "dr_a", "password-of-a")
    add_user(client, "dr_b", "password-of-b")
    a = {"headers": login(client, "dr_a", "password-of-a")}
    b = {"headers": login(client, "dr_b", "password-of-b")}
    subj = client.post("/api/subjects", json={"code": "A01"}, **a).json()
    sess = client.post("/api/sessions", json={"subject_id": subj["id"]}, **a).json()
    mine = client.post("/api/sessions", json={}, **b).json()
    assert sess["owner_id"] == subj["owner_id"] != mine["owner_id"]
    # B sees nothing of A's: 404 (as for a missing id), empty lists, cannot attach to A's subject.
    for path in (
        f"/api/sessions/{sess['id']}",
        f"/api/sessions/{sess['id']}/export.csv",
        f"/api/sessions/{sess['id']}/export.json",
        f"/api/sessions/{sess['id']}/events",
        f"/api/subjects/{subj['id']}",
    ):
        assert client.get(path, **b).status_code == 404, path
    assert client.post(f"/api/sessions/{sess['id']}/start", **b).status_code == 404
    assert client.delete(f"/api/sessions/{sess['id']}?confirm=true", **b).status_code == 404
    assert [s["id"] for s in client.get("/api/sessions", **b).json()] == [mine["id"]]
    assert client.get("/api/subjects", **b).json() == []
    r = client.post("/api/sessions", json={"subject_id": subj["id"]}, **b)
    assert r.status_code == 422 and "does not exist" in r.json()["detail"]
    token_b = b["headers"]["Authorization"].split()[1]
    with (
        pytest.raises(WebSocketDisconnect),
        plain_client(client).websocket_connect(f"/ws/sessions/{sess['id']}?token={token_b}"),
    ):
        pass
    # A sees theirs; the admin sees everything; clinicians cannot manage users or read the audit log.
    assert client.get(f"/api/sessions/{sess['id']}", **a).status_code == 200
    assert {s["id"] for s in client.get("/api/sessions").json()} == {sess["id"], mine["id"]}
    assert client.get("/api/users", **a).status_code == 403
    assert client.get("/api/audit", **a).status_code == 403
    assert client.post("/api/users", json={"username": "x", "password": "0123456789"}, **a).status_code == 403


def test_exports_are_audit_logged(client: TestClient) -> None:
    add_user(client, "dr_a", "password-of-a")
    a = {"headers": login(client, "dr_a", "password-of-a")}
    sid = client.post("/api/sessions", json={}, **a).json()["id"]
    assert client.get(f"/api/sessions/{sid}/export.csv", **a).status_code == 200
    assert client.get(f"/api/sessions/{sid}/export.json", **a).status_code == 200
    events = client.get("/api/audit", params={"session_id": sid}).json()
    assert [e["action"] for e in events] == ["export.json", "export.csv"]
    assert all(e["username"] == "dr_a" and e["client"] and e["at"] for e in events)
    logins = client.get("/api/audit", params={"action": "login"}).json()
    assert {e["username"] for e in logins} == {"admin", "dr_a"}


def test_share_link_watches_one_live_session_read_only(client: TestClient) -> None:
    sid = client.post("/api/sessions?start=true", json={"exercise": "squats"}).json()["id"]
    other = client.post("/api/sessions", json={}).json()["id"]
    r = client.post(f"/api/sessions/{sid}/share-links", json={"expires_in_s": 600, "note": "Dr. Remote"})
    assert r.status_code == 201
    link = r.json()
    token = link["token"]
    assert link["url"] == f"/?session={sid}&share={token}"
    viewer = plain_client(client)
    share = {"share": token}
    assert viewer.get(f"/api/sessions/{sid}", params=share).status_code == 200
    assert viewer.get(f"/api/sessions/{sid}", headers={"X-Share-Token": token}).status_code == 200
    # nothing else: no export, no control, no lists, no other session
    assert viewer.get(f"/api/sessions/{sid}/export.csv", params=share).status_code == 403
    assert viewer.get(f"/api/sessions/{sid}/export.json", params=share).status_code == 403
    assert viewer.post(f"/api/sessions/{sid}/stop", params=share).status_code == 403
    assert viewer.post(f"/api/sessions/{sid}/zero-pose", params=share).status_code == 403
    assert viewer.get("/api/sessions", params=share).status_code == 403
    assert viewer.get(f"/api/sessions/{other}", params=share).status_code == 404
    assert viewer.get("/api/subjects", params=share).status_code == 403
    with viewer.websocket_connect(f"/ws/sessions/{sid}?format=json&share={token}") as ws:
        assert ws.receive_json()["status"] == "running"
        ws.send_json({"type": "zero_pose"})
        while (msg := ws.receive_json())["type"] != "zero_pose":
            pass
        assert msg["ok"] is False and "share link" in msg["detail"]
    with (
        pytest.raises(WebSocketDisconnect),
        viewer.websocket_connect(f"/ws/sessions/{other}?share={token}"),
    ):
        pass
    listed = client.get(f"/api/sessions/{sid}/share-links").json()
    assert [x["note"] for x in listed] == ["Dr. Remote"] and "token" not in listed[0]
    assert client.delete(f"/api/share-links/{link['id']}").json()["revoked_at"] is not None
    assert viewer.get(f"/api/sessions/{sid}", params=share).status_code == 401
    with (
        pytest.raises(WebSocketDisconnect),
        viewer.websocket_connect(f"/ws/sessions/{sid}?share={token}"),
    ):
        pass
    actions = [e["action"] for e in client.get("/api/audit", params={"session_id": sid}).json()]
    assert actions == ["share_link.revoke", "share_link.create"]
    client.post(f"/api/sessions/{sid}/stop")


def test_share_link_expires(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={}).json()["id"]
    link = client.post(f"/api/sessions/{sid}/share-links", json={"expires_in_s": 60}).json()
    viewer = plain_client(client)
    assert viewer.get(f"/api/sessions/{sid}", params={"share": link["token"]}).status_code == 200
    with client.app.state.engine.begin() as conn:  # type: ignore[attr-defined]
        conn.execute(text("UPDATE share_links SET expires_at = '2000-01-01 00:00:00'"))
    assert viewer.get(f"/api/sessions/{sid}", params={"share": link["token"]}).status_code == 401
    assert client.post(f"/api/sessions/{sid}/share-links", json={"expires_in_s": 10}).status_code == 422
