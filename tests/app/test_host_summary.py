"""``app.services.host.summary_fields``: the session columns a ``pipeline.Summary`` fills."""

from __future__ import annotations

import math

import numpy as np

from app.models import KneeSession
from app.services.host import summary_fields
from pipeline.knee import Summary


def _summary(**kw: object) -> Summary:
    values: dict[str, object] = {
        "n_samples": 500,
        "duration_s": 5.0,
        "rom_min_deg": -2.0,
        "rom_max_deg": 88.0,
        "rom_range_deg": 90.0,
        "reps": 3,
        "rep_rom_deg": (85.0, 88.0, 90.0),
        "zero_pose_bias_deg": 1.5,
        "j1": np.array([0.0, 0.0, 1.0]),
        "j2": np.array([0.0, 1.0, 0.0]),
        "axis_spread_deg": math.nan,
        "reinitialisations": 0,
    }
    values.update(kw)
    return Summary(**values)  # type: ignore[arg-type]


MAG = "sensor 1 aligned, sensor 2 inconsistent (its readings fit ...), magnetometers ignored"
GYRO = (
    "sensor 1 (+4.0, -2.5, +1.0) deg/s at the first still second: beyond the filters' 2 deg/s bias limit,"
    " estimated within 8 deg/s from there"
)


def test_sensor_notes_join_the_magnetometer_and_gyro_offset_lines() -> None:
    fields = summary_fields(_summary(magnetometer=MAG, gyro_offset=GYRO))
    assert fields["sensor_notes"] == f"magnetometers: {MAG}\ngyro offsets: {GYRO}"
    assert fields["axis_spread_deg"] is None and fields["j1"] == [0.0, 0.0, 1.0]
    assert set(fields) <= set(KneeSession.model_fields)  # every key is a session column


def test_sensor_notes_keep_only_the_non_empty_lines() -> None:
    assert summary_fields(_summary(magnetometer=MAG))["sensor_notes"] == f"magnetometers: {MAG}"
    assert summary_fields(_summary(gyro_offset=GYRO))["sensor_notes"] == f"gyro offsets: {GYRO}"


def test_sensor_notes_are_none_without_notes() -> None:
    assert summary_fields(_summary())["sensor_notes"] is None
    assert summary_fields(_summary(magnetometer="", gyro_offset=""))["sensor_notes"] is None
