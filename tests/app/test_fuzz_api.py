"""OpenAPI-driven fuzzing (schemathesis): every operation, valid and invalid inputs, signed in as the
admin, against a real app on a real SQLite file; no request may get a 5xx.

schemathesis only generates the requests here (``case.as_transport_kwargs``); they are sent through our
own signed-in TestClient, whose lifespan we control (schemathesis' ASGI transport would start its own
copy of the app and keep it running until the interpreter exits).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from app.main import create_app
from tests.app.conftest import authed_client, login, make_settings

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    schema = schemathesis.openapi.from_dict(create_app(make_settings(Path("/nonexistent"))).openapi())


@pytest.fixture(scope="module")
def fuzz_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    # Generous login limits: the fuzz tries many wrong logins, then logs in for the logout case.
    limits = {"login_max_failures_ip": 10**6, "login_max_failures_user": 10**6}
    with authed_client(make_settings(tmp_path_factory.mktemp("fuzz"), **limits)) as c:
        # Rows for the ids the fuzzer will most often try.
        subject = c.post("/api/subjects", json={"code": "F01"}).json()
        c.post("/api/sessions", json={"subject_id": subject["id"]})
        yield c
        for s in c.get("/api/sessions", params={"status": "running"}).json():
            c.post(f"/api/sessions/{s['id']}/stop")
    # The fuzz must get past validation and auth: most operations saw a success at least once.
    ok_ops = {op for op, code in SEEN if code < 300}
    assert len(ok_ops) >= 15, sorted(SEEN)
    assert not any(code == 401 for op, code in SEEN if op != "POST /api/auth/login"), (
        "the fuzz lost its login"
    )


def _send(client: TestClient, kw: dict[str, Any]) -> Any:
    body: dict[str, Any] = {}
    if "json" in kw:
        body["json"] = kw["json"]
    elif kw.get("data") is not None:
        data = kw["data"]
        if isinstance(data, dict):
            body["data"] = data
        else:
            body["content"] = data if isinstance(data, bytes | str) else str(data)
    if kw.get("files"):
        body["files"] = kw["files"]
    headers = dict(kw.get("headers") or {})
    return client.request(kw["method"], kw["url"], params=kw.get("params"), headers=headers, **body)


SEEN: set[tuple[str, int]] = set()


@schema.parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_operation_answers_5xx(case: schemathesis.Case, fuzz_client: TestClient) -> None:
    kw = case.as_transport_kwargs(base_url="http://testserver")
    if case.query and case.query.get("start") in (True, "true"):
        kw["params"] = {**(kw.get("params") or {}), "start": "false"}  # no fleet of live pipelines
    if case.path == "/api/auth/logout":  # end a throwaway login, not the one the fuzz runs on
        kw["headers"] = {**(kw.get("headers") or {}), **login(fuzz_client)}
        fuzz_client.cookies.clear()
    r = _send(fuzz_client, kw)
    SEEN.add((f"{case.method} {case.path}", r.status_code))
    assert r.status_code < 500, (case.method, case.path, kw, r.status_code, r.text[:500])
