"""Synthetic two-IMU knee recordings with ground truth, for tests, the accuracy benchmark and the live demo.

Physics: a kinematic chain (hip → thigh → knee hinge → shank) in the earth frame (ENU, z up) from the
exercise's smooth hip and knee trajectories (:mod:`pipeline.sim.exercises`). Sensor 1 sits on the thigh,
sensor 2 on the shank, each ``sensor_distance_m`` from the knee along its segment with a random lateral
offset (skin surface) and a random (or aligned) mounting orientation. For each output time t the true
orientations R(t) = R_earth_sensor and positions p(t) are evaluated at t and t ± h (h = 0.2 ms):

- gyroscope (sensor frame): ω = log(R(t−h)ᵀ R(t+h)) / 2h, the body rate, error O(h²);
- accelerometer (sensor frame): R(t)ᵀ (p̈ − g) with g = (0, 0, −9.81) m/s², p̈ the central second
  difference, so the centripetal and tangential terms of the lever arms are included (+9.81 up at rest);
- magnetometer: R(t)ᵀ m_earth with m_earth 49 µT, 60° dip (north = +y), optionally disturbed;

then white noise and a constant gyroscope bias per axis are added (noise drawn from ``rng``).

Truth: ``angle_deg`` is the flexion angle θ of the knee model R_thigh_shank = R_y(θ) R_x(a θ) R_z(b θ)
(a, b ≠ 0 only with ``off_axis_deg``); ``j1``/``j2`` are the segment hinge axis (segment +y) in sensor
coordinates, so R1 j1 = R2 j2 holds for an ideal hinge without soft-tissue wobble.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from pipeline.recording import Recording, Sample
from pipeline.sim import exercises
from pipeline.sim.exercises import Motion
from pipeline.sim.params import Exercise, SimParams, SimParamsError
from pipeline.sim.sensors import (
    DIFF_STEP_S,
    GRAVITY_M_S2,
    SLIP_DURATION_S,
    Disturbance,
    Truth,
    World,
    add_noise,
    mag_rows,
    make_disturbance,
    make_world,
    measure,
    sample_times,
)

__all__ = [
    "DIFF_STEP_S",
    "GRAVITY_M_S2",
    "SLIP_DURATION_S",
    "TRUTH_COLUMNS",
    "Exercise",
    "LiveSimulator",
    "SimParams",
    "SimParamsError",
    "Simulation",
    "Truth",
    "read_truth_csv",
    "simulate",
    "write_truth_csv",
]

FloatArray = NDArray[np.float64]
_DEFAULT_DURATION_S = {"walking": 60.0, "free": 60.0}
TRUTH_COLUMNS: tuple[str, ...] = (
    "t", "angle_deg", "j1_x", "j1_y", "j1_z", "j2_x", "j2_y", "j2_z",
    "q1_w", "q1_x", "q1_y", "q1_z", "q2_w", "q2_x", "q2_y", "q2_z",
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class Simulation:
    """A simulated recording and its ground truth (same rows)."""

    recording: Recording
    truth: Truth


def _make_motion(
    params: SimParams,
    world: World,
    rng: np.random.Generator,
    *,
    heading: float,
    anchor: FloatArray,
    duration_s: float | None,
    live: bool,
) -> Motion:
    body, still = world.body, params.stand_still_s
    if params.exercise in ("walking", "free"):
        build = exercises.walking if params.exercise == "walking" else exercises.free
        dur = duration_s if duration_s is not None else _DEFAULT_DURATION_S[params.exercise]
        return build(rng, body, duration_s=dur, stand_still_s=still, heading=heading, anchor=anchor)
    if params.exercise == "squats":
        return exercises.squats(
            rng, body, duration_s=duration_s, stand_still_s=still, heading=heading, anchor=anchor
        )
    return exercises.knee_extension(
        rng,
        body,
        duration_s=duration_s,
        stand_still_s=still,
        heading=heading,
        anchor=anchor,
        end_standing=live,
    )


@dataclass(slots=True)
class _Streams:
    """Independent random streams, so that e.g. a slip changes nothing but sensor 2's mounting."""

    motion: np.random.Generator
    mount: np.random.Generator
    slip: np.random.Generator
    disturbance: np.random.Generator
    times: np.random.Generator
    noise: np.random.Generator

    @staticmethod
    def spawn(rng: np.random.Generator) -> _Streams:
        return _Streams(*rng.spawn(6))


def simulate(params: SimParams, rng: np.random.Generator) -> Simulation:
    """Simulate one recording (see the module docstring for the physics).

    Args:
        params: options. rng: the only source of randomness (the same seed gives the same result).

    Returns:
        The recording (t (N,) s; gyr (N, 3) rad/s; acc (N, 3) m/s²; mag (N, 3) µT or None, NaN rows
        between magnetometer samples) and its truth.
    """
    streams = _Streams.spawn(rng)
    world = make_world(params, streams.mount, streams.slip)
    motion = _make_motion(
        params, world, streams.motion, heading=float(streams.motion.uniform(-np.pi, np.pi)),
        anchor=np.zeros(3), duration_s=params.duration_s, live=False,
    )  # fmt: skip
    n = int(np.floor(motion.duration_s * params.rate_hz)) + 1
    t = sample_times(params, 0, n, streams.times)
    t -= t[0]
    disturbance = make_disturbance(params, motion, streams.disturbance)
    signals, truth = measure(world, motion, t, 0.0, disturbance)
    signals["t"] = t
    recording = add_noise(params, world, signals, mag_rows(params, t, None), streams.noise)
    return Simulation(recording=recording, truth=truth)


def write_truth_csv(truth: Truth, dest: str | Path | IO[str]) -> None:
    """Write the truth as CSV: ``TRUTH_COLUMNS`` (t, angle_deg, j1, j2, q1, q2), full-precision floats."""
    table = np.column_stack([truth.t, truth.angle_deg, truth.j1, truth.j2, truth.q1, truth.q2])
    body = "\n".join(",".join(map(repr, row)) for row in table.tolist())
    text = ",".join(TRUTH_COLUMNS) + "\n" + body + "\n"
    if isinstance(dest, str | Path):
        with Path(dest).open("w", encoding="utf-8", newline="") as f:
            f.write(text)
    else:
        dest.write(text)


def read_truth_csv(source: str | Path) -> FloatArray:
    """The table written by :func:`write_truth_csv`, (N, 16), columns ``TRUTH_COLUMNS``."""
    with Path(source).open(encoding="utf-8", newline="") as f:
        header = next(csv.reader(f))
        if tuple(header) != TRUTH_COLUMNS:
            raise ValueError(f"truth CSV header must be {','.join(TRUTH_COLUMNS)}, got {','.join(header)}")
        return np.loadtxt(f, delimiter=",", dtype=np.float64, ndmin=2)


@dataclass(slots=True)
class _Episode:
    motion: Motion
    start: float
    disturbance: Disturbance | None


class LiveSimulator:
    """An endless simulated stream for the live demo: the exercise repeats, same person and sensors.

    Each episode is one exercise run (as :func:`simulate` makes it, knee extensions end standing up) that
    starts and ends at rest in the standing pose, so consecutive episodes join smoothly; walking
    continues from where the previous episode stopped. A slip (``slip_at_s``) happens once, at that
    global time. Rows are at k / rate_hz (jittered with ``irregular_dt``).

    Usage::

        live = LiveSimulator(SimParams(exercise="walking"), rng=np.random.default_rng(0))
        samples = live.next_block(10)       # list[Sample]
        block = live.next_simulation(100)    # the next 100 rows as a Simulation, with truth
    """

    def __init__(self, params: SimParams | None = None, *, rng: np.random.Generator) -> None:
        self.params = params if params is not None else SimParams()
        self._streams = _Streams.spawn(rng)
        self._world = make_world(self.params, self._streams.mount, self._streams.slip)
        self._episodes: list[_Episode] = []
        self._k = 0
        self._t_prev: float | None = None
        self._new_episode(0.0, float(self._streams.motion.uniform(-np.pi, np.pi)), np.zeros(3))

    @property
    def t_next(self) -> float:
        """Nominal time (s) of the next row."""
        return self._k / self.params.rate_hz

    def _new_episode(self, start: float, heading: float, anchor: FloatArray) -> None:
        motion = _make_motion(
            self.params, self._world, self._streams.motion, heading=heading, anchor=anchor,
            duration_s=self.params.duration_s, live=True,
        )  # fmt: skip
        self._episodes.append(
            _Episode(motion, start, make_disturbance(self.params, motion, self._streams.disturbance))
        )

    def next_simulation(self, n: int) -> Simulation:
        """The next ``n`` rows (n ≥ 1) with their truth."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        t = sample_times(self.params, self._k, n, self._streams.times)
        while t[-1] >= self._episodes[-1].start + self._episodes[-1].motion.duration_s:
            last = self._episodes[-1]
            self._new_episode(
                last.start + last.motion.duration_s, last.motion.end_heading, last.motion.end_anchor
            )
        starts = np.array([e.start for e in self._episodes])
        which = np.searchsorted(starts, t, side="right") - 1
        parts: list[tuple[dict[str, FloatArray], Truth]] = []
        for e in np.unique(which):
            ep = self._episodes[int(e)]
            parts.append(measure(self._world, ep.motion, t[which == e], ep.start, ep.disturbance))
        signals = {key: np.concatenate([p[0][key] for p in parts]) for key in parts[0][0]}
        signals["t"] = t
        truth = Truth(
            **{f.name: np.concatenate([getattr(p[1], f.name) for p in parts]) for f in fields(Truth)}
        )
        recording = add_noise(
            self.params, self._world, signals, mag_rows(self.params, t, self._t_prev), self._streams.noise
        )
        self._k += n
        self._t_prev = float(t[-1])
        # keep only the episodes still needed
        del self._episodes[: max(0, int(which[-1]))]
        return Simulation(recording=recording, truth=truth)

    def next_block(self, n: int) -> list[Sample]:
        """The next ``n`` samples (rows without a new magnetometer reading have mag None)."""
        rec = self.next_simulation(n).recording
        return [rec.sample(k) for k in range(len(rec))]

    def __iter__(self) -> Iterator[Sample]:
        while True:
            yield from self.next_block(100)
