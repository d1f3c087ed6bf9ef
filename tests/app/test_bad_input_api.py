"""Bad uploads and bad API requests: clean 4xx naming what is wrong, nothing half-written, never 500."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from app.core.config import Settings
from pipeline.recording import write_csv
from tests.app.conftest import authed_client, make_settings, small_recording


def _csv(**kw: object) -> str:
    buf = io.StringIO()
    write_csv(small_recording(**kw), buf)  # type: ignore[arg-type]
    return buf.getvalue()


def _nothing_stored(client: TestClient, settings: Settings) -> None:
    with client.app.state.engine.connect() as conn:  # type: ignore[attr-defined]
        assert conn.execute(text("SELECT COUNT(*) FROM sessions")).scalar_one() == 0
        assert conn.execute(text("SELECT COUNT(*) FROM sample_chunks")).scalar_one() == 0
    assert not list(settings.upload_dir.glob("*")) if settings.upload_dir.exists() else True


@pytest.fixture
def small_limits(tmp_path: Path) -> Iterator[tuple[TestClient, Settings]]:
    settings = make_settings(tmp_path, max_upload_bytes=200_000, max_upload_rows=300)
    with authed_client(settings) as c:
        yield c, settings


def _upload(client: TestClient, body: bytes | str, name: str = "r.csv") -> tuple[int, dict]:
    data = body.encode() if isinstance(body, str) else body
    r = client.post("/api/recordings?start=false", files={"file": (name, data, "text/csv")})
    return r.status_code, r.json()


def test_bad_uploads_name_row_and_column_and_store_nothing(small_limits: tuple[TestClient, Settings]) -> None:
    client, settings = small_limits
    good = _csv(seconds=2.0)
    header, *rows = good.splitlines()
    cases = {
        "empty": "",
        "header only": header + "\n",
        "wrong header": header.replace("gyr1_x", "gyro1_x") + "\n" + "\n".join(rows) + "\n",
        "wrong type": "\n".join(
            [header, *rows[:5], rows[5].replace(rows[5].split(",")[2], "abc", 1), *rows[6:]]
        ),
        "short row": "\n".join([header, *rows[:7], ",".join(rows[7].split(",")[:5]), *rows[8:]]),
    }
    for name, body in cases.items():
        code, detail = _upload(client, body)
        assert code == 422, (name, code, detail)
        assert detail["detail"], name
    _, detail = _upload(client, cases["wrong type"])
    assert detail["row"] == 7 and detail["column"] == "gyr1_y" and detail["value"] == "abc"
    _, detail = _upload(client, cases["wrong header"])
    assert "gyro1_x" in detail["detail"] or detail["column"] in ("gyro1_x", "gyr1_x")
    _, detail = _upload(client, cases["short row"])
    assert detail["row"] == 9
    code, detail = _upload(client, b"\xff\xfe\x00binary\x00" * 10)
    assert code == 422 and "UTF-8" in detail["detail"]
    _nothing_stored(client, settings)


def test_upload_size_and_row_limits(small_limits: tuple[TestClient, Settings]) -> None:
    client, settings = small_limits
    code, detail = _upload(client, _csv(seconds=3.5))  # 350 rows > 300
    assert code == 413 and "row 302" in detail["detail"] and "300" in detail["detail"]
    code, detail = _upload(client, b"t," + b"0" * 300_000)
    assert code == 413 and "200000 bytes" in detail["detail"]
    _nothing_stored(client, settings)
    code, body = _upload(client, _csv(seconds=2.0))  # within the limits: accepted
    assert code == 201, body


def test_oversized_json_body_is_413(client: TestClient) -> None:
    big = {"code": "S01", "notes": "x" * (2 << 20)}
    r = client.post("/api/subjects", json=big)
    assert r.status_code == 413
    assert client.get("/api/subjects").json() == []


@pytest.mark.parametrize(
    "path",
    [
        "/api/sessions/abc",
        "/api/sessions/0",
        "/api/sessions/-1",
        "/api/sessions/1.5",
        f"/api/sessions/{2**40}",
        f"/api/sessions/{10**30}",
        f"/api/subjects/{2**63}",
        f"/api/sessions/{2**40}/export.csv",
        "/api/sessions?subject_id=99999999999999999999",
        "/api/sessions?limit=0",
        "/api/sessions?offset=-5",
        "/api/sessions?status=exploded",
        "/api/audit?session_id=1e3",
    ],
)
def test_bad_ids_and_query_values_are_4xx(client: TestClient, path: str) -> None:
    r = client.get(path)
    assert r.status_code in (404, 422), (path, r.status_code, r.text)
    assert r.json()["detail"]


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("post", "/api/sessions", b"{not json"),
        ("post", "/api/sessions", b'{"exercise": "squats",}'),
        ("post", "/api/sessions", b"[]"),
        ("post", "/api/sessions", b'"a string"'),
        ("post", "/api/subjects", b"\xff\xfe"),
        ("patch", "/api/subjects/1", b"{"),
        ("post", "/api/auth/login", b"null"),
        ("post", "/api/users", b'{"username": 5}'),
    ],
)
def test_bad_json_is_422(client: TestClient, method: str, path: str, body: bytes) -> None:
    if path == "/api/subjects/1":
        client.post("/api/subjects", json={"code": "S01"})
    r = client.request(method.upper(), path, content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, (path, body, r.status_code, r.text)


@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/api/sessions", {"exercise": "squats", "colour": "red"}),
        ("/api/sessions", {"source": {"kind": "simulator", "rate": 100}}),
        ("/api/sessions", {"params": {"no_such_param": 1}}),
        ("/api/sessions", {"subject_id": 2**40}),
        ("/api/sessions", {"seed": -1}),
        ("/api/sessions", {"source": {"kind": "replay", "path": "/etc/passwd"}}),
        ("/api/subjects", {"code": "S09", "owner_id": 1}),
        ("/api/auth/login", {"username": "admin", "password": "x", "remember": True}),
        ("/api/users", {"username": "has space", "password": "0123456789"}),
        ("/api/users", {"username": "ok", "password": "short"}),
    ],
)
def test_unknown_fields_and_bad_values_are_422(client: TestClient, path: str, body: dict) -> None:
    r = client.post(path, json=body)
    assert r.status_code == 422, (path, body, r.status_code, r.text)
    assert r.json()["detail"]


def test_wrong_method_and_unknown_path(client: TestClient) -> None:
    assert client.put("/api/sessions").status_code == 405
    assert client.get("/api/nothing-here").status_code == 404
