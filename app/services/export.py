"""Session exports streamed from the stored chunks (never the whole session in memory).

CSV: the recording CSV contract (``pipeline.recording.CSV_COLUMNS``, or ``CSV_COLUMNS_6D`` when the
session never had a magnetometer reading) plus ``angle_deg`` and ``axis_spread_deg``, readable with
``pipeline.recording.read_csv_with_extra``. ``t`` is written in float64 shortest round-trip form, the
sensor channels in the shortest form that round-trips their stored float32 value, so an uploaded file
whose values have at most 6 significant digits comes back exactly; NaN is an empty cell.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import orjson
from sqlalchemy.engine import Engine
from sqlmodel import Session

from app import crud
from app.models import AngleChunk, SampleChunk, SessionEventPublic, SessionPublic
from pipeline.recording import CSV_COLUMNS, CSV_COLUMNS_6D

N_CHANNELS = 18
MAG_COLUMNS = [6, 7, 8, 15, 16, 17]  # mag1_xyz, mag2_xyz within the 18 channels
ANGLE_COLUMNS = ("angle_deg", "axis_spread_deg")


def decode_raw(chunk: SampleChunk) -> tuple[np.ndarray, np.ndarray]:
    """``(t (count,) float64 s, data (count, 18) float32)`` of a raw chunk."""
    n = chunk.count
    t = np.frombuffer(chunk.data, dtype="<f8", count=n)
    data = np.frombuffer(chunk.data, dtype="<f4", count=n * N_CHANNELS, offset=8 * n).reshape(n, N_CHANNELS)
    return t, data


def decode_angle(chunk: AngleChunk | None, n: int) -> np.ndarray:
    """``(count, 2) float32``: angle_deg, axis_spread_deg (NaN when the angle chunk is missing)."""
    if chunk is None:
        return np.full((n, 2), np.nan, dtype=np.float32)
    return np.frombuffer(chunk.data, dtype="<f4", count=n * 2).reshape(n, 2)


def _cells(values: np.ndarray) -> np.ndarray:
    s = values.astype(str)
    s[np.isnan(values)] = ""
    return s


def iter_csv(engine: Engine, session_id: int, *, has_mag: bool) -> Iterator[str]:
    header = [*(CSV_COLUMNS if has_mag else CSV_COLUMNS_6D), *ANGLE_COLUMNS]
    yield ",".join(header) + "\n"
    keep = list(range(N_CHANNELS)) if has_mag else [c for c in range(N_CHANNELS) if c not in MAG_COLUMNS]
    with Session(engine) as db:
        for raw, angle in crud.iter_chunk_pairs(db, session_id):
            t, data = decode_raw(raw)
            ang = decode_angle(angle, raw.count)
            cols = [_cells(t)] + [_cells(data[:, c]) for c in keep] + [_cells(ang[:, 0]), _cells(ang[:, 1])]
            yield "".join(",".join(row) + "\n" for row in zip(*cols, strict=True))


def iter_json(engine: Engine, session_id: int) -> Iterator[bytes]:
    """``{"session": {...}, "events": [...], "series": {"columns": [...], "rows": [[...], ...]}}``."""
    with Session(engine) as db:
        row = crud.get_session(db, session_id)
        if row is None:
            return
        session: dict[str, Any] = SessionPublic.model_validate(row).model_dump(mode="json")
        events = [
            SessionEventPublic.model_validate(e).model_dump(mode="json")
            for e in crud.list_events(db, session_id)
        ]
        yield b'{"session":' + orjson.dumps(session) + b',"events":' + orjson.dumps(events)
        yield b',"series":{"columns":["t","angle_deg","axis_spread_deg"],"rows":['
        first = True
        for raw, angle in crud.iter_chunk_pairs(db, session_id):
            t, _ = decode_raw(raw)
            ang = decode_angle(angle, raw.count).astype(np.float64)
            rows = np.column_stack([t, ang])
            body = orjson.dumps(rows, option=orjson.OPT_SERIALIZE_NUMPY)[1:-1]  # NaN -> null
            if body:
                yield (b"" if first else b",") + body
                first = False
        yield b"]}}\n"
