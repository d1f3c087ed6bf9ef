"""Property tests of the upload path: a corrupted recording CSV (random edits of a valid one, or random
text) is either a valid recording or a RecordingError naming where; through the API it is a 201 or a
4xx, never a 5xx, and a rejected upload leaves no file and no session behind.

(tests/pipeline/test_recording.py has the round-trip properties; these add the hostile-input ones.)
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import text

from pipeline.recording import RecordingError, read_csv, write_csv
from tests.app.conftest import authed_client, make_settings, small_recording

_buf = io.StringIO()
write_csv(small_recording(1.0), _buf)  # type: ignore[arg-type]
VALID = _buf.getvalue()

edit = st.tuples(
    st.sampled_from(["delete", "insert", "replace", "truncate"]),
    st.integers(0, len(VALID) - 1),
    st.text(alphabet=st.sampled_from(list("0123456789.,-+eEnaNiInf \r\n\t\"'#x;")), min_size=1, max_size=8),
)


def _apply(edits: list[tuple[str, int, str]]) -> str:
    s = VALID
    for kind, pos, chunk in edits:
        pos = min(pos, len(s))
        if kind == "delete":
            s = s[:pos] + s[pos + len(chunk) :]
        elif kind == "insert":
            s = s[:pos] + chunk + s[pos:]
        elif kind == "replace":
            s = s[:pos] + chunk + s[pos + len(chunk) :]
        else:
            s = s[:pos]
    return s


@settings(max_examples=300, deadline=None)
@given(st.lists(edit, min_size=1, max_size=6))
def test_corrupted_csv_is_valid_or_a_located_error(edits: list[tuple[str, int, str]]) -> None:
    body = _apply(edits)
    try:
        rec = read_csv(io.StringIO(body))
    except RecordingError as err:
        assert str(err)
        if err.row is not None:
            assert 1 <= err.row <= body.count("\n") + 2
        return
    # Accepted: then it is a well-formed recording.
    assert len(rec) >= 1 and np.all(np.diff(rec.t) > 0) and np.isfinite(rec.gyr1).all()


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_random_text_never_raises_anything_else(body: str) -> None:
    with contextlib.suppress(RecordingError):
        read_csv(io.StringIO(body))


@pytest.fixture(scope="module")
def upload_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, Path]]:
    s = make_settings(tmp_path_factory.mktemp("up"))
    with authed_client(s) as c:
        yield c, s.upload_dir


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(edit, min_size=1, max_size=4), raw=st.binary(max_size=64))
def test_upload_of_corrupted_csv_is_201_or_4xx_and_rejects_leave_nothing(
    upload_client: tuple[TestClient, Path], edits: list[tuple[str, int, str]], raw: bytes
) -> None:
    client, upload_dir = upload_client
    with client.app.state.engine.connect() as conn:  # type: ignore[attr-defined]
        before = conn.execute(text("SELECT COUNT(*) FROM sessions")).scalar_one()
    files_before = set(upload_dir.glob("*")) if upload_dir.exists() else set()
    body = _apply(edits).encode() + raw
    r = client.post("/api/recordings?start=false", files={"file": ("x.csv", body, "text/csv")})
    assert r.status_code in (201, 413, 422), (r.status_code, r.text)
    with client.app.state.engine.connect() as conn:  # type: ignore[attr-defined]
        after = conn.execute(text("SELECT COUNT(*) FROM sessions")).scalar_one()
    files_after = set(upload_dir.glob("*"))
    if r.status_code == 201:
        assert after == before + 1 and len(files_after - files_before) == 1
    else:
        assert after == before and files_after == files_before
        assert r.json()["detail"]
