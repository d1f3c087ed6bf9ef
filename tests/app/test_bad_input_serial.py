"""Bad serial input: each kind is counted and skipped, gaps and clock resets are marked, a live session
keeps running through all of it and through the port vanishing and returning."""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.services.serial_protocol import GAP_S, LineParser, checksum, format_line
from tests.app.conftest import authed_client, make_settings
from tests.app.test_serial_protocol import ROW


def _row(t: float, **over: float | None) -> list[float | None]:
    """ROW at time ``t`` with fields replaced by index name: g1x.. (gyr1), a2z.. (acc2), m1x.."""
    # ROW's order is gyr1, acc1, mag1, gyr2, acc2, mag2
    names = ["t"] + [f"{k}{s}{a}" for s in "12" for k in ("g", "a", "m") for a in "xyz"]
    row = [t, *ROW[1:]]
    for key, value in over.items():
        row[names.index(key)] = value
    return row


def _feed(lines: list[bytes], chunk: int = 5) -> tuple[list[float], LineParser]:
    p = LineParser()
    p.feed(b"\n")  # connected: the first (partial) line is behind us
    stream = b"".join(lines)
    out = []
    for i in range(0, len(stream), chunk):
        out += p.feed(stream[i : i + chunk])
    return [s.t for s in out], p


def test_absurd_values_are_rejected_saturated_ones_kept_and_counted() -> None:
    lines = [
        format_line(_row(0.00)),
        format_line(_row(0.01, g1x=1e6)),  # absurd gyro
        format_line(_row(0.02, a2z=-900.0)),  # 90 g
        format_line(_row(0.03, m1y=1e5)),  # 100 mT
        format_line(_row(0.04, g2y=34.9)),  # at the ±2000 °/s rail: saturated but real
        format_line(_row(0.05, a1x=156.9)),  # at the ±16 g rail
        format_line(_row(0.06)),
    ]
    t, p = _feed(lines)
    assert t == [0.0, 0.04, 0.05, 0.06]
    assert p.counters["out_of_range"] == 3 and p.counters["saturated"] == 2


def test_nan_and_inf_are_rejected() -> None:
    lines = [
        b"0.0," + b",".join([b"nan"] * 18),
        b"0.1," + b",".join([b"inf"] * 18),
    ]
    framed = [line + b"*%02X\n" % checksum(line) for line in lines] + [format_line(_row(0.2))]
    t, p = _feed(framed)
    assert t == [0.2] and p.counters["non_finite"] == 2


def test_one_sensor_silent_is_counted_per_sensor() -> None:
    lines = [
        format_line(_row(0.00)),
        format_line(_row(0.01, g2x=None, g2y=None, g2z=None, a2x=None, a2y=None, a2z=None)),
        format_line(_row(0.02, g1x=None, g1y=None, g1z=None)),
        format_line(_row(0.03)),
    ]
    t, p = _feed(lines)
    assert t == [0.0, 0.03]
    assert p.counters["sensor2_missing"] == 1 and p.counters["sensor1_missing"] == 1


def test_wrong_field_count_truncated_and_wrong_checksum() -> None:
    good = format_line(_row(0.0))
    lines = [
        good,
        good[: len(good) // 2] + b"\n",  # truncated: no checksum
        format_line([0.01, *ROW[1:10]]),  # 10 fields
        format_line(_row(0.02)).replace(b"*", b"0*"),  # payload changed after the checksum
        format_line(_row(0.03)),
    ]
    t, p = _feed(lines)
    assert t == [0.0, 0.03]
    assert (p.counters["garbage"], p.counters["bad_field_count"], p.counters["bad_checksum"]) == (1, 1, 1)


def test_time_jump_is_a_marked_gap_and_a_clock_reset_is_rebased() -> None:
    ts = [0.00, 0.01, 0.02, 5.00, 5.01, 5.01, 5.005, 0.00, 0.01, 0.02]  # gap, duplicate, reorder, reboot
    t, p = _feed([format_line(_row(x)) for x in ts])
    assert t[:5] == [0.0, 0.01, 0.02, 5.0, 5.01]
    assert p.counters["out_of_order"] == 2 and p.counters["gaps"] == 1 and p.counters["time_resets"] == 1
    assert np.all(np.diff(t) > 0)  # the pipeline always gets increasing time
    np.testing.assert_allclose(t[5:], [5.02, 5.03, 5.04])  # rebased to continue at the last step
    kinds = [k for k, _ in p.drain_events()]
    assert kinds == ["gap", "time_reset"] and p.drain_events() == []


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(-1e3, 1e3),
            st.sampled_from([math.nan, math.inf, -math.inf, 1e300]),
        ),
        min_size=1,
        max_size=60,
    ),
    st.integers(1, 40),
)
def test_any_time_sequence_gives_strictly_increasing_finite_times(times: list[float], chunk: int) -> None:
    """Whatever the bridge's clock does, what reaches the pipeline has finite, strictly increasing t
    and plausible values; every line is accounted for in exactly one counter."""
    lines = []
    for x in times:
        if math.isfinite(x):
            lines.append(format_line(_row(x)))
        else:
            payload = (repr(x) + "," + ",".join("0.0" for _ in range(18))).encode()
            lines.append(payload + b"*%02X\n" % checksum(payload))
    t, p = _feed(lines, chunk)
    assert all(math.isfinite(x) for x in t) and np.all(np.diff(t) > 0)
    c = p.counters
    assert c["lines_ok"] + c["out_of_order"] + c["non_finite"] + c["out_of_range"] + c["bad_number"] == len(
        times
    )


def _serve(srv: socket.socket, bursts: list[list[bytes]], stop: threading.Event) -> None:
    """One connection per burst, ~100 lines/s; the connection is closed after each (port vanishes)."""
    for burst in bursts:
        try:
            conn, _ = srv.accept()
        except OSError:
            return
        with conn:
            for line in burst:
                if stop.is_set():
                    return
                try:
                    conn.sendall(line)
                except OSError:
                    break
                time.sleep(0.01)


def test_live_serial_session_survives_every_kind_of_bad_input(tmp_path: Path) -> None:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    first = [format_line(_row(1.0 + k * 0.01)) for k in range(80)]
    for k, bad in zip(
        range(10, 80, 7),
        [
            b"\xff\xfe garbage \x00\n",
            format_line(_row(0.0, g1x=1e9)),
            format_line(_row(0.0)).replace(b"*", b"1*"),
            format_line([0.0, 1.0]),
            b"0.0," + b",".join([b"nan"] * 18) + b"*00\n",
            format_line(_row(1.0)),  # time backwards (duplicate of an old sample)
            b"1.5,0.1,0.2*7",  # truncated, glued to the next line
            format_line(_row(0.0, g2x=None, g2y=None, g2z=None, a2x=None, a2y=None, a2z=None)),
        ],
        strict=False,
    ):
        first.insert(k, bad)
    second = [format_line(_row(10.0 + k * 0.01)) for k in range(150)]  # after the port returns: a gap
    stop = threading.Event()
    th = threading.Thread(target=_serve, args=(srv, [first, second], stop), daemon=True)
    th.start()
    settings_ = make_settings(tmp_path)
    try:
        with authed_client(settings_) as c:
            sid = c.post(
                "/api/sessions?start=true",
                json={"source": {"kind": "serial", "url": f"socket://127.0.0.1:{port}"}},
            ).json()["id"]
            deadline = time.monotonic() + 60
            while True:
                body = c.get(f"/api/sessions/{sid}").json()
                live = body["live"] or {}
                if live.get("t", 0) >= 11.3 and live.get("source", {}).get("connects", 0) >= 2:
                    break
                assert body["status"] == "running", body
                assert time.monotonic() < deadline, body
                time.sleep(0.1)
            time.sleep(1.2)  # one status period: counters current
            counters = c.get(f"/api/sessions/{sid}").json()["live"]["source"]
            stopped = c.post(f"/api/sessions/{sid}/stop").json()
            events = [e["kind"] for e in c.get(f"/api/sessions/{sid}/events").json()]
    finally:
        stop.set()
        srv.close()
        th.join(timeout=10)
    assert stopped["status"] == "stopped"
    for key in (
        "garbage",
        "out_of_range",
        "bad_checksum",
        "bad_field_count",
        "out_of_order",
        "sensor2_missing",
    ):
        assert counters[key] >= 1, (key, counters)
    assert counters["disconnects"] >= 1 and counters["gaps"] >= 1
    assert {"source_lost", "source_regained", "gap"} <= set(events), events
    # pyserial may drop what arrived before its open() finished, so count at least most of the good lines
    assert stopped["n_samples"] >= 0.8 * (80 + 150 - 10), stopped["n_samples"]
    assert GAP_S < 10.0 - 1.8
