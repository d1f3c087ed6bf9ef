"""The pipeline host: runs the sessions' sources and pipelines, in a worker process or a thread.

Pure-Python pipeline work holds the GIL, so by default each host is a separate process (see
``app.services.sessions``); ``KNEE_WORKER_PROCESSES=0`` runs one host in a thread of the server instead.
A host serves any number of sessions in one loop: every ``TICK_S`` it polls each session's source, feeds
the samples through its ``KneePipeline`` and batches what comes out. It talks to the server only
through two queues (``queue.Queue`` or ``multiprocessing.Queue``, same API):

commands in: ``("start", sid, spec)``, ``("stop", sid)``, ``("zero_pose", sid, request_id)``,
``("shutdown",)``.

results out, one list of messages per tick:
``("frames", sid, bytes)`` (``wire.FRAME_DTYPE`` records), ``("particles", sid, t, bytes)``,
``("event", sid, t, kind, detail)``, ``("status", sid, counters, storage)``, ``("started", sid, info)``,
``("ended", sid, status, summary, reason)`` with status "stopped", "completed" or "failed",
``("reply", request_id, ok, value)``, ``("store_error", sid | None, reason, dropped_samples)``.

Raw samples do not go to the server: the host stores them itself (``app.services.storage``), in ≤ 1 s
chunks: every ``STORE_PERIOD_S`` it closes every session's open chunk and writes them all in one
transaction, before it hands over the tick's results. ``storage`` in the status message:
``stored_samples``, ``lag_s`` (now minus the arrival of the newest stored sample: what a crash now
would lose) and ``lag_max_s`` (the largest lag just before a write, since the session started).

A failing session (its source or pipeline raises) ends as "failed" with the reason; the others go on.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import queue
import signal
import time
import traceback
from typing import Any, Protocol

import numpy as np

from app.crud import ChunkRow
from app.services import wire
from app.services.sources import IteratorSource, ReplaySource, SerialSource, Source
from app.services.storage import ChunkStore

TICK_S = 0.01
FRAME_FLUSH_S = 0.04  # angle batches at 25 Hz
PARTICLE_PERIOD_S = 0.1  # particle clouds at 10 Hz
STATUS_PERIOD_S = 1.0
CHUNK_MAX_SPAN_S = 1.0  # a raw chunk covers at most 1 s of samples ...
STORE_PERIOD_S = 0.25  # ... and every session's open chunk is stored 4 times a second, all in one
# transaction per host: a crash loses ~0.25 s plus the host's own backlog (BENCHMARKS.md "Load": 0.5 s
# left a worst case of 0.86 s at 20 sessions x 5 viewers on 2 saturated cores)
MAX_PARTICLES = 256
MAX_SAMPLES_PER_POLL = 500  # a fast replay yields the loop to the other sessions this often
_NAN3 = np.full(3, np.nan)


class QueueLike(Protocol):
    def put(self, item: Any) -> None: ...

    def get(self, block: bool = True, timeout: float | None = None) -> Any: ...


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(float(x)) else None
    return x


def sensor_notes(summary: Any) -> str | None:
    """The summary's notes on the sensors, one line each ("magnetometers: ...", "gyro offsets: ...",
    "timestamps: ...", "gyro range: ..."), or None when it has none."""
    notes = (
        ("magnetometers", summary.magnetometer),
        ("gyro offsets", summary.gyro_offset),
        ("timestamps", summary.timestamps),
        ("gyro range", summary.gyro_range),
    )
    lines = [f"{label}: {text}" for label, text in notes if text]
    return "\n".join(lines) or None


def summary_fields(summary: Any) -> dict[str, Any]:
    """``pipeline.Summary`` as the session columns it fills (NaN → None, arrays → lists)."""
    return {
        "n_samples": int(summary.n_samples),
        "duration_s": _finite_or_none(float(summary.duration_s)),
        "rom_min_deg": _finite_or_none(float(summary.rom_min_deg)),
        "rom_max_deg": _finite_or_none(float(summary.rom_max_deg)),
        "rom_range_deg": _finite_or_none(float(summary.rom_range_deg)),
        "reps": int(summary.reps),
        "rep_rom_deg": [float(x) for x in summary.rep_rom_deg],
        "zero_pose_bias_deg": _finite_or_none(float(summary.zero_pose_bias_deg)),
        "j1": [float(x) for x in np.asarray(summary.j1)],
        "j2": [float(x) for x in np.asarray(summary.j2)],
        "axis_spread_deg": _finite_or_none(float(summary.axis_spread_deg)),
        "reinitialisations": int(summary.reinitialisations),
        "sensor_notes": sensor_notes(summary),
    }


def build_params(overrides: dict[str, Any]) -> Any:
    """``pipeline.PipelineParams`` with ``overrides`` by field name; a dict value overrides a nested
    params dataclass field by field. Raises TypeError/ValueError (with the field named) on bad input."""
    from pipeline import PipelineParams

    defaults = PipelineParams()
    names = {f.name for f in dataclasses.fields(PipelineParams)}
    kwargs: dict[str, Any] = {}
    for key, value in overrides.items():
        if key not in names:
            raise ValueError(f"params: unknown pipeline parameter {key!r}; known: {sorted(names)}")
        current = getattr(defaults, key)
        if dataclasses.is_dataclass(current) and not isinstance(current, type):
            if not isinstance(value, dict):
                raise ValueError(f"params.{key} must be an object, got {value!r}")
            try:
                kwargs[key] = dataclasses.replace(current, **value)
            except TypeError as err:
                raise ValueError(f"params.{key}: {err}") from err
        else:
            kwargs[key] = value
    try:
        return PipelineParams(**kwargs)
    except TypeError as err:
        raise ValueError(f"params: {err}") from err


def params_json(params: Any) -> dict[str, Any]:
    return {k: _jsonable(v) for k, v in dataclasses.asdict(params).items()}


def build_source(spec: dict[str, Any], exercise: str, *, default_seed: int | None = None) -> Source:
    """The source a session's ``source`` spec describes (validated by the API before it gets here).

    A simulator without its own seed takes ``default_seed`` (the session's), so a session can be
    replayed exactly from what is stored.
    """
    kind = spec.get("kind")
    if kind == "simulator":
        from pipeline.simulate import LiveSimulator, SimParams

        sim_exercise = exercise.replace(
            "-", "_"
        )  # the API's "knee-extension" is the simulator's "knee_extension"
        params = SimParams(exercise=sim_exercise, rate_hz=float(spec.get("rate_hz", 100.0)))  # type: ignore[arg-type]
        seed = spec.get("seed")
        sim = LiveSimulator(params, rng=np.random.default_rng(seed if seed is not None else default_seed))
        return IteratorSource(
            iter(sim), kind="simulator", realtime=True, rate_hz=params.rate_hz, timestamps="sample"
        )
    if kind == "replay":
        from pipeline.recording import read_csv

        return ReplaySource(read_csv(spec["path"]), realtime=bool(spec.get("realtime", False)))
    if kind == "serial":
        return SerialSource(str(spec["url"]), baudrate=int(spec.get("baudrate", 115200)))
    raise ValueError(f"unknown source kind {kind!r}")


class LiveSession:
    """One session inside a host: source → pipeline → batched frames, chunks, events."""

    def __init__(self, sid: int, spec: dict[str, Any], out: list[Any], store: ChunkStore) -> None:
        from pipeline import KneePipeline

        self.sid = sid
        self.out = out
        self.store = store
        seed = spec.get("seed")
        self.seed = int(seed) if seed is not None else int(np.random.default_rng().integers(2**31))
        params = build_params(spec.get("params", {}))  # before the source: a bad value opens no port
        self.source = build_source(spec["source"], spec.get("exercise", "free"), default_seed=self.seed)
        if params.rate_hz is None and self.source.rate_hz is not None:
            # the orientation filters' time constants are set for the nominal rate: the source's own
            params = dataclasses.replace(params, rate_hz=float(self.source.rate_hz))
        if params.timestamps == "auto":
            params = dataclasses.replace(params, timestamps=self.source.timestamps)
        self.params = params_json(params)
        self.pipe = KneePipeline(params, rng=np.random.default_rng(self.seed))
        self.index = 0
        self.frames: list[tuple[Any, ...]] = []
        self.last_t = math.nan
        self.raw: list[np.ndarray] = []
        self.raw_t: list[float] = []
        self.raw_wall_last = math.nan
        self.angle: list[tuple[float, float]] = []
        self.first_wall = math.nan  # arrival of the session's first sample
        self.stored_wall = math.nan  # arrival of its newest stored sample
        self.stored_samples = 0
        self.storage_lag_max = 0.0
        self.chunk_seq = 0
        self.chunk_has_mag = False
        now = time.time()
        self.last_frames = now
        self.last_particles = now
        self.last_status = now

    def step(self, now: float) -> bool:
        """Process what the source has; returns True when the source is exhausted."""
        for kind, detail in self.source.drain_events():
            self.out.append(
                ("event", self.sid, self.last_t if math.isfinite(self.last_t) else None, kind, detail)
            )
        for t_wall, s in self.source.poll(MAX_SAMPLES_PER_POLL):
            self._one(t_wall, s)
        if self.frames and now - self.last_frames >= FRAME_FLUSH_S:
            self.flush_frames(now)
        if self.index and now - self.last_particles >= PARTICLE_PERIOD_S:
            self.send_particles(now)
        if now - self.last_status >= STATUS_PERIOD_S:
            self.send_status(now)
        return self.source.finished

    def _one(self, t_wall: float, s: Any) -> None:
        if self.raw_t and s.t - self.raw_t[0] >= CHUNK_MAX_SPAN_S:
            self.flush_chunk()
        f = self.pipe.update(s)
        self.last_t = s.t
        flags = (
            (wire.FLAG_CONVERGED if f.converged else 0)
            | (wire.FLAG_STILL if f.still else 0)
            | (wire.FLAG_ZERO_PENDING if f.zero_pending else 0)
        )
        self.frames.append(
            (
                f.t, t_wall, f.angle_deg, f.j1, f.j2, f.axis_spread_deg, f.rom_min_deg, f.rom_max_deg,
                f.zero_pose_bias_deg, f.q1, f.q2, self.index, f.reps, flags, 0,
            )
        )  # fmt: skip
        self.index += 1
        has_mag = s.mag1 is not None or s.mag2 is not None
        self.chunk_has_mag |= has_mag
        self.raw.append(
            np.concatenate(
                (
                    s.gyr1,
                    s.acc1,
                    _NAN3 if s.mag1 is None else s.mag1,
                    s.gyr2,
                    s.acc2,
                    _NAN3 if s.mag2 is None else s.mag2,
                )
            )
        )
        self.raw_t.append(s.t)
        self.raw_wall_last = t_wall
        if math.isnan(self.first_wall):
            self.first_wall = t_wall
        self.angle.append((f.angle_deg, f.axis_spread_deg))
        for ev in f.events:
            self.out.append(("event", self.sid, f.t, str(ev), {"angle_deg": _finite_or_none(f.angle_deg)}))

    def flush_frames(self, now: float) -> None:
        if self.frames:
            arr = np.array(self.frames, dtype=wire.FRAME_DTYPE)
            self.out.append(("frames", self.sid, arr.tobytes()))
            self.frames = []
        self.last_frames = now

    def flush_chunk(self) -> None:
        """Close the open chunk (if any) and queue it in the host's store."""
        if self.raw_t:
            t = np.asarray(self.raw_t, dtype="<f8")
            data = np.asarray(self.raw, dtype="<f4")
            angle = np.asarray(self.angle, dtype="<f4")
            chunk = ChunkRow(
                session_id=self.sid,
                seq=self.chunk_seq,
                t0=float(t[0]),
                count=len(t),
                raw=t.tobytes() + data.tobytes(),
                angle=angle.tobytes(),
                has_mag=self.chunk_has_mag,
            )
            self.store.add(chunk, self.raw_wall_last)
            self.chunk_seq += 1
            self.raw, self.raw_t, self.angle = [], [], []
            self.chunk_has_mag = False

    def send_particles(self, now: float) -> None:
        cloud = self.pipe.particle_cloud(max_count=MAX_PARTICLES)
        m = len(cloud.weight)
        arr = np.zeros(m, dtype=wire.PARTICLE_DTYPE)
        arr["j1"], arr["j2"], arr["weight"] = cloud.j1, cloud.j2, cloud.weight
        self.out.append(("particles", self.sid, self.last_t, arr.tobytes()))
        self.last_particles = now

    def stored(self, t_wall_last: float, count: int, now: float) -> None:
        """Chunks up to the sample that arrived at ``t_wall_last`` are committed (``count`` samples)."""
        since = self.stored_wall if math.isfinite(self.stored_wall) else self.first_wall
        if math.isfinite(since):
            self.storage_lag_max = max(self.storage_lag_max, now - since)
        self.stored_wall = t_wall_last if math.isnan(self.stored_wall) else max(t_wall_last, self.stored_wall)
        self.stored_samples += count

    def storage_status(self, now: float) -> dict[str, Any]:
        since = self.stored_wall if math.isfinite(self.stored_wall) else self.first_wall
        unstored = self.index > self.stored_samples
        return {
            "stored_samples": self.stored_samples,
            "lag_s": max(0.0, now - since) if unstored and math.isfinite(since) else 0.0,
            "lag_max_s": self.storage_lag_max,
        }

    def send_status(self, now: float) -> None:
        counters = {"samples": self.index, **self.source.counters()}
        self.out.append(("status", self.sid, counters, self.storage_status(now)))
        self.last_status = now

    def finish(self) -> dict[str, Any]:
        """Flush everything and return the summary fields (closes the source)."""
        now = time.time()
        self.source.close()
        self.flush_frames(now)
        self.flush_chunk()
        self.send_status(now)
        return summary_fields(self.pipe.summary())

    def close_quietly(self) -> None:
        # Already failing: the first error is the one reported.
        with contextlib.suppress(Exception):
            self.source.close()


def _jsonable(v: Any) -> Any:
    if isinstance(v, float | int | str | bool) or v is None:
        return v
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, tuple | list):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def _reason(err: BaseException) -> str:
    tb = traceback.extract_tb(err.__traceback__)
    where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return f"{type(err).__name__}: {err}{where}"


def run_host(
    commands: QueueLike, results: QueueLike, store: ChunkStore, *, parent_pid: int | None = None
) -> None:
    """The host loop; returns on ``("shutdown",)``, or once ``parent_pid`` is no longer our parent, after
    ending every session as "stopped". ``store`` writes the sessions' chunks."""
    sessions: dict[int, LiveSession] = {}
    next_tick = time.monotonic()
    running = True
    out: list[Any] = []  # shared with every LiveSession; handed over (copied) and cleared each tick
    last_parent_check = last_store = time.time()
    while running:
        # Commands first, waiting at most until the next tick.
        while True:
            timeout = max(0.0, next_tick - time.monotonic())
            try:
                cmd = commands.get(timeout=timeout) if timeout > 0 else commands.get(block=False)
            except queue.Empty:
                break
            running = _command(cmd, sessions, out, store)
            if not running:
                break
        next_tick = max(next_tick + TICK_S, time.monotonic())
        now = time.time()
        if parent_pid is not None and now - last_parent_check > 1.0:
            last_parent_check = now
            if os.getppid() != parent_pid:
                break
        for sid, live in list(sessions.items()):
            try:
                finished = live.step(now)
                if finished:
                    out.append(("ended", sid, "completed", live.finish(), None))
                    del sessions[sid]
            except Exception as err:
                _fail(live, err, out)
                del sessions[sid]
        if now - last_store >= STORE_PERIOD_S:
            last_store = now
            for live in sessions.values():
                live.flush_chunk()
        _store(store, sessions, out)
        if out:
            results.put(list(out))
            out.clear()
    for sid, live in sessions.items():
        try:
            out.append(("ended", sid, "stopped", live.finish(), None))
        except Exception as err:
            _fail(live, err, out)
    _store(store, sessions, out)
    results.put(list(out))


def _store(store: ChunkStore, sessions: dict[int, LiveSession], out: list[Any]) -> None:
    """Commit the tick's chunks before its results leave (so "ended" follows its last chunk)."""
    now = time.time()
    for sid, (t_wall, count) in store.flush(out, now=now).items():
        live = sessions.get(sid)
        if live is not None:
            live.stored(t_wall, count, now)


def _fail(live: LiveSession, err: BaseException, out: list[Any]) -> None:
    live.close_quietly()
    try:
        summary = summary_fields(live.pipe.summary())
    except Exception:
        summary = {}
    out.append(("ended", live.sid, "failed", summary, _reason(err)))


def _command(
    cmd: tuple[Any, ...], sessions: dict[int, LiveSession], out: list[Any], store: ChunkStore
) -> bool:
    op = cmd[0]
    if op == "shutdown":
        return False
    if op == "start":
        sid, spec = cmd[1], cmd[2]
        try:
            live = LiveSession(sid, spec, out, store)
        except Exception as err:
            out.append(("ended", sid, "failed", {}, _reason(err)))
            return True
        sessions[sid] = live
        out.append(("started", sid, {"seed": live.seed, "params": live.params}))
    elif op == "stop":
        live_or_none = sessions.pop(cmd[1], None)
        if live_or_none is not None:
            try:
                out.append(("ended", cmd[1], "stopped", live_or_none.finish(), None))
            except Exception as err:
                _fail(live_or_none, err, out)
    elif op == "zero_pose":
        sid, req = cmd[1], cmd[2]
        target = sessions.get(sid)
        if target is None:
            out.append(("reply", req, False, f"session {sid} is not running on this host"))
        else:
            try:
                out.append(("reply", req, True, float(target.pipe.set_zero_pose())))
            except Exception as err:
                out.append(("reply", req, False, _reason(err)))
    return True


def host_process_main(commands: QueueLike, results: QueueLike, database_url: str) -> None:
    """Entry point of a host process (spawned); warms the pipeline up before the first session and
    stores chunks through its own engine on ``database_url``."""
    # Ctrl-C / SIGTERM reach the whole process group; the server stops its hosts itself ("shutdown"),
    # after stopping their sessions cleanly, so a host ignores them. It exits if the server vanishes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        import pipeline  # noqa: F401  (import cost paid now, not at the first session)
    finally:
        results.put([("ready",)])
    from app.core.db import make_engine

    run_host(commands, results, ChunkStore(lambda: make_engine(database_url)), parent_pid=os.getppid())
