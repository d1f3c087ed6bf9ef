"""The serial line protocol: one checksummed text line per sample pair (see docs/serial-protocol.md).

A line is the recording CSV row (``pipeline.recording.CSV_COLUMNS`` order, 19 fields, or the 13 fields of
``CSV_COLUMNS_6D``) followed by ``*HH``: two hex digits, the XOR of every byte before the ``*`` (as in
NMEA 0183). A sensor's three magnetometer fields may be empty when it has no new reading. Lines starting
with ``#`` are comments (boot messages, a CSV header) and are counted, not parsed.

``LineParser.feed`` takes raw bytes in any fragmentation and returns the good samples; everything else
(garbage, partial lines, bad checksums, wrong field counts, unparsable or non-finite numbers, absurd
values, a line missing one sensor's readings, time going backwards, over-long lines) is counted and
skipped. It never raises on input.

Time: a small step back (a repeated or reordered line) is dropped as ``out_of_order``; a step back of
more than ``RESET_S`` is the bridge's clock restarting (a reboot), so later times are shifted to continue
the stream (``time_resets``) instead of rejecting everything until the new clock passes the old one. A
step forward of more than ``GAP_S`` is a gap: kept, counted (``gaps``) and reported as a ``gap`` event
(``events``), like a clock reset. Values at a sensor's full-scale rails (±2000 °/s, ±16 g) are kept but
counted (``saturated``); beyond any sensor's range they are rejected (``out_of_range``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.recording import Sample

MAX_LINE_BYTES = 1024
N_FIELDS_9D = 19
N_FIELDS_6D = 13
GAP_S = 0.25
RESET_S = 1.0
DEFAULT_DT_S = 0.01
MIN_DT_S = 1e-4  # the step used after a clock reset is at least this (and float64 resolves it up to MAX_T_S)
MAX_T_S = 1e9
# Plausibility, per component: beyond these no MEMS IMU on a leg reports real motion.
GYR_LIMIT_RAD_S = 35.0  # ≈ 2000 °/s, the largest common gyroscope range (pipeline.recording agrees)
ACC_LIMIT_M_S2 = 16 * 9.81 * 1.05  # 16 g range plus calibration slack
MAG_LIMIT_UT = 5000.0  # AK8963-class full scale is ±4912 µT; earth is 25-65 µT
GYR_RAIL_RAD_S = 34.8  # within 0.5 % of 2000 °/s: saturated
ACC_RAIL_M_S2 = 16 * 9.81 * 0.995


class LineError(ValueError):
    """A line that is not a valid sample; ``kind`` is the counter it is tallied under."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def checksum(payload: bytes) -> int:
    """XOR of all bytes of ``payload`` (the part of the line before ``*``)."""
    c = 0
    for b in payload:
        c ^= b
    return c


def format_line(values: list[float | None]) -> bytes:
    """Encode one sample line (what a bridge sends): ``None`` and NaN become empty fields."""

    def fmt(v: float | None) -> str:
        return "" if v is None or math.isnan(v) else repr(float(v))

    payload = ",".join(fmt(v) for v in values).encode("ascii")
    return payload + b"*%02X\r\n" % checksum(payload)


def _vec(parts: list[str], i: int, *, optional: bool, sensor: int) -> np.ndarray | None:
    fields = parts[i : i + 3]
    if all(f.strip() == "" for f in fields):
        if optional:
            return None
        raise LineError(f"sensor{sensor}_missing", f"fields {i + 1}-{i + 3}: sensor {sensor} sent nothing")
    try:
        v = np.array([float(f) for f in fields], dtype=np.float64)
    except ValueError as err:
        raise LineError("bad_number", f"field {i + 1}: {err}") from err
    if not np.all(np.isfinite(v)):
        raise LineError("non_finite", f"fields {i + 1}-{i + 3} are not finite: {fields}")
    return v


def parse_line(line: bytes) -> Sample:
    """Parse one line (without its terminator) into a Sample, or raise LineError."""
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        raise LineError("garbage", "no *HH checksum at the end of the line")
    try:
        expected = int(line[star + 1 :], 16)
    except ValueError as err:
        raise LineError("garbage", f"checksum {line[star + 1 :]!r} is not hex") from err
    payload = line[:star]
    if checksum(payload) != expected:
        raise LineError("bad_checksum", f"checksum {expected:02X} != {checksum(payload):02X}")
    try:
        text = payload.decode("ascii")
    except UnicodeDecodeError as err:
        raise LineError("garbage", "non-ASCII bytes") from err
    parts = text.split(",")
    if len(parts) == N_FIELDS_9D:
        offsets = {"gyr1": 1, "acc1": 4, "mag1": 7, "gyr2": 10, "acc2": 13, "mag2": 16}
    elif len(parts) == N_FIELDS_6D:
        offsets = {"gyr1": 1, "acc1": 4, "gyr2": 7, "acc2": 10}
    else:
        raise LineError("bad_field_count", f"{len(parts)} fields, expected {N_FIELDS_9D} or {N_FIELDS_6D}")
    try:
        t = float(parts[0])
    except ValueError as err:
        raise LineError("bad_number", f"field 1 (t): {err}") from err
    if not math.isfinite(t):
        raise LineError("non_finite", f"t is {parts[0]!r}")
    if abs(t) > MAX_T_S:
        raise LineError("out_of_range", f"t = {t!r} beyond ±{MAX_T_S:g} s")
    vecs = {k: _vec(parts, i, optional=k.startswith("mag"), sensor=int(k[-1])) for k, i in offsets.items()}
    gyr1, acc1, gyr2, acc2 = vecs["gyr1"], vecs["acc1"], vecs["gyr2"], vecs["acc2"]
    assert gyr1 is not None and acc1 is not None and gyr2 is not None and acc2 is not None
    for name, v in vecs.items():
        limit = {"g": GYR_LIMIT_RAD_S, "a": ACC_LIMIT_M_S2, "m": MAG_LIMIT_UT}[name[0]]
        if v is not None and np.abs(v).max() > limit:
            raise LineError("out_of_range", f"{name} = {v.tolist()} beyond ±{limit:g}")
    return Sample(
        t=t, gyr1=gyr1, acc1=acc1, mag1=vecs.get("mag1"), gyr2=gyr2, acc2=acc2, mag2=vecs.get("mag2")
    )


@dataclass
class LineParser:
    """Splits a byte stream into lines and parses them; counts every kind of bad input."""

    counters: dict[str, int] = field(
        default_factory=lambda: {
            "lines_ok": 0,
            "comments": 0,
            "garbage": 0,
            "bad_checksum": 0,
            "bad_field_count": 0,
            "bad_number": 0,
            "non_finite": 0,
            "out_of_order": 0,
            "overlong": 0,
            "partial": 0,
            "out_of_range": 0,
            "sensor1_missing": 0,
            "sensor2_missing": 0,
            "saturated": 0,
            "gaps": 0,
            "time_resets": 0,
        }
    )
    events: list[tuple[str, dict[str, float]]] = field(default_factory=list)
    """``gap`` / ``time_reset`` events (times in the stream's clock), for the caller to drain."""
    _buf: bytearray = field(default_factory=bytearray)
    _last_t: float = -math.inf  # last accepted time, in the output (shifted) clock
    _offset: float = 0.0  # added to the bridge's times after a clock reset
    _dt: float = DEFAULT_DT_S  # last positive time step, used to place the first sample after a reset
    _resync: bool = True

    def resync(self) -> None:
        """Forget any buffered fragment and drop bytes up to the next newline (after a (re)connect)."""
        if self._buf:
            self.counters["partial"] += 1
        self._buf.clear()
        self._resync = True

    def feed(self, data: bytes) -> list[Sample]:
        out: list[Sample] = []
        self._buf.extend(data)
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                if len(self._buf) > MAX_LINE_BYTES:
                    self.counters["overlong"] += 1
                    self._buf.clear()
                    self._resync = True
                break
            raw = bytes(self._buf[:nl]).rstrip(b"\r")
            del self._buf[: nl + 1]
            if self._resync:
                # The first line after connecting may be the tail of a line sent before we listened.
                self._resync = False
                if raw and not raw.startswith(b"#"):
                    try:
                        sample = parse_line(raw)
                    except LineError:
                        self.counters["partial"] += 1
                        continue
                    self._accept(sample, out)
                    continue
            self._handle(raw, out)
        return out

    def _handle(self, raw: bytes, out: list[Sample]) -> None:
        if not raw.strip():
            return
        if raw.startswith(b"#") or raw.startswith(b"t,"):
            self.counters["comments"] += 1
            return
        if len(raw) > MAX_LINE_BYTES:
            self.counters["overlong"] += 1
            return
        try:
            sample = parse_line(raw)
        except LineError as err:
            self.counters[err.kind] += 1
            return
        self._accept(sample, out)

    def _accept(self, sample: Sample, out: list[Sample]) -> None:
        t = sample.t + self._offset
        if math.isfinite(self._last_t):
            dt = t - self._last_t
            if dt <= -RESET_S:
                self._offset += self._last_t + self._dt - t
                self.counters["time_resets"] += 1
                self.events.append(("time_reset", {"from_t": self._last_t, "sender_t": sample.t}))
                t = self._last_t + self._dt
            elif dt <= 0:
                self.counters["out_of_order"] += 1
                return
            elif dt > GAP_S:
                self.counters["gaps"] += 1
                self.events.append(("gap", {"from_t": self._last_t, "to_t": t, "gap_s": dt}))
            else:
                self._dt = max(dt, MIN_DT_S)
        if t != sample.t:
            sample = dataclasses.replace(sample, t=t)
        if (
            np.abs(sample.gyr1).max() >= GYR_RAIL_RAD_S
            or np.abs(sample.gyr2).max() >= GYR_RAIL_RAD_S
            or (np.abs(sample.acc1).max() >= ACC_RAIL_M_S2 or np.abs(sample.acc2).max() >= ACC_RAIL_M_S2)
        ):
            self.counters["saturated"] += 1
        self._last_t = t
        self.counters["lines_ok"] += 1
        out.append(sample)

    def drain_events(self) -> list[tuple[str, dict[str, float]]]:
        out, self.events = self.events, []
        return out
