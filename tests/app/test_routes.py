"""REST routes through TestClient, on a real SQLite file with the real migrations (in-thread host)."""

from __future__ import annotations

import dataclasses
import io
import math
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from app.core.config import Settings
from pipeline.recording import Recording, read_csv_with_extra, write_csv
from tests.app.conftest import small_recording


def _csv_bytes(**kw: object) -> bytes:
    buf = io.StringIO()
    write_csv(small_recording(**kw), buf)  # type: ignore[arg-type]
    return buf.getvalue().encode()


def _wait_status(client: TestClient, sid: int, statuses: set[str], timeout_s: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        body = client.get(f"/api/sessions/{sid}").json()
        if body["status"] in statuses:
            return body
        assert time.monotonic() < deadline, body
        time.sleep(0.05)


def test_healthz_and_openapi(client: TestClient) -> None:
    r = client.get("/healthz")
    assert r.status_code == 200 and r.json()["status"] == "ok"
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/api/sessions", "/api/sessions/{session_id}/export.csv", "/api/recordings", "/api/subjects"):
        assert p in paths
    assert "/ws/sessions/" in client.get("/").text  # the fallback page shows the live angle


def test_subjects_crud_and_errors(client: TestClient) -> None:
    r = client.post("/api/subjects", json={"code": "S01", "leg": "left"})
    assert r.status_code == 201
    sub = r.json()
    assert client.post("/api/subjects", json={"code": "S01"}).status_code == 409
    bad = client.post("/api/subjects", json={"code": "S02", "leg": "middle"})
    assert bad.status_code == 422 and "leg" in bad.json()["detail"]
    assert client.patch(f"/api/subjects/{sub['id']}", json={"notes": "post-op week 2"}).json()["notes"] == (
        "post-op week 2"
    )
    assert [s["code"] for s in client.get("/api/subjects").json()] == ["S01"]
    s = client.post("/api/sessions", json={"exercise": "squats", "subject_id": sub["id"]}).json()
    r = client.delete(f"/api/subjects/{sub['id']}")
    assert r.status_code == 409 and "confirm=true" in r.json()["detail"] and "1 session" in r.json()["detail"]
    assert client.delete(f"/api/subjects/{sub['id']}?confirm=true").status_code == 204
    assert client.get(f"/api/subjects/{sub['id']}").status_code == 404
    assert client.get(f"/api/sessions/{s['id']}").json()["subject_id"] is None


def test_session_validation_errors_are_json_4xx(client: TestClient) -> None:
    cases = [
        ({"exercise": "jumping"}, "exercise"),
        ({"source": {"kind": "bluetooth"}}, "source"),
        ({"source": {"kind": "serial"}}, "url"),
        ({"source": {"kind": "serial", "url": "loop://", "baudrate": 9600}}, "baudrate"),
        ({"subject_id": 12345}, "subject_id 12345"),
        ({"params": {"n_particle": 10}}, "n_particle"),
        ({"params": {"orientation": "kalman"}}, "kalman"),
    ]
    for body, needle in cases:
        r = client.post("/api/sessions", json=body)
        assert r.status_code == 422, (body, r.text)
        assert needle in r.json()["detail"], (body, r.json())
    r = client.post("/api/sessions", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and isinstance(r.json()["detail"], str)
    assert client.get("/api/sessions/abc").status_code == 422
    assert client.get("/api/sessions/999").json() == {"detail": "session 999 not found"}
    assert client.get("/api/sessions").json() == []


def test_session_lifecycle_start_zero_pose_stop_delete(client: TestClient) -> None:
    r = client.post("/api/sessions", json={"exercise": "squats", "source": {"kind": "simulator", "seed": 4}})
    assert r.status_code == 201
    sid = r.json()["id"]
    assert r.json()["status"] == "created"
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 409
    assert client.post(f"/api/sessions/{sid}/zero-pose").status_code == 409
    started = client.post(f"/api/sessions/{sid}/start").json()
    assert started["status"] == "running" and started["params"]["n_particles"] > 0
    assert client.post(f"/api/sessions/{sid}/start").status_code == 409
    deadline = time.monotonic() + 30
    while (client.get(f"/api/sessions/{sid}").json()["live"] or {}).get("samples", 0) < 150:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    zp = client.post(f"/api/sessions/{sid}/zero-pose")
    assert zp.status_code == 200 and isinstance(zp.json()["zero_pose_bias_deg"], float)
    assert client.delete(f"/api/sessions/{sid}?confirm=true").status_code == 409  # running
    stopped = client.post(f"/api/sessions/{sid}/stop").json()
    assert stopped["status"] == "stopped" and stopped["ended_at"] is not None
    assert stopped["n_samples"] >= 150 and len(stopped["j1"]) == 3 and len(stopped["j2"]) == 3
    assert np.isclose(np.linalg.norm(stopped["j1"]), 1.0)
    assert stopped["zero_pose_bias_deg"] is not None
    assert client.get("/api/sessions?status=stopped").json()[0]["id"] == sid
    r = client.delete(f"/api/sessions/{sid}")
    assert r.status_code == 409 and "confirm=true" in r.json()["detail"]
    assert client.delete(f"/api/sessions/{sid}?confirm=true").status_code == 204
    assert client.get(f"/api/sessions/{sid}").status_code == 404


def test_upload_then_export_reproduces_the_samples_exactly(client: TestClient, settings: Settings) -> None:
    data = _csv_bytes(seconds=5.0, seed=1)
    r = client.post(
        "/api/recordings", files={"file": ("squats.csv", data, "text/csv")}, data={"exercise": "squats"}
    )
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    done = _wait_status(client, sid, {"completed", "failed"})
    assert done["status"] == "completed", done["failure_reason"]
    uploaded = small_recording(seconds=5.0, seed=1)
    assert done["n_samples"] == len(uploaded) and done["has_mag"]
    exported = client.get(f"/api/sessions/{sid}/export.csv")
    assert exported.status_code == 200 and exported.headers["content-type"].startswith("text/csv")
    rec, extra = read_csv_with_extra(io.StringIO(exported.text))
    for name in ("t", "gyr1", "acc1", "mag1", "gyr2", "acc2", "mag2"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(uploaded, name), err_msg=name)
    assert set(extra) == {"angle_deg", "axis_spread_deg"}
    assert np.isfinite(extra["angle_deg"][-100:]).all()
    assert {"rom_min_deg", "rom_max_deg", "reps", "zero_pose_bias_deg", "j1", "j2"} <= set(done)
    assert done["reps"] is not None and len(done["j1"]) == 3
    js = client.get(f"/api/sessions/{sid}/export.json").json()
    assert js["session"]["id"] == sid and len(js["series"]["rows"]) == len(uploaded)
    assert js["series"]["rows"][-1][0] == uploaded.t[-1]


def test_upload_6d_recording_exports_6d(client: TestClient) -> None:
    data = _csv_bytes(seconds=3.0, seed=2, magnetometer=False)
    sid = client.post("/api/recordings", files={"file": ("a.csv", data)}).json()["id"]
    done = _wait_status(client, sid, {"completed", "failed"})
    assert done["status"] == "completed"
    assert "sensor_notes" in done and done["sensor_notes"] is None  # no magnetometer, no gyroscope offset
    header = client.get(f"/api/sessions/{sid}/export.csv").text.splitlines()[0].split(",")
    assert "mag1_x" not in header and header[-2:] == ["angle_deg", "axis_spread_deg"]


def test_session_stores_the_pipelines_sensor_notes(client: TestClient) -> None:
    """Sensor 2's magnetometer in the AK8963's axes (x, y swapped, z reversed): the ended session says the
    magnetometers were ignored, in the REST row and the JSON export (8 s of walking decides it)."""
    rec = small_recording(seconds=8.0, seed=0, exercise="walking")
    assert rec.mag2 is not None
    swapped = dataclasses.replace(
        rec, mag2=np.column_stack([rec.mag2[:, 1], rec.mag2[:, 0], -rec.mag2[:, 2]])
    )
    buf = io.StringIO()
    write_csv(swapped, buf)
    r = client.post("/api/recordings", files={"file": ("walk.csv", buf.getvalue().encode())})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    done = _wait_status(client, sid, {"completed", "failed"})
    assert done["status"] == "completed", done["failure_reason"]
    notes = done["sensor_notes"].split("\n")
    assert notes[0].startswith("magnetometers: ") and "sensor 2 inconsistent" in notes[0], notes
    assert notes[0].endswith("magnetometers ignored"), notes
    prefixes = ("magnetometers: ", "gyro offsets: ", "timestamps: ", "gyro range: ")
    assert all(n.startswith(prefixes) for n in notes), notes
    exported = client.get(f"/api/sessions/{sid}/export.json").json()["session"]
    assert exported["sensor_notes"] == done["sensor_notes"]


def _replayed_sensor_notes(client: TestClient, rec: Recording) -> list[str]:
    """Upload ``rec`` as a CSV, wait for its replay to complete and return the ended session's
    sensor notes, one per line."""
    buf = io.StringIO()
    write_csv(rec, buf)
    r = client.post("/api/recordings", files={"file": ("walk.csv", buf.getvalue().encode())})
    assert r.status_code == 201, r.text
    done = _wait_status(client, r.json()["id"], {"completed", "failed"})
    assert done["status"] == "completed", done["failure_reason"]
    return str(done["sensor_notes"] or "").split("\n")


def test_an_upload_with_scattered_stamps_says_its_times_were_rebuilt(client: TestClient) -> None:
    """A walk stamped within ±30 % of its 10 ms period (a bridge stamping each sample as it reads it):
    the replay rebuilds the sample times on the regular clock, and the ended session says so."""
    rec = small_recording(seconds=8.0, seed=0, exercise="walking")
    rng = np.random.default_rng(5)
    scattered = dataclasses.replace(rec, t=rec.t + rng.uniform(-0.3, 0.3, len(rec)) * 0.01)
    notes = _replayed_sensor_notes(client, scattered)
    assert any(n.startswith("timestamps: scattered about a 100 Hz sample clock") for n in notes), notes


def test_an_upload_from_saturated_gyroscopes_says_so(client: TestClient) -> None:
    """A walk read by ±250°/s gyroscopes (the shank swings at up to ~440°/s): the ended session
    names the saturated gyroscope and its limit."""
    rec = small_recording(seconds=8.0, seed=0, exercise="walking")
    lim = math.radians(250.0)
    clipped = dataclasses.replace(rec, gyr1=np.clip(rec.gyr1, -lim, lim), gyr2=np.clip(rec.gyr2, -lim, lim))
    notes = _replayed_sensor_notes(client, clipped)
    assert any(n.startswith("gyro range: gyroscope 2 at ±250 deg/s on ") for n in notes), notes


def test_bad_upload_names_row_and_column_and_stores_nothing(client: TestClient, settings: Settings) -> None:
    lines = _csv_bytes(seconds=2.0).decode().splitlines()
    cells = lines[5].split(",")
    cells[4] = "abc"  # acc1_x of the 4th data row (file row 6)
    lines[5] = ",".join(cells)
    bad = ("\n".join(lines) + "\n").encode()
    for payload, needle in (
        (bad, "row 6"),
        (b"time,x\n1,2\n", "row 1"),
        (b"", "empty"),
        (b"\xff\xfe\x00", ""),
    ):
        r = client.post("/api/recordings", files={"file": ("bad.csv", payload)})
        assert r.status_code == 422, r.text
        assert needle in r.json()["detail"]
    assert client.post("/api/recordings", files={"file": ("bad.csv", bad)}).json()["column"] == "acc1_x"
    assert client.get("/api/sessions").json() == []
    assert list(Path(settings.upload_dir).glob("*")) == []
