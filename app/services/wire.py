"""What goes over the WebSocket: the binary layouts of docs/websocket.md and their JSON equivalents.

Binary messages are little-endian. Every one starts with an 8-byte header: a 4-byte ASCII tag and a
uint32 record count. ``KTA1`` (angle batch): ``count`` records of ``FRAME_DTYPE`` (184 bytes each, all
float64 fields 8-byte aligned). ``KTP1`` (particle cloud): a float64 session time ``t``, then ``count``
records of ``PARTICLE_DTYPE`` (float32 j1 xyz, j2 xyz, weight; 28 bytes). Status and event messages are
always JSON text, in either format.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import orjson

FRAME_DTYPE = np.dtype(
    [
        ("t", "<f8"),  # session time, s (the sample's own clock)
        ("t_wall", "<f8"),  # wall-clock arrival of the sample at the server, s since the Unix epoch
        ("angle_deg", "<f8"),  # knee flexion, +flexion, zero-pose bias applied; NaN before the first estimate
        ("j1", "<f8", (3,)),  # knee axis, sensor-1 (thigh) frame, unit vector
        ("j2", "<f8", (3,)),  # knee axis, sensor-2 (shank) frame, unit vector
        ("axis_spread_deg", "<f8"),
        ("rom_min_deg", "<f8"),
        ("rom_max_deg", "<f8"),
        ("zero_pose_bias_deg", "<f8"),
        ("q1", "<f8", (4,)),  # q_earth_sensor1, wxyz
        ("q2", "<f8", (4,)),  # q_earth_sensor2, wxyz
        ("index", "<u4"),  # sample number in the session, from 0 (gaps mean dropped frames)
        ("reps", "<u4"),
        ("flags", "<u4"),  # bit 0: converged, bit 1: still, bit 2: zero pending (after a slip)
        ("reserved", "<u4"),
    ]
)
assert FRAME_DTYPE.itemsize == 184

PARTICLE_DTYPE = np.dtype([("j1", "<f4", (3,)), ("j2", "<f4", (3,)), ("weight", "<f4")])
assert PARTICLE_DTYPE.itemsize == 28

TAG_ANGLES = b"KTA1"
TAG_PARTICLES = b"KTP1"
FLAG_CONVERGED = 1
FLAG_STILL = 2
FLAG_ZERO_PENDING = 4  # the axis re-initialised and the zero is not yet re-anchored
_HEADER = struct.Struct("<4sI")


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else x


def encode_angles(records: np.ndarray) -> bytes:
    """Binary ``KTA1`` message for a (N,) ``FRAME_DTYPE`` array."""
    return _HEADER.pack(TAG_ANGLES, len(records)) + records.astype(FRAME_DTYPE, copy=False).tobytes()


def decode_angles(data: bytes) -> np.ndarray:
    tag, n = _HEADER.unpack_from(data)
    if tag != TAG_ANGLES:
        raise ValueError(f"not an angle batch: tag {tag!r}")
    return np.frombuffer(data, dtype=FRAME_DTYPE, count=n, offset=_HEADER.size)


def angles_json(records: np.ndarray) -> list[str]:
    """One ``{"type": "angle", ...}`` text message per record (NaN becomes null)."""
    out = []
    for r in records.tolist():
        t, t_wall, angle, j1, j2, spread, rmin, rmax, bias, q1, q2, index, reps, flags, _ = r
        msg = {
            "type": "angle",
            "t": t,
            "t_wall": t_wall,
            "index": index,
            "angle_deg": _num(angle),
            "j1": j1.tolist(),
            "j2": j2.tolist(),
            "axis_spread_deg": _num(spread),
            "converged": bool(flags & FLAG_CONVERGED),
            "still": bool(flags & FLAG_STILL),
            "zero_pending": bool(flags & FLAG_ZERO_PENDING),
            "rom_min_deg": _num(rmin),
            "rom_max_deg": _num(rmax),
            "reps": reps,
            "zero_pose_bias_deg": _num(bias),
            "q1": q1.tolist(),
            "q2": q2.tolist(),
        }
        out.append(orjson.dumps(msg).decode())
    return out


def encode_particles(t: float, particles: np.ndarray) -> bytes:
    """Binary ``KTP1`` message: header, float64 t, (M,) ``PARTICLE_DTYPE`` records."""
    body = particles.astype(PARTICLE_DTYPE, copy=False).tobytes()
    return _HEADER.pack(TAG_PARTICLES, len(particles)) + struct.pack("<d", t) + body


def decode_particles(data: bytes) -> tuple[float, np.ndarray]:
    tag, n = _HEADER.unpack_from(data)
    if tag != TAG_PARTICLES:
        raise ValueError(f"not a particle cloud: tag {tag!r}")
    (t,) = struct.unpack_from("<d", data, _HEADER.size)
    return t, np.frombuffer(data, dtype=PARTICLE_DTYPE, count=n, offset=_HEADER.size + 8)


def particles_json(t: float, particles: np.ndarray) -> str:
    return orjson.dumps(
        {
            "type": "particles",
            "t": t,
            "j1": particles["j1"].astype(np.float64).tolist(),
            "j2": particles["j2"].astype(np.float64).tolist(),
            "weight": particles["weight"].astype(np.float64).tolist(),
        }
    ).decode()


def json_text(msg: dict[str, Any]) -> str:
    """A status/event/error message as JSON text (NaN becomes null)."""
    return orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY).decode()
