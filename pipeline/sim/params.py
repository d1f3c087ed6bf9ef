"""Options of the simulator (:class:`SimParams`), validated on construction."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Exercise = Literal["walking", "squats", "knee_extension", "free"]


class SimParamsError(ValueError):
    """A :class:`SimParams` field with an invalid value; the message names the field and the value."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SimParams:
    """Options of a simulated recording.

    Attributes:
        exercise: "walking" (~1 Hz gait with turns), "squats" (×6, knee 0 → ~90°), "knee_extension"
            (sit down, then ×5 seated extensions ~90° → ~0°), "free" (random smooth motion).
        duration_s: total duration (s); None = the exercise's default (walking/free 60 s, squats and
            knee extensions as long as their repetitions take, about 30 s).
        rate_hz: sample rate (Hz). mag_rate_hz: magnetometer rate (Hz, ≤ rate; None = every row).
        magnetometer: False gives a 6-D recording (mag None).
        mounting: "random" sensor orientations on each segment, or "aligned" (sensor axes = segment
            axes: x forward, y left, z up).
        sensor_distance_m: (thigh, shank) distance of each sensor from the knee along its segment (m).
        lateral_offset_m: radius of the random lateral offset from the bone axis (m).
        gyro_noise_rad_s, gyro_bias_rad_s: white noise std and constant bias std per axis (rad/s).
        acc_noise: accelerometer noise std (m/s²). mag_noise: magnetometer noise std (µT).
        field_ut, field_dip_deg: Earth field norm (µT) and dip (deg, field pointing down at +dip).
        mag_disturbance: a stretch of the motion (about a quarter) where one sensor's field is rotated
            about the vertical and gets a local field that changes norm and dip.
        mag_heading_offset_deg: sensor 2's magnetometer sees north turned by this about the vertical
            for the whole recording (a local field, a magnet in the strap): both sensors deliver, the
            field's norm and dip are right, and their relative heading is wrong from the first sample.
        soft_tissue: wobble of each sensor on its bone: 1-3° and 2-6 mm at 0.5-3 Hz plus 0.2-0.4° and
            0.3 mm of 5-15 Hz skin vibration, at full amplitude while the leg moves (from 30°/s of
            thigh or shank rate), a tenth in a held pose (``pipeline.sim.sensors.tissue_envelope``).
        off_axis_deg: ab/adduction and internal/external rotation (deg at 90° flexion) coupled to flexion.
        heel_strike_g: walking only: peak acceleration (g, along the segment) of the shock each heel
            strike sends up the shank sensor, a third of it at the thigh, with a small rotational jolt
            (0.15°/g at the shank); 0 = none. Tibial shocks in walking are 2-5 g (skin-mounted
            sensors read the higher end); ~20 ms long (a Gaussian tissue compression, σ = 10 ms).
        slip_at_s: time (s) when sensor 2 is re-mounted with a new random orientation (changes j2).
        irregular_dt: jitter timestamps by up to ±30 % of the nominal step.
        stand_still_s: standing straight and still at the start (s).
    """

    exercise: Exercise = "squats"
    duration_s: float | None = None
    rate_hz: float = 100.0
    mag_rate_hz: float | None = None
    magnetometer: bool = True
    mounting: Literal["random", "aligned"] = "random"
    sensor_distance_m: tuple[float, float] = (0.2, 0.2)
    lateral_offset_m: float = 0.07
    gyro_noise_rad_s: float = 0.005
    gyro_bias_rad_s: float = 0.01
    acc_noise: float = 0.05
    mag_noise: float = 0.5
    field_ut: float = 49.0
    field_dip_deg: float = 60.0
    mag_disturbance: bool = False
    mag_heading_offset_deg: float = 0.0
    soft_tissue: bool = False
    off_axis_deg: float = 0.0
    heel_strike_g: float = 0.0
    slip_at_s: float | None = None
    irregular_dt: bool = False
    stand_still_s: float = 2.0

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> SimParamsError:
            return SimParamsError(f"SimParams.{name} {why}, got {getattr(self, name)!r}")

        if self.exercise not in ("walking", "squats", "knee_extension", "free"):
            raise bad("exercise", "must be walking, squats, knee_extension or free")
        if self.mounting not in ("random", "aligned"):
            raise bad("mounting", "must be 'random' or 'aligned'")
        if not self.rate_hz > 0 or not np.isfinite(self.rate_hz):
            raise bad("rate_hz", "must be a positive number")
        if self.mag_rate_hz is not None and not 0 < self.mag_rate_hz <= self.rate_hz:
            raise bad("mag_rate_hz", "must be in (0, rate_hz] or None")
        if self.duration_s is not None and not (0 < self.duration_s < np.inf):
            raise bad("duration_s", "must be a positive number of seconds or None")
        if not self.stand_still_s >= 0:
            raise bad("stand_still_s", "must be >= 0")
        if len(self.sensor_distance_m) != 2 or not all(d > 0 for d in self.sensor_distance_m):
            raise bad("sensor_distance_m", "must be two positive distances (m)")
        for name in ("lateral_offset_m", "gyro_noise_rad_s", "gyro_bias_rad_s", "acc_noise", "mag_noise"):
            if not getattr(self, name) >= 0:
                raise bad(name, "must be >= 0")
        if not self.field_ut > 0:
            raise bad("field_ut", "must be > 0")
        if not 0 <= abs(self.off_axis_deg) <= 20:
            raise bad("off_axis_deg", "must be within ±20 deg")
        if not abs(self.mag_heading_offset_deg) <= 180:
            raise bad("mag_heading_offset_deg", "must be within ±180 deg")
        if not 0 <= self.heel_strike_g <= 20:
            raise bad("heel_strike_g", "must be within [0, 20] g")
        if self.slip_at_s is not None and not self.slip_at_s > 0:
            raise bad("slip_at_s", "must be > 0 or None")
