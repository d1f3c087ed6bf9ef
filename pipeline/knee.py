"""KneePipeline: two IMUs in, knee flexion angle, knee axis, ROM out — online, sample by sample.

Stages per sample pair (sensor 1 thigh/proximal, sensor 2 shank/distal):
1. orientation of each sensor (``pipeline.orientation``: VQF by default, AQUA selectable);
2. knee axis j1, j2 by particle filter on the hinge constraint (``pipeline.axis``);
3. relative heading from the hinge (``pipeline.heading``), zero pose (``pipeline.zero_pose``), eq. 3.9
   angle and gyro fusion (``pipeline.angle``);
4. range of motion and repetitions (``pipeline.rom``).

``process(recording)`` runs the same compiled loop over the whole recording: same numbers as calling
``update`` per sample with the same seed (tested).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from pipeline.angle import note_gap, note_north_lost
from pipeline.angle_state import A_ZERO_REQ, AngleParams, new_angle_state
from pipeline.axis.filter_state import (
    C_ORI_MAX_MIS,
    S_CHECKS,
    S_GN_MOVES,
    S_MH_ACCEPTED,
    S_MH_TRIED,
    S_ORI_MIS,
    S_ORI_MOVES,
    S_REINITS,
    S_RESAMPLES,
    AxisParams,
    AxisState,
)
from pipeline.axis.particle_filter import forget_headings, initialise
from pipeline.gyro_offset import WIDE_LIMIT_DEG_S, StillSecondOffsets
from pipeline.gyro_saturation import TRUST_AFTER_S, SaturationDetector, hinge_rates
from pipeline.jitter_clock import ClockTest, JitterClock, stamps_scatter_about_a_clock
from pipeline.kernel import (
    N_OUT,
    O_ANGLE,
    O_BIAS,
    O_CONVERGED,
    O_DELTA,
    O_EVENTS,
    O_J1,
    O_J2,
    O_REP_ROM,
    O_REPS,
    O_ROM_MAX,
    O_ROM_MIN,
    O_SPREAD,
    O_STILL,
    O_ZERO_PENDING,
    run_block,
)
from pipeline.mag_frame import MagFrameCheck
from pipeline.orientation import (
    DEFAULT_FILTER,
    FILTER_NAMES,
    AquaParams,
    OrientationFilter,
    VqfParams,
    make_orientation_filter,
)
from pipeline.recording import Recording, Sample
from pipeline.rom import RomParams, new_rom_state
from pipeline.timebase import (
    MAX_GAP_S,
    ArrivalClock,
    bridge_lost_samples,
    is_bursty,
    lost_samples,
    nominal_period,
)
from pipeline.zero_pose import apply_zero_request

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
#: the kernel's ``sat`` column for one row (read only)
_NOT_REBUILT, _REBUILT = np.zeros(1), np.ones(1)

#: a magnetometer was found out of its gyroscope's frame on this sample: both are ignored from here
#: on (``pipeline.mag_frame``; set outside the kernel, whose bits stop at 64)
EV_MAGS_DROPPED = 128
#: a gyroscope's first reading at its range limit (``pipeline.gyro_saturation``; online frames)
EV_GYRO_SATURATED = 256
#: event bits of a Frame, by name (see pipeline.axis.filter_state, pipeline.angle_state, pipeline.kernel)
EVENT_NAMES: dict[int, str] = {
    1: "axis_reinitialised",
    4: "axis_converged",
    16: "zero_pose_set",
    32: "sign_or_branch_changed",
    64: "repetition",
    EV_MAGS_DROPPED: "magnetometers_dropped",
    EV_GYRO_SATURATED: "gyroscope_saturated",
}

DEFAULT_RATE_HZ = 100.0
#: Without a given ``rate_hz`` the pipeline measures the rate over this many first intervals (online,
#: a serial bridge that does not say its rate) and, if it is more than RATE_TOLERANCE off the
#: nominal one, gives the orientation filters the measured rate: VQF's time constants (and its bias
#: estimation) count in samples. They keep their orientations (``OrientationFilter.set_rate``):
#: restarting them lost both headings mid-motion, and the real hinge streamed at 50 Hz read 3.8°
#: over its first 10 s instead of 2.3° (batch: 2.3°; BENCHMARKS.md session 19).
RATE_LEARN_N = 64
RATE_TOLERANCE = 0.05
#: what a recording's stamps can be (PipelineParams.timestamps)
TIMESTAMP_KINDS = ("auto", "sample", "arrival", "jittered")


class PipelineParamsError(ValueError):
    """A pipeline parameter is out of range."""


@dataclass(frozen=True, slots=True)
class PipelineParams:
    """Everything that tunes the pipeline. The top-level fields override the stage params.

    Attributes:
        orientation: "vqf" (default: better on the real hinge; AQUA level on BROAD 6D) or "aqua".
        orientation_params: the filter's own tuning (AquaParams or VqfParams), None for its defaults.
        rate_hz: nominal sample rate (Hz) for the orientation filters; None: the recording's median
            rate in ``process``, and online 100 Hz until the first RATE_LEARN_N intervals have
            been measured (the filters take the measured rate then, if it differs).
        timestamps: "sample" (the stamps are the sample times: integrated as they are), "arrival"
            (host arrival stamps of bursts of samples: sample times rebuilt at the rate,
            ``pipeline.timebase``), "jittered" (stamps that scatter about a regular sample clock:
            sample times rebuilt on it, ``pipeline.jitter_clock``) or "auto" (default: "arrival"
            where the stamps look like bursts, "jittered" where the gyroscopes say they scatter
            about a clock; judged on the whole recording in ``process``, online on the first
            RATE_LEARN_N intervals when ``rate_hz`` is not given and then, for the scatter, as the
            evidence comes: ``ClockTest``, from the row it decides on).
        n_particles: particles of the axis filter.
        model: "hybrid" (default: Seel's orientation-free constraint plus the thesis's with each
            particle's own hinge heading; chosen on the real hinge mounted at random, where it
            cuts the start-up error by 3x; 6D planar motion pays for it, BENCHMARKS.md), "seel" or
            "thesis" (relative-orientation constraint with the angle stage's heading correction).
        zero_pose_window_s: still time needed for the automatic zero pose.
        auto_zero_pose: take the zero pose (0°) from the first still period at the start.
        check_magnetometer_frame: test whether each magnetometer's readings turn with its
            gyroscope, and drop both magnetometers from where one does not (``pipeline.mag_frame``).
        check_gyro_offset: measure each gyroscope's offset in the first still second and let the
            filter of a sensor whose offset is beyond the filters' own ±2°/s bias estimate estimate a
            larger one (``pipeline.gyro_offset``).
    """

    orientation: str = DEFAULT_FILTER
    orientation_params: AquaParams | VqfParams | None = None
    rate_hz: float | None = None
    timestamps: str = "auto"
    n_particles: int = 300
    model: str = "hybrid"
    zero_pose_window_s: float = 1.0
    auto_zero_pose: bool = True
    check_magnetometer_frame: bool = True
    check_gyro_offset: bool = True
    axis: AxisParams = field(default_factory=AxisParams)
    angle: AngleParams = field(default_factory=AngleParams)
    rom: RomParams = field(default_factory=RomParams)

    def __post_init__(self) -> None:
        if self.orientation not in FILTER_NAMES:
            raise PipelineParamsError(
                f"unknown orientation filter {self.orientation!r}; choose one of {list(FILTER_NAMES)}"
            )
        expected = {"aqua": AquaParams, "vqf": VqfParams}[self.orientation]
        if self.orientation_params is not None and not isinstance(self.orientation_params, expected):
            raise PipelineParamsError(
                f"orientation_params for {self.orientation!r} must be {expected.__name__}, "
                f"got {type(self.orientation_params).__name__}"
            )
        if self.rate_hz is not None and not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise PipelineParamsError(f"rate_hz must be a positive number, got {self.rate_hz!r}")
        if self.timestamps not in TIMESTAMP_KINDS:
            raise PipelineParamsError(
                f"timestamps must be one of {', '.join(map(repr, TIMESTAMP_KINDS))}, got {self.timestamps!r}"
            )
        if self.zero_pose_window_s <= 0:
            raise PipelineParamsError(f"zero_pose_window_s must be > 0, got {self.zero_pose_window_s}")
        self.axis_params()  # validates n_particles and model

    def axis_params(self) -> AxisParams:
        return replace(self.axis, n_particles=self.n_particles, model=self.model)

    def angle_params(self) -> AngleParams:
        return replace(
            self.angle, zero_pose_window_s=self.zero_pose_window_s, auto_zero_pose=self.auto_zero_pose
        )


@dataclass(frozen=True, slots=True)
class Frame:
    """The pipeline's output for one sample pair.

    Attributes:
        t: s.
        angle_deg: knee flexion (positive = flexed), zero-pose bias applied.
        j1, j2: (3,) unit knee axis in sensor-1 / sensor-2 coordinates, signed so R1 j1 ≈ R2 j2.
        axis_spread_deg: spread of the particle cloud around the estimate (larger of j1, j2).
        converged: the axis cloud is tight enough to trust the angle.
        q1, q2: (4,) wxyz q_earth_sensor of each sensor.
        rom_min_deg, rom_max_deg: running extremes of converged flexion (NaN before any); reps: count.
        zero_pose_bias_deg: α_b of α = α_m + α_b.
        still: both sensors still.
        events: names of what happened at this sample (EVENT_NAMES).
        zero_pending: the axis re-initialised (a sensor slipped or was re-strapped) and the zero is
            not yet re-anchored on the new axis: the angle's offset is not to be trusted until this
            clears (in simulated walks 5-10 s after the slip, up to 18 s; BENCHMARKS.md, session 17).
    """

    t: float
    angle_deg: float
    j1: FloatArray
    j2: FloatArray
    axis_spread_deg: float
    converged: bool
    q1: FloatArray
    q2: FloatArray
    rom_min_deg: float
    rom_max_deg: float
    reps: int
    zero_pose_bias_deg: float
    still: bool
    events: tuple[str, ...]
    zero_pending: bool


@dataclass(frozen=True, slots=True)
class ParticleCloud:
    """A subsample of the axis particles: j1, j2 (M, 3) unit, weight (M,) summing to 1."""

    j1: FloatArray
    j2: FloatArray
    weight: FloatArray


@dataclass(frozen=True)
class Summary:
    """What a session or a recording amounts to (angles in degrees)."""

    n_samples: int
    duration_s: float
    rom_min_deg: float
    rom_max_deg: float
    rom_range_deg: float
    reps: int
    rep_rom_deg: tuple[float, ...]
    zero_pose_bias_deg: float
    j1: FloatArray
    j2: FloatArray
    axis_spread_deg: float
    reinitialisations: int
    # particle-filter diagnostics since the start: resamplings, moves of particles to a candidate
    # axis (window refinements and relative-orientation fits; of them, converged-phase escapes and
    # relative-orientation fits), Metropolis-Hastings acceptance (NaN: no moves yet: the knee has
    # not turned enough for the relative orientation, and no magnetometer heading confirmed)
    resamples: int = 0
    refinement_moves: int = 0
    escape_moves: int = 0
    relative_moves: int = 0
    mh_acceptance: float = math.nan
    # what pipeline.mag_frame decided about the magnetometers ("" without any)
    magnetometer: str = ""
    # gyroscope offsets beyond the filters' own bias limit (pipeline.gyro_offset; "" if none)
    gyro_offset: str = ""
    # sample times rebuilt from the stamps (pipeline.timebase, pipeline.jitter_clock; "" if the
    # stamps were integrated as they are)
    timestamps: str = ""
    # gyroscope readings stuck at the range limit (pipeline.gyro_saturation; "" if none)
    gyro_range: str = ""

    def lines(self) -> list[str]:
        """A one-screen human summary."""

        def vec(v: FloatArray) -> str:
            return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"

        reps = ", ".join(f"{r:.0f}" for r in self.rep_rom_deg[:12])
        more = " …" if len(self.rep_rom_deg) > 12 else ""
        return (
            [
                f"samples           {self.n_samples} over {self.duration_s:.1f} s",
                f"range of motion   {self.rom_min_deg:.1f} .. {self.rom_max_deg:.1f} deg "
                f"(range {self.rom_range_deg:.1f} deg)",
                f"repetitions       {self.reps}" + (f"  ROM per rep: {reps}{more} deg" if reps else ""),
                f"zero-pose bias    {self.zero_pose_bias_deg:+.2f} deg",
                f"knee axis j1      {vec(self.j1)} (sensor 1 / thigh frame)",
                f"knee axis j2      {vec(self.j2)} (sensor 2 / shank frame)",
                f"axis spread       {self.axis_spread_deg:.2f} deg, "
                f"re-initialisations {self.reinitialisations}",
                f"particle filter   {self.resamples} resamplings, {self.refinement_moves} refinement moves "
                f"({self.escape_moves} escapes, {self.relative_moves} to the relative-orientation fit), "
                "MH acceptance "
                + (f"{100.0 * self.mh_acceptance:.0f}%" if math.isfinite(self.mh_acceptance) else "-"),
            ]
            + ([f"magnetometers     {self.magnetometer}"] if self.magnetometer else [])
            + ([f"gyro offsets      {self.gyro_offset}"] if self.gyro_offset else [])
            + ([f"timestamps        {self.timestamps}"] if self.timestamps else [])
            + ([f"gyro range        {self.gyro_range}"] if self.gyro_range else [])
        )


@dataclass(frozen=True)
class Result:
    """``process`` output; rows match the recording's rows.

    Attributes:
        t: (N,) s; angle_deg: (N,) flexion; j1, j2: (N, 3); axis_spread_deg: (N,);
        converged: (N,) bool; q1, q2: (N, 4) wxyz q_earth_sensor; summary: Summary;
        zero_pending: (N,) bool, Frame.zero_pending.
    """

    t: FloatArray
    angle_deg: FloatArray
    j1: FloatArray
    j2: FloatArray
    axis_spread_deg: FloatArray
    converged: NDArray[np.bool_]
    q1: FloatArray
    q2: FloatArray
    zero_pose_bias_deg: FloatArray
    summary: Summary
    zero_pending: NDArray[np.bool_]


def _events(bits: int) -> tuple[str, ...]:
    return tuple(name for bit, name in EVENT_NAMES.items() if bits & bit)


class KneePipeline:
    """Online knee-angle pipeline; one per recording session.

    Args:
        params: PipelineParams (defaults when None).
        rng: the only source of randomness (particle filter); a fixed seed gives repeatable numbers.
    """

    def __init__(
        self, params: PipelineParams | None = None, *, rng: np.random.Generator | None = None
    ) -> None:
        self.params = params or PipelineParams()
        self._rng = rng if rng is not None else np.random.default_rng()
        self.rate_hz = self.params.rate_hz or DEFAULT_RATE_HZ
        axis = self.params.axis_params()
        self._acfg = axis.to_array()
        self._kcfg = self.params.angle_params().to_array()
        self._rcfg = self.params.rom.to_array()
        self._filters = self._make_filters()
        # intervals seen while the rate is still to be measured (None: known)
        self._rate_steps: list[float] | None = [] if self.params.rate_hz is None else None
        # arrival or jittered stamps: the clock that rebuilds sample times (None: the stamps are the times)
        self._clock: ArrivalClock | JitterClock | None = None
        # "auto" stamps that are no bursts: the test that may still find them scattered about a clock
        self._clock_test: ClockTest | None = None
        if self.params.rate_hz is not None:
            self._clock = _make_clock(self.params.timestamps, 1.0 / self.params.rate_hz)
            if self.params.timestamps == "auto":
                self._clock_test = ClockTest(1.0 / self.params.rate_hz)
        self._ax = AxisState(axis.n_particles, axis.refine_window)
        ax = self._ax
        initialise(ax.p1, ax.p2, ax.logw, ax.w, ax.est, ax.sc, ax.stat, ax.rel, ax.hd, self._rng)
        self._kst, self._zq, self._ev = new_angle_state()
        self._rst = new_rom_state()
        self._prev_t: float | None = None  # the previous sample's integration time (s)
        self._prev_stamp: float | None = None  # ... and its stamp
        # ... and its gyro rates (rad/s), for an interval that lost samples (``bridge_lost_samples``)
        self._prev_gyr: tuple[FloatArray | None, FloatArray | None] = (None, None)
        self._n = 0
        self._t0 = math.nan
        self._t_last = math.nan
        self._rep_roms: list[float] = []
        self._last_out = np.full(N_OUT, np.nan)
        self._last_q = (np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]))
        # does each magnetometer turn with its gyroscope (None: not checked), and was any reading seen
        self._mag_check = MagFrameCheck() if self.params.check_magnetometer_frame else None
        self._mag_seen = False
        # each gyroscope's offset in the first still second (None: not checked)
        ang = self.params.angle_params()
        self._gyro_off = (
            StillSecondOffsets(ang.zero_pose_window_s, ang.still_gyro_rad_s, ang.still_acc_m_s2)
            if self.params.check_gyro_offset
            else None
        )
        # each gyroscope's readings at its range limit, and the rows whose rates the hinge rebuilt
        self._sat = (SaturationDetector(), SaturationDetector())
        self._rebuilt_rows = 0
        self._unrebuildable_t = -math.inf

    # --- the online API ---------------------------------------------------------------------------
    def update(self, sample: Sample) -> Frame:
        """Process one sample pair; returns its Frame."""
        if self._prev_stamp is not None and not sample.t > self._prev_stamp:
            raise ValueError(f"time must increase: t={sample.t!r} after {self._prev_stamp!r}")
        if self._rate_steps is not None and self._prev_stamp is not None:
            self._learn_rate((sample.t - self._prev_stamp,))
        if self._clock is not None:
            t = float(self._clock.times(np.array([sample.t]))[0])
        else:
            t = sample.t
            if self._clock_test is not None:
                one = np.array([sample.t])
                g_raw = (np.asarray(sample.gyr1, dtype=np.float64), np.asarray(sample.gyr2, dtype=np.float64))
                self._test_stamps(one, self._clock_test.observe(one, g_raw[0][None], g_raw[1][None]))
        dt = 1.0 / self.rate_hz if self._prev_t is None else t - self._prev_t
        dt_o = min(dt, MAX_GAP_S)
        if dt > MAX_GAP_S:
            self._restart_orientation()
        read = (np.array(sample.gyr1, dtype=np.float64), np.array(sample.gyr2, dtype=np.float64))
        d1, d2 = self._sat
        before = (d1.saturated_rows, d2.saturated_rows)
        sat = (d1.observe(read[0])[0], d2.observe(read[1])[0])
        saturated = d1.saturated_rows > before[0] or d2.saturated_rows > before[1]
        rebuilt = self._rebuilt(read, sat, t, dt) if saturated else None
        gyr = read if rebuilt is None else rebuilt
        bridged = list(gyr)
        period = self._known_period()
        if lost_samples(dt, period, MAX_GAP_S):  # checked first: this is the per-sample hot path
            step = np.array([dt])
            bridged = [
                bridge_lost_samples(g.reshape(1, 3), step, p, period, MAX_GAP_S)[0]
                for g, p in zip(gyr, self._prev_gyr, strict=True)
            ]
        mag1, mag2 = sample.mag1, sample.mag2
        check = self._mag_check
        was_dropped = check is not None and check.dropped
        if was_dropped:
            mag1 = mag2 = None
        elif (
            check is not None
            and not check.aligned
            and (self._mag_seen or mag1 is not None or mag2 is not None)
        ):
            # every row from the first reading on, as in batch (the turns between readings count)
            nan = np.full((1, 3), math.nan)
            r1, r2 = self._checked_mag(
                (bridged[0].reshape(1, 3), bridged[1].reshape(1, 3)),
                (nan if mag1 is None else np.asarray(mag1, dtype=np.float64).reshape(1, 3),
                 nan if mag2 is None else np.asarray(mag2, dtype=np.float64).reshape(1, 3)),
                np.array([dt_o]),
            )  # fmt: skip
            assert r1 is not None and r2 is not None
            mag1 = r1[0] if np.all(np.isfinite(r1)) else None
            mag2 = r2[0] if np.all(np.isfinite(r2)) else None
            if check.dropped:
                self._forget_north()
        q1 = self._filters[0].update(bridged[0], sample.acc1, mag1, dt_o)
        q2 = self._filters[1].update(bridged[1], sample.acc2, mag2, dt_o)
        self._prev_gyr = gyr
        bias = (self._filters[0].bias, self._filters[1].bias)
        g = [(gyr[i] - bias[i]).reshape(1, 3) for i in range(2)]
        # the rates the filters integrated: the sampled ones unless this interval lost samples
        gi = [g[i] if bridged[i] is gyr[i] else (bridged[i] - bias[i]).reshape(1, 3) for i in range(2)]
        out = self._run(
            np.array([t]),
            np.array([sample.t]),
            g[0],
            np.asarray(sample.acc1, dtype=np.float64).reshape(1, 3),
            g[1],
            np.asarray(sample.acc2, dtype=np.float64).reshape(1, 3),
            (gi[0], gi[1]),
            q1.reshape(1, 4),
            q2.reshape(1, 4),
            np.array([1.0 if mag1 is not None and mag2 is not None else 0.0]),
            _NOT_REBUILT if rebuilt is None else _REBUILT,
        )
        self._prev_t = t
        self._prev_stamp = sample.t
        self._last_q = (np.array(q1, dtype=np.float64), np.array(q2, dtype=np.float64))
        off = self._gyro_off
        if off is not None and not off.decided:
            acc = (np.asarray(sample.acc1, dtype=np.float64), np.asarray(sample.acc2, dtype=np.float64))
            if (
                off.observe(np.array([t]), read[0][None], read[1][None], acc[0][None], acc[1][None])
                is not None
            ):
                self._widen_gyro_bias()
        if check is not None and check.dropped and not was_dropped:
            out[0, O_EVENTS] = float(int(out[0, O_EVENTS]) | EV_MAGS_DROPPED)
        if saturated and (before[0] == 0 < d1.saturated_rows or before[1] == 0 < d2.saturated_rows):
            out[0, O_EVENTS] = float(int(out[0, O_EVENTS]) | EV_GYRO_SATURATED)  # each one's first
        return self._frame(out[0], q1, q2)

    def set_zero_pose(self) -> float:
        """Mark the current pose as 0° (standing straight): averages the current or last still window.

        Returns the new zero-pose bias α_b (deg). Before the first sample the request waits for it
        (and NaN is returned); the next frame carries the ``zero_pose_set`` event.
        """
        if self._n == 0:
            self._kst[A_ZERO_REQ] = 1.0
            return math.nan
        q1, q2 = self._last_q
        return float(apply_zero_request(self._kst, self._zq, q1, q2, self._ax.est[0], self._ax.est[1]))

    def reset_axis(self) -> None:
        """Forget the knee axis (a sensor was re-strapped); the filter re-converges from nothing."""
        ax = self._ax
        initialise(ax.p1, ax.p2, ax.logw, ax.w, ax.est, ax.sc, ax.stat, ax.rel, ax.hd, self._rng)
        ax.sc[S_REINITS] += 1.0

    def particle_cloud(self, max_count: int = 256) -> ParticleCloud:
        """At most ``max_count`` particles, evenly strided (draws no random numbers)."""
        n = self._ax.p1.shape[0]
        idx = np.unique(np.linspace(0, n - 1, min(max_count, n)).astype(np.int64))
        w = self._ax.w[idx]
        return ParticleCloud(j1=self._ax.p1[idx].copy(), j2=self._ax.p2[idx].copy(), weight=w / w.sum())

    def summary(self) -> Summary:
        o = self._last_out
        sc = self._ax.sc
        lo, hi = float(o[O_ROM_MIN]), float(o[O_ROM_MAX])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            lo = hi = math.nan
        return Summary(
            n_samples=self._n,
            duration_s=float(self._t_last - self._t0) if self._n > 1 else 0.0,
            rom_min_deg=lo,
            rom_max_deg=hi,
            rom_range_deg=hi - lo,
            reps=int(o[O_REPS]) if self._n else 0,
            rep_rom_deg=tuple(self._rep_roms),
            zero_pose_bias_deg=float(o[O_BIAS]),
            j1=o[O_J1 : O_J1 + 3].copy(),
            j2=o[O_J2 : O_J2 + 3].copy(),
            axis_spread_deg=float(o[O_SPREAD]),
            reinitialisations=int(sc[S_REINITS]),
            resamples=int(sc[S_RESAMPLES]),
            refinement_moves=int(sc[S_GN_MOVES]),
            escape_moves=int(sc[S_CHECKS]),
            relative_moves=int(sc[S_ORI_MOVES]),
            mh_acceptance=float(sc[S_MH_ACCEPTED] / sc[S_MH_TRIED]) if sc[S_MH_TRIED] > 0 else math.nan,
            magnetometer=self._mag_check.status() if self._mag_seen and self._mag_check else "",
            gyro_offset=self._gyro_off.status() if self._gyro_off is not None else "",
            timestamps=self._timebase_note(),
            gyro_range=self._saturation_note(),
        )

    def _saturation_note(self) -> str:
        """Which gyroscopes saturated, on how many rows, and how many rows the hinge rebuilt ("" if
        none did)."""
        hit = [
            f"gyroscope {k + 1} at ±{math.degrees(d.limit_rad_s):.0f} deg/s on "
            f"{100.0 * d.saturated_rows / d.rows:.1f}% of rows"
            for k, d in enumerate(self._sat)
            if d.saturated_rows
        ]
        if not hit:
            return ""
        return (
            f"{', '.join(hit)}: rates rebuilt from the hinge on {self._rebuilt_rows} rows "
            "(the rest as read); set a wider gyroscope range"
        )

    def _timebase_note(self) -> str:
        """How the sample times were rebuilt from the stamps ("" if they were not)."""
        clock = self._clock
        if isinstance(clock, ArrivalClock):
            return (
                f"a host's arrival stamps of packets: sample times rebuilt at {1.0 / clock.period_s:.3g} Hz"
            )
        if isinstance(clock, JitterClock):
            return (
                f"scattered about a {1.0 / clock.period_s:.3g} Hz sample clock (the gyroscopes say so): "
                "sample times rebuilt on it"
            )
        return ""

    # --- internals --------------------------------------------------------------------------------
    def _make_filters(self) -> list[OrientationFilter]:
        return [
            make_orientation_filter(
                self.params.orientation, rate_hz=self.rate_hz, params=self.params.orientation_params
            )
            for _ in range(2)
        ]

    def _learn_rate(self, dt: Iterable[float]) -> None:
        """Collect intervals (s) until RATE_LEARN_N; then set the rate, the filters' too if it is off."""
        steps = self._rate_steps
        assert steps is not None
        steps.extend(float(d) for d in dt if d <= MAX_GAP_S)
        if len(steps) < RATE_LEARN_N:
            return
        self._rate_steps = None
        period = nominal_period(steps)
        rate = 1.0 / period
        kind = self.params.timestamps
        if kind == "auto" and is_bursty(steps):
            kind = "arrival"
        # from here on. The samples so far were integrated over their stamps: online, walking
        # stamped in packets of 4 read 0.7-1.7° (t ≥ 10 s), in batch (``process``) 0.2-0.4°
        self._clock = _make_clock(kind, period)
        if kind == "auto":
            self._clock_test = ClockTest(period)
        if abs(rate / self.rate_hz - 1.0) > RATE_TOLERANCE:
            self.rate_hz = rate
            for f in self._filters:
                f.set_rate(rate)

    def _widen_gyro_bias(self) -> None:
        """Let the filter of each sensor whose first-still-second offset is beyond the filters' own
        bias limit estimate a larger bias, starting from that offset (``pipeline.gyro_offset``)."""
        off = self._gyro_off
        if off is None or off.mean is None:
            return
        for k in off.beyond():
            self._filters[k].widen_bias(off.mean[k], WIDE_LIMIT_DEG_S)

    def _rebuilt(
        self, read: tuple[FloatArray, FloatArray], sat: tuple[BoolArray, BoolArray], t: float, dt: float
    ) -> tuple[FloatArray, FloatArray] | None:
        """A row's gyroscope readings (2 × (3,) rad/s) with their saturated components ``sat``
        rebuilt from the hinge (``pipeline.gyro_saturation.hinge_rates``) once the axis has
        converged, from the state the previous row left (the row's integration time t s, dt s
        since the previous one); None (the readings stay as they are) before that, after a gap
        (dt beyond MAX_GAP_S: the filters restart), where the hinge cannot say, and for
        TRUST_AFTER_S after a row where it could not."""
        o = self._last_out
        if self._n == 0 or dt > MAX_GAP_S or o[O_CONVERGED] == 0.0 or not math.isfinite(o[O_DELTA]):
            return None
        rates = hinge_rates(
            read[0], read[1], self._filters[0].bias, self._filters[1].bias, sat[0], sat[1],
            self._last_q[0], self._last_q[1], math.radians(o[O_DELTA]),
            o[O_J2 : O_J2 + 3], dt,
        )  # fmt: skip
        if rates is None:
            self._unrebuildable_t = t
            return None
        if t - self._unrebuildable_t < TRUST_AFTER_S:
            return None
        self._rebuilt_rows += 1
        return rates

    def _known_period(self) -> float:
        """The sample period (s) once the rate is known; infinite while it is still measured (no
        interval then counts as one that lost samples)."""
        return 1.0 / self.rate_hz if self._rate_steps is None else math.inf

    def _restart_orientation(self) -> None:
        for f in self._filters:
            f.reset()
        if self._gyro_off is not None:
            self._gyro_off.break_run()
            self._widen_gyro_bias()  # a reset forgets the bias estimate, not the sensor's offset
        if self._mag_check is not None:
            self._mag_check.restart()
        note_gap(self._kst)

    def _forget_north(self) -> None:
        """The magnetometers were just dropped: the headings they gave the filters so far need not
        have been one north (a swinging one, in other axes or offset). The branch evidence window,
        gathered in them, goes; so do the relative-orientation statistics where their last fit says
        no single heading offset fits them (misfit at or above ``orientation_max_misfit``): a field
        turned only for a while leaves them consistent, and then they still pin the heading (a fit
        on the next second of data would move the converged cloud). The cloud, δ and the branch
        stay: the filters keep the heading they had."""
        ax = self._ax
        if ax.sc[S_ORI_MIS] >= self._acfg[C_ORI_MAX_MIS]:
            forget_headings(ax.p1, ax.p2, ax.sc, ax.rel, ax.hd)
        note_north_lost(self._kst)

    def _checked_mag(
        self, gyr: tuple[FloatArray, FloatArray], mag: tuple[FloatArray | None, FloatArray | None],
        dt: FloatArray,
    ) -> tuple[FloatArray | None, FloatArray | None]:  # fmt: skip
        """Both sensors' magnetometer readings (N, 3) as the filters should see them: NaN from where
        ``pipeline.mag_frame`` found one of them out of its gyroscope's frame."""
        m1, m2 = mag
        if m1 is None or m2 is None:
            return m1, m2
        self._mag_seen = self._mag_seen or bool(np.isfinite(m1).any() or np.isfinite(m2).any())
        if self._mag_check is None:
            return m1, m2
        return self._mag_check.apply(gyr, (m1, m2), dt)

    def _run(
        self, t: FloatArray, stamps: FloatArray, g1: FloatArray, a1: FloatArray, g2: FloatArray,
        a2: FloatArray, gi: tuple[FloatArray, FloatArray], q1: FloatArray, q2: FloatArray,
        mag: FloatArray, sat: FloatArray,
    ) -> FloatArray:  # fmt: skip
        """The compiled stages 2-4 over integration times t (N,) s; ``stamps`` (N,) s are reported.

        g (N, 3) rad/s are the sampled rates, gi (2 × (N, 3)) the ones the orientation filters
        integrated (bridged over lost samples), both minus the filters' bias estimates; sat (N,)
        1.0 on rows whose rates the hinge rebuilt (the axis filter learns nothing from them).
        """
        ax = self._ax
        out = np.empty((t.shape[0], N_OUT))
        run_block(
            self._acfg, ax.sc, ax.p1, ax.p2, ax.logw, ax.w, ax.ll, ax.anc, ax.tmp1, ax.tmp2, ax.est,
            ax.m1, ax.m2, ax.dir1, ax.dir2, ax.buf, ax.stat, ax.rel, ax.hd, ax.mr, self._kcfg, self._kst,
            self._zq, self._ev, self._rcfg, self._rst,
            np.ascontiguousarray(t), np.ascontiguousarray(g1), np.ascontiguousarray(a1),
            np.ascontiguousarray(g2), np.ascontiguousarray(a2), np.ascontiguousarray(gi[0]),
            np.ascontiguousarray(gi[1]), np.ascontiguousarray(q1),
            np.ascontiguousarray(q2), np.ascontiguousarray(mag, dtype=np.float64),
            np.ascontiguousarray(sat, dtype=np.float64), self._rng, out,
        )  # fmt: skip
        if self._n == 0:
            self._t0 = float(stamps[0])
        self._n += t.shape[0]
        self._t_last = float(stamps[-1])
        reps = out[:, O_REP_ROM]
        self._rep_roms.extend(float(r) for r in reps[np.isfinite(reps)])
        self._last_out = out[-1].copy()
        return out

    def _frame(self, o: FloatArray, q1: FloatArray, q2: FloatArray) -> Frame:
        return Frame(
            t=self._t_last,
            angle_deg=float(o[O_ANGLE]),
            j1=o[O_J1 : O_J1 + 3].copy(),
            j2=o[O_J2 : O_J2 + 3].copy(),
            axis_spread_deg=float(o[O_SPREAD]),
            converged=bool(o[O_CONVERGED]),
            q1=np.array(q1, dtype=np.float64),
            q2=np.array(q2, dtype=np.float64),
            rom_min_deg=float(o[O_ROM_MIN]) if math.isfinite(o[O_ROM_MIN]) else math.nan,
            rom_max_deg=float(o[O_ROM_MAX]) if math.isfinite(o[O_ROM_MAX]) else math.nan,
            reps=int(o[O_REPS]),
            zero_pose_bias_deg=float(o[O_BIAS]),
            still=bool(o[O_STILL]),
            events=_events(int(o[O_EVENTS])),
            zero_pending=bool(o[O_ZERO_PENDING]),
        )

    def process_block(self, rec: Recording) -> Result:
        """Process the next rows of a recording in one compiled pass (what ``process`` does in chunks).

        Chunking does not change the numbers: the orientation filters' batch updates and the kernel
        carry their state across calls exactly as per-sample updates do.
        """
        n = len(rec)
        raw = np.empty(n)  # stamp intervals (s); the first one NaN before any sample
        raw[0] = math.nan if self._prev_stamp is None else rec.t[0] - self._prev_stamp
        raw[1:] = np.diff(rec.t)
        first = 0 if self._prev_stamp is not None else 1
        bad = np.flatnonzero(~(raw[first:] > 0)) + first
        if bad.size:
            row = int(bad[0])
            raise ValueError(f"time must increase strictly: row {row} has t={rec.t[row]!r}")
        if self._rate_steps is not None:
            # as online: the intervals after the first sample count, and the filters take the new
            # rate at the sample where it becomes known
            skip = 1 if self._prev_stamp is None else 0
            valid = np.flatnonzero(raw[skip:] <= MAX_GAP_S) + skip
            need = RATE_LEARN_N - len(self._rate_steps)
            if valid.size >= need:
                cut = int(valid[need - 1])
                if cut > 0:
                    head = self.process_block(rec.slice(0, cut))
                    return _concat([head, self.process_block(rec.slice(cut, n))])
                self._learn_rate(raw[skip : cut + 1])
            else:
                self._learn_rate(raw[skip:])
        if self._clock is not None:
            t = self._clock.times(rec.t)
        else:
            t = rec.t
            if self._clock_test is not None:
                t = self._test_stamps(rec.t, self._clock_test.observe(rec.t, rec.gyr1, rec.gyr2))
        sat = (self._sat[0].observe(rec.gyr1), self._sat[1].observe(rec.gyr2))
        return self._process_times(rec, t, sat)

    def _test_stamps(self, stamps: FloatArray, verdict: tuple[FloatArray, int | None]) -> FloatArray:
        """The rows' integration times given the online clock test's ``verdict`` on them (its clock
        times and the row where it found the stamps scattered about a clock, if it did): the stamps
        up to that row, the clock's from the next one on, which the pipeline then keeps."""
        test = self._clock_test
        assert test is not None
        clock, hit = verdict
        if hit is not None:
            self._clock = test.clock
            stamps = stamps.copy()
            stamps[hit + 1 :] = clock[hit + 1 :]
        if test.decided:
            self._clock_test = None
        return stamps

    def _process_times(self, rec: Recording, t: FloatArray, sat: tuple[BoolArray, BoolArray]) -> Result:
        """``process_block`` once the integration times t (N,) s of the rows and their saturated
        gyroscope readings (2 × (N, 3) bool) are known."""
        n = len(rec)
        dt = np.empty(n)
        dt[0] = 1.0 / self.rate_hz if self._prev_t is None else t[0] - self._prev_t
        dt[1:] = np.diff(t)
        if dt[0] > MAX_GAP_S:
            self._restart_orientation()
        gaps = np.flatnonzero(dt[1:] > MAX_GAP_S)
        if gaps.size:  # restart the filters at each gap: process the pieces one after the other
            cut = int(gaps[0]) + 1
            first = self._process_times(rec.slice(0, cut), t[:cut], (sat[0][:cut], sat[1][:cut]))
            second = self._process_times(rec.slice(cut, n), t[cut:], (sat[0][cut:], sat[1][cut:]))
            return _concat([first, second])
        off = self._gyro_off
        widen = False
        if off is not None and not off.decided:
            k = off.observe(t, rec.gyr1, rec.gyr2, rec.acc1, rec.acc2)
            if k is not None and k < n - 1:  # the filters change after row k, as online
                c = k + 1
                first = self._process_times(rec.slice(0, c), t[:c], (sat[0][:c], sat[1][:c]))
                self._widen_gyro_bias()
                second = self._process_times(rec.slice(c, n), t[c:], (sat[0][c:], sat[1][c:]))
                return _concat([first, second])
            widen = k is not None
        rows = np.flatnonzero(sat[0].any(axis=1) | sat[1].any(axis=1))
        if rows.size == 0:
            result = self._integrate(rec, t, dt, np.zeros(n))
        else:
            # a saturated row's rates are rebuilt from the state the rows before it left (as online):
            # the rows between them in one pass, each saturated row on its own
            parts: list[Result] = []
            start = 0
            for k in (int(r) for r in rows):
                if k > start:
                    parts.append(
                        self._integrate(rec.slice(start, k), t[start:k], dt[start:k], np.zeros(k - start))
                    )
                row = rec.slice(k, k + 1)
                tk, dk = float(t[k]), float(dt[k])
                g = self._rebuilt((row.gyr1[0], row.gyr2[0]), (sat[0][k], sat[1][k]), tk, dk)
                if g is not None:
                    row = replace(row, gyr1=g[0][None], gyr2=g[1][None])
                flag = _NOT_REBUILT if g is None else _REBUILT
                parts.append(self._integrate(row, t[k : k + 1], dt[k : k + 1], flag))
                start = k + 1
            if start < n:
                parts.append(self._integrate(rec.slice(start, n), t[start:], dt[start:], np.zeros(n - start)))
            result = _concat(parts)
        if widen:
            self._widen_gyro_bias()
        return result

    def _integrate(self, rec: Recording, t: FloatArray, dt: FloatArray, sat: FloatArray) -> Result:
        """The filters and the compiled stages over rows with no gap inside (t, dt (N,) s; sat (N,)
        1.0 on rows whose rates the hinge rebuilt, already in ``rec``)."""
        n = len(rec)
        dt_o = np.minimum(dt, MAX_GAP_S)
        period = self._known_period()
        b1 = bridge_lost_samples(rec.gyr1, dt, self._prev_gyr[0], period, MAX_GAP_S)
        b2 = bridge_lost_samples(rec.gyr2, dt, self._prev_gyr[1], period, MAX_GAP_S)
        m1, m2 = self._checked_mag((b1, b2), (rec.mag1, rec.mag2), dt_o)
        q1 = self._filters[0].update_batch(b1, rec.acc1, m1, dt_o)
        q2 = self._filters[1].update_batch(b2, rec.acc2, m2, dt_o)
        self._prev_gyr = (rec.gyr1[-1].copy(), rec.gyr2[-1].copy())
        if m1 is not None and m2 is not None:
            mag = (np.all(np.isfinite(m1), axis=1) & np.all(np.isfinite(m2), axis=1)).astype(float)
        else:
            mag = np.zeros(n)
        # the axis and angle stages see the rates the orientation filters integrate: minus their gyro
        # bias estimates (a bias of 0.5-1°/s tilts the axis a gyro sees by about bias / rate)
        bias1, bias2 = self._filters[0].batch_bias, self._filters[1].batch_bias
        g1, g2 = rec.gyr1 - bias1, rec.gyr2 - bias2
        gi = (b1 - bias1, b2 - bias2)

        def rows(s: slice) -> FloatArray:
            return self._run(
                t[s], rec.t[s], g1[s], rec.acc1[s], g2[s], rec.acc2[s], (gi[0][s], gi[1][s]), q1[s], q2[s],
                mag[s], sat[s],
            )  # fmt: skip

        check = self._mag_check
        d = check.drop_row if check is not None and m1 is not None and m2 is not None else -1
        if d < 0:
            out = rows(slice(None))
        else:  # the rows before the drop, then the rest in headings no magnetometer sets
            head = rows(slice(0, d)) if d > 0 else np.empty((0, N_OUT))
            self._forget_north()
            out = np.concatenate([head, rows(slice(d, None))])
        self._prev_t = float(t[-1])
        self._prev_stamp = float(rec.t[-1])
        self._last_q = (q1[-1].copy(), q2[-1].copy())
        return Result(
            t=rec.t.copy(),
            angle_deg=out[:, O_ANGLE].copy(),
            j1=out[:, O_J1 : O_J1 + 3].copy(),
            j2=out[:, O_J2 : O_J2 + 3].copy(),
            axis_spread_deg=out[:, O_SPREAD].copy(),
            converged=out[:, O_CONVERGED] != 0.0,
            q1=q1,
            q2=q2,
            zero_pose_bias_deg=out[:, O_BIAS].copy(),
            summary=self.summary(),
            zero_pending=out[:, O_ZERO_PENDING] != 0.0,
        )


def _make_clock(timestamps: str, period_s: float) -> ArrivalClock | JitterClock | None:
    """The clock that rebuilds sample times for this kind of stamps (None: they are the times)."""
    if timestamps == "arrival":
        return ArrivalClock(period_s)
    if timestamps == "jittered":
        return JitterClock(period_s)
    return None


def pipeline_for(
    recording: Recording, params: PipelineParams | None = None, *, seed: int = 0
) -> KneePipeline:
    """The online pipeline that ``process`` would use for this recording (``recording_params``)."""
    return KneePipeline(recording_params(recording, params), rng=np.random.default_rng(seed))


def recording_params(recording: Recording, params: PipelineParams | None = None) -> PipelineParams:
    """``params`` with what the whole recording says filled in: the rate where not given, and for
    ``timestamps="auto"`` the kind of stamps, judged on all of it (an online pipeline tells bursts
    on its first intervals, and stamps that scatter about a clock as the gyroscopes' evidence comes:
    ``ClockTest``)."""
    p = params or PipelineParams()
    if len(recording) > 1:
        steps = np.diff(recording.t)
        steps = steps[steps <= MAX_GAP_S]
        bursty = steps.size > 0 and is_bursty(steps)
        if p.timestamps == "auto":
            kind = "arrival" if bursty else "sample"
            if kind == "sample" and steps.size > 0:
                period = 1.0 / p.rate_hz if p.rate_hz is not None else float(np.median(steps))
                if stamps_scatter_about_a_clock(recording.t, (recording.gyr1, recording.gyr2), period):
                    kind = "jittered"
            p = replace(p, timestamps=kind)
        if p.rate_hz is None:
            # the median step (as for regular stamps) unless the stamps come in bursts
            p = replace(p, rate_hz=1.0 / nominal_period(steps) if bursty else recording.rate_hz)
    return p


def process(
    recording: Recording,
    params: PipelineParams | None = None,
    *,
    seed: int = 0,
    chunk_size: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> Result:
    """Run the pipeline over a whole recording (batch); same numbers as ``update`` per sample.

    Args:
        chunk_size: rows per compiled pass (0: all at once); results do not depend on it.
        progress: called with (rows done, rows total) after each chunk.
    """
    n = len(recording)
    if n == 0:
        raise ValueError("the recording has no samples")
    pipe = pipeline_for(recording, params, seed=seed)
    step = n if chunk_size <= 0 else chunk_size
    parts = []
    for start in range(0, n, step):
        parts.append(pipe.process_block(recording.slice(start, min(n, start + step))))
        if progress is not None:
            progress(min(n, start + step), n)
    return parts[0] if len(parts) == 1 else _concat(parts)


def _concat(parts: list[Result]) -> Result:
    """Consecutive Results as one (the last one's summary)."""
    return Result(
        t=np.concatenate([p.t for p in parts]),
        angle_deg=np.concatenate([p.angle_deg for p in parts]),
        j1=np.concatenate([p.j1 for p in parts]),
        j2=np.concatenate([p.j2 for p in parts]),
        axis_spread_deg=np.concatenate([p.axis_spread_deg for p in parts]),
        converged=np.concatenate([p.converged for p in parts]),
        q1=np.concatenate([p.q1 for p in parts]),
        q2=np.concatenate([p.q2 for p in parts]),
        zero_pose_bias_deg=np.concatenate([p.zero_pose_bias_deg for p in parts]),
        summary=parts[-1].summary,
        zero_pending=np.concatenate([p.zero_pending for p in parts]),
    )
