"""The recording CSV: reading (with errors naming row, column and value), writing, validation.

The format is the contract in the README and in :mod:`pipeline.recording`; ``write_csv`` writes
floats with ``repr`` so ``read_csv`` reads them back bit-exactly.
"""

from __future__ import annotations

import csv
import gzip
import io
import itertools
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.recording import (
    _AXES,
    ACC_NORM_RANGE_M_S2,
    CSV_COLUMNS,
    CSV_COLUMNS_6D,
    DT_MAX_S,
    GYR_MAX_RAD_S,
    GYR_MOVING_MEDIAN_MAX_RAD_S,
    GYR_MOVING_RAD_S,
    GyrUnit,
    Recording,
    RecordingError,
    Sample,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class _Layout:
    """What the header says: magnetometer columns present, extra trailing column names."""

    has_mag: bool
    extra: tuple[str, ...]

    @property
    def core(self) -> tuple[str, ...]:
        return CSV_COLUMNS if self.has_mag else CSV_COLUMNS_6D

    @property
    def n_columns(self) -> int:
        return len(self.core) + len(self.extra)


def _parse_header(line: str, *, allow_extra: bool) -> _Layout:
    names = [c.strip().strip('"').strip() for c in line.lstrip("\ufeff").rstrip("\r\n").split(",")]
    if names == [""]:
        raise RecordingError("empty header line; expected " + ",".join(CSV_COLUMNS), row=1)
    has_mag = names[: len(CSV_COLUMNS)] == list(CSV_COLUMNS)
    core = CSV_COLUMNS if has_mag else CSV_COLUMNS_6D
    if names[: len(core)] != list(core):
        _diagnose_header(names)
    extra = tuple(names[len(core) :])
    if any(name in CSV_COLUMNS for name in extra):
        _diagnose_header(names)
    for k, name in enumerate(extra):
        if name == "" or name in extra[:k]:
            raise RecordingError(
                "extra column names must be non-empty and unique", row=1, column=name or None
            )
    if extra and not allow_extra:
        raise RecordingError(
            f"unknown column after the recognised ones ({len(extra)} extra trailing column(s); they are "
            "ignored with allow_extra=True, on the command line --allow-extra-columns)",
            row=1,
            column=extra[0],
        )
    return _Layout(has_mag=has_mag, extra=extra)


def _diagnose_header(names: list[str]) -> None:
    """Raise the most specific error for a header that matches neither column set."""
    expect_mag = any(n.startswith("mag") for n in names)
    core = CSV_COLUMNS if expect_mag else CSV_COLUMNS_6D
    for name in names:
        seen = names.count(name)
        if seen > 1 and name in CSV_COLUMNS:
            raise RecordingError(f"duplicated column (appears {seen} times)", row=1, column=name)
    for k, want in enumerate(core):
        got = names[k] if k < len(names) else None
        if got == want:
            continue
        if got is not None and got not in CSV_COLUMNS:
            raise RecordingError(
                f"unknown column at position {k + 1}, expected {want!r}; extra columns are allowed only "
                "after the recognised ones (with allow_extra=True, on the command line "
                "--allow-extra-columns)",
                row=1,
                column=got or None,
            )
        if want not in names:
            hint = (
                " (the six mag columns must be all present or all absent)" if want.startswith("mag") else ""
            )
            raise RecordingError(
                f"missing column{hint}; expected header " + ",".join(core), row=1, column=want
            )
        raise RecordingError(
            f"misordered column at position {k + 1}, expected {want!r} there; expected header "
            + ",".join(core),
            row=1,
            column=got,
        )
    raise AssertionError(f"header diagnosis fell through for {names}")  # pragma: no cover


@contextmanager
def _open_text(source: str | Path | IO[str]) -> Iterator[IO[str]]:
    if isinstance(source, str | Path):
        path = Path(source)
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8-sig", newline="") as fz:
                yield fz
        else:
            with path.open("r", encoding="utf-8-sig", newline="") as f:
                yield f
    else:
        yield source


def _split_lines(body: str) -> list[str]:
    if "\r" in body:
        body = body.replace("\r\n", "\n").replace("\r", "\n")
    lines = body.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def _cell(line: Callable[[int], str], k: int, c: int) -> str:
    cells = line(k).split(",")
    return cells[c].strip() if c < len(cells) else ""


@dataclass(frozen=True, slots=True)
class _Block:
    recording: Recording
    extra: dict[str, FloatArray]
    row_numbers: NDArray[np.int64]
    line: Callable[[int], str]  # data line k of the block (for error messages)


def _nan_for_empty(text: str) -> str:
    """Empty cells become "nan" (the checks say "empty cell" where NaN is not allowed)."""
    text = (
        text.replace(",,", ",nan,").replace(",,", ",nan,").replace("\n,", "\nnan,").replace(",\n", ",nan\n")
    )
    if text.startswith(","):
        text = "nan" + text
    return text + "nan" if text.endswith(",") else text


def _parse_block(
    body: str, first_row: int, layout: _Layout, *, gyr_unit: GyrUnit, parse_extra: bool
) -> _Block:
    """Parse data text (file rows ``first_row, first_row + 1, ...``) into arrays; checks cell syntax only."""
    if "\r" in body:
        body = body.replace("\r\n", "\n").replace("\r", "\n")
    text = body.rstrip("\n")
    n_all = layout.n_columns
    # Fast path for well-formed text: one loadtxt call, no per-line Python work.
    if text and not layout.extra and not text.startswith("\n") and "\n\n" not in text and '"' not in text:
        n_lines = text.count("\n") + 1
        if text.count(",") == n_lines * (n_all - 1):
            try:
                data = np.loadtxt(
                    io.StringIO(_nan_for_empty(text)), delimiter=",", dtype=np.float64, ndmin=2, comments=None
                )
            except ValueError:
                data = None
            if data is not None and data.shape == (n_lines, n_all):
                split: list[list[str]] = []

                def line(k: int) -> str:
                    if not split:
                        split.append(text.split("\n"))
                    return split[0][k]

                numbers = np.arange(first_row, first_row + n_lines, dtype=np.int64)
                return _block_from(data, numbers, line, layout, gyr_unit=gyr_unit, n_parse=n_all)
    return _parse_lines(_split_lines(body), first_row, layout, gyr_unit=gyr_unit, parse_extra=parse_extra)


def _parse_lines(
    lines: list[str], first_row: int, layout: _Layout, *, gyr_unit: GyrUnit, parse_extra: bool
) -> _Block:
    """Line-by-line parse with row-exact diagnostics (blank lines, quotes, ragged rows, bad cells)."""
    numbers = np.arange(first_row, first_row + len(lines), dtype=np.int64)
    if "" in lines or any(line.isspace() for line in lines if line[:1].isspace()):
        keep = np.array([bool(line.strip()) for line in lines], dtype=bool)
        numbers = numbers[keep]
        lines = [line for line in lines if line.strip()]
    if any('"' in line for line in lines):
        lines = [",".join(c.strip() for c in cells) for cells in csv.reader(lines)]
    n_all = layout.n_columns
    counts = np.fromiter((line.count(",") for line in lines), dtype=np.int64, count=len(lines)) + 1
    bad = np.flatnonzero(counts != n_all)
    if bad.size:
        k = int(bad[0])
        raise RecordingError(
            f"expected {n_all} cells (header has {n_all} columns), found {int(counts[k])}",
            row=int(numbers[k]),
        )
    n_parse = n_all if parse_extra else len(layout.core)
    data = np.empty((0, n_parse), dtype=np.float64)
    if lines:
        try:
            data = np.loadtxt(
                io.StringIO(_nan_for_empty("\n".join(lines))),
                delimiter=",",
                dtype=np.float64,
                ndmin=2,
                usecols=range(n_parse),
                comments=None,
            )
        except ValueError as err:
            _raise_bad_cell(lines, numbers, layout, n_parse, err)
    return _block_from(data, numbers, lines.__getitem__, layout, gyr_unit=gyr_unit, n_parse=n_parse)


def _block_from(
    data: FloatArray,
    numbers: NDArray[np.int64],
    line: Callable[[int], str],
    layout: _Layout,
    *,
    gyr_unit: GyrUnit,
    n_parse: int,
) -> _Block:
    names = layout.core + layout.extra
    if layout.has_mag:
        c_t, c_g1, c_a1, c_m1, c_g2, c_a2, c_m2 = 0, 1, 4, 7, 10, 13, 16
    else:
        c_t, c_g1, c_a1, c_g2, c_a2 = 0, 1, 4, 7, 10
    scale = np.pi / 180.0 if gyr_unit == "deg/s" else 1.0

    def cols(c: int, s: float = 1.0) -> FloatArray:
        block = np.ascontiguousarray(data[:, c : c + 3])
        return block * s if s != 1.0 else block

    rec = Recording(
        t=np.ascontiguousarray(data[:, c_t]),
        gyr1=cols(c_g1, scale),
        acc1=cols(c_a1),
        gyr2=cols(c_g2, scale),
        acc2=cols(c_a2),
        mag1=cols(c_m1) if layout.has_mag else None,
        mag2=cols(c_m2) if layout.has_mag else None,
    )
    extra = {names[c]: np.ascontiguousarray(data[:, c]) for c in range(len(layout.core), n_parse)}
    return _Block(recording=rec, extra=extra, row_numbers=numbers, line=line)


def _raise_bad_cell(
    lines: list[str], numbers: NDArray[np.int64], layout: _Layout, n_parse: int, err: ValueError
) -> NoReturn:
    names = layout.core + layout.extra
    for k, line in enumerate(lines):
        for c, cell in enumerate(line.split(",")[:n_parse]):
            text = cell.strip()
            if text == "":
                continue
            try:
                float(text)
            except ValueError:
                raise RecordingError(
                    "not a number", row=int(numbers[k]), column=names[c], value=cell
                ) from err
    raise RecordingError(f"unparsable data ({err})") from err


def _check_gyr_unit(gyr_unit: str) -> GyrUnit:
    if gyr_unit not in ("rad/s", "deg/s"):
        raise ValueError(f"gyr_unit must be 'rad/s' or 'deg/s', got {gyr_unit!r}")
    return "deg/s" if gyr_unit == "deg/s" else "rad/s"


def read_csv(
    source: str | Path | IO[str],
    *,
    gyr_unit: GyrUnit = "rad/s",
    allow_extra: bool = False,
    max_rows: int | None = None,
) -> Recording:
    """Read and validate a recording CSV (the contract in the module docstring and the README).

    Args:
        source: a path (``str`` or ``Path``; ``.gz`` is decompressed) or an open text stream. A UTF-8 BOM
            and CRLF line ends are accepted; blank lines are skipped (row numbers stay those of the file).
        gyr_unit: unit of the gyr columns in the file; ``"deg/s"`` converts to rad/s.
        allow_extra: accept extra trailing columns after the recognised ones (they are ignored here;
            :func:`read_csv_with_extra` returns them).
        max_rows: read at most this many data rows.

    Returns:
        The recording: t (N,) s; gyr (N, 3) rad/s; acc (N, 3) m/s²; mag (N, 3) with NaN rows for empty
        cells, or None for a 6-D file.

    Raises:
        RecordingError: naming row, column and value, for any breach (see :func:`validate`).
    """
    rec, _ = _read(source, gyr_unit=gyr_unit, allow_extra=allow_extra, max_rows=max_rows, parse_extra=False)
    return rec


def read_csv_with_extra(
    source: str | Path | IO[str], *, gyr_unit: GyrUnit = "rad/s", max_rows: int | None = None
) -> tuple[Recording, dict[str, FloatArray]]:
    """Like :func:`read_csv` with ``allow_extra=True``, also returning the extra columns.

    Returns:
        ``(recording, extra)``; ``extra`` maps each extra column name to its (N,) float values (empty
        cells are NaN; a non-numeric cell raises RecordingError).
    """
    return _read(source, gyr_unit=gyr_unit, allow_extra=True, max_rows=max_rows, parse_extra=True)


def _read(
    source: str | Path | IO[str],
    *,
    gyr_unit: str,
    allow_extra: bool,
    max_rows: int | None,
    parse_extra: bool,
) -> tuple[Recording, dict[str, FloatArray]]:
    unit = _check_gyr_unit(gyr_unit)
    if max_rows is not None and max_rows < 1:
        raise ValueError(f"max_rows must be >= 1 or None, got {max_rows}")
    with _open_text(source) as f:
        header = f.readline()
        if not header.strip("\ufeff \t\r\n"):
            raise RecordingError("empty file: expected the header " + ",".join(CSV_COLUMNS))
        layout = _parse_header(header, allow_extra=allow_extra)
        body = f.read() if max_rows is None else "".join(itertools.islice(f, max_rows))
    block = _parse_block(body, 2, layout, gyr_unit=unit, parse_extra=parse_extra)
    if len(block.recording) == 0:
        raise RecordingError("no data rows after the header", row=1)
    _validate(block.recording, block.row_numbers, block.line, check_units=True, gyr_unit=unit)
    return block.recording, block.extra


def iter_csv_chunks(
    source: str | Path | IO[str],
    *,
    chunk_rows: int = 10_000,
    gyr_unit: GyrUnit = "rad/s",
    allow_extra: bool = False,
) -> Iterator[Recording]:
    """Read a recording CSV in chunks of at most ``chunk_rows`` rows (for long files or streaming).

    Each chunk is validated as :func:`read_csv` does (the unit checks per chunk), and time must
    increase strictly across chunk boundaries too. The file stays open until the iterator is exhausted
    or closed.

    Yields:
        Recordings of at most ``chunk_rows`` rows, in file order.
    """
    unit = _check_gyr_unit(gyr_unit)
    if chunk_rows < 1:
        raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
    with _open_text(source) as f:
        header = f.readline()
        if not header.strip("\ufeff \t\r\n"):
            raise RecordingError("empty file: expected the header " + ",".join(CSV_COLUMNS))
        layout = _parse_header(header, allow_extra=allow_extra)
        next_row = 2
        last_t: float | None = None
        any_rows = False
        while True:
            raw = list(itertools.islice(f, chunk_rows))
            if not raw:
                break
            body = "".join(raw)
            block = _parse_block(body, next_row, layout, gyr_unit=unit, parse_extra=False)
            next_row += len(raw)
            rec = block.recording
            if len(rec) == 0:
                continue
            _validate(rec, block.row_numbers, block.line, check_units=True, gyr_unit=unit)
            if last_t is not None and not rec.t[0] > last_t:
                raise RecordingError(
                    f"t not strictly increasing (previous row has t = {last_t!r} s)",
                    row=int(block.row_numbers[0]),
                    column="t",
                    value=repr(float(rec.t[0])),
                )
            last_t = float(rec.t[-1])
            any_rows = True
            yield rec
        if not any_rows:
            raise RecordingError("no data rows after the header", row=1)


def iter_csv_rows(
    source: str | Path | IO[str],
    *,
    chunk_rows: int = 10_000,
    gyr_unit: GyrUnit = "rad/s",
    allow_extra: bool = False,
) -> Iterator[Sample]:
    """Read a recording CSV sample by sample (chunked underneath, see :func:`iter_csv_chunks`)."""
    for chunk in iter_csv_chunks(source, chunk_rows=chunk_rows, gyr_unit=gyr_unit, allow_extra=allow_extra):
        for k in range(len(chunk)):
            yield chunk.sample(k)


def validate(recording: Recording, *, check_units: bool = True) -> None:
    """Check a recording against the contract; raise RecordingError on the first breach.

    Checks, in order: array shapes (t (N,), the rest (N, 3)), at least one row, NaN/inf in t/gyr/acc,
    partial magnetometer triples (a mag row is all finite or all NaN), t strictly increasing, and (with
    ``check_units``) implausible units: |gyr| above 35 rad/s or a median |gyr| above 10 rad/s while
    moving (looks like deg/s), median ‖acc‖ near 1 (g), near 1000 (mg) or near 0 (gravity removed) or
    otherwise outside 0.5-2 g; a median time step above 2 s (t in ms, µs or ns). Row numbers are
    those the sample has in its CSV file (sample k → row k+2).
    """
    n = recording.t.shape[0] if recording.t.ndim == 1 else -1
    _validate(recording, np.arange(2, n + 2, dtype=np.int64), None, check_units=check_units, gyr_unit="rad/s")


def _triples(rec: Recording) -> list[tuple[str, FloatArray | None]]:
    return [
        ("gyr1", rec.gyr1),
        ("acc1", rec.acc1),
        ("mag1", rec.mag1),
        ("gyr2", rec.gyr2),
        ("acc2", rec.acc2),
        ("mag2", rec.mag2),
    ]


def _column_index(name: str, has_mag: bool) -> int:
    return (CSV_COLUMNS if has_mag else CSV_COLUMNS_6D).index(name)


def _validate(
    rec: Recording,
    rows: NDArray[np.int64],
    line: Callable[[int], str] | None,
    *,
    check_units: bool,
    gyr_unit: GyrUnit,
) -> None:
    t = np.asarray(rec.t)
    if t.ndim != 1:
        raise RecordingError(f"t must have shape (N,), got {t.shape}", column="t")
    n = t.shape[0]
    if n == 0:
        raise RecordingError("no data rows", row=1)
    if (rec.mag1 is None) != (rec.mag2 is None):
        raise RecordingError("mag1 and mag2 must both be present or both be None", column="mag1_x")
    for prefix, arr in _triples(rec):
        if arr is not None and np.shape(arr) != (n, 3):
            raise RecordingError(
                f"{prefix} must have shape ({n}, 3), got {np.shape(arr)}", column=f"{prefix}_x"
            )
    has_mag = rec.has_mag

    def raw_value(k: int, name: str, value: float) -> str:
        if line is not None:
            return _cell(line, k, _column_index(name, has_mag))
        return repr(value)

    # Non-finite t/gyr/acc: report the earliest row (then the leftmost column).
    core = np.column_stack([t, rec.gyr1, rec.acc1, rec.gyr2, rec.acc2])
    bad_rows = np.flatnonzero(~np.all(np.isfinite(core), axis=1))
    if bad_rows.size:
        k = int(bad_rows[0])
        c = int(np.flatnonzero(~np.isfinite(core[k]))[0])
        name = ("t", *(f"{p}_{a}" for p in ("gyr1", "acc1", "gyr2", "acc2") for a in _AXES))[c]
        raw = raw_value(k, name, float(core[k, c]))
        reason = (
            "empty cell (only mag cells may be empty)" if raw == "" else "NaN/inf not allowed in t/gyr/acc"
        )
        raise RecordingError(reason, row=int(rows[k]), column=name, value=raw)
    if has_mag:
        for prefix, arr in (("mag1", rec.mag1), ("mag2", rec.mag2)):
            assert arr is not None
            fin = np.isfinite(arr)
            nan = np.isnan(arr)
            partial = np.flatnonzero(~(np.all(fin, axis=1) | np.all(nan, axis=1)))
            if partial.size:
                k = int(partial[0])
                c = int(np.flatnonzero(~fin[k])[0])
                name = f"{prefix}_{_AXES[c]}"
                raise RecordingError(
                    f"partial magnetometer triple: {prefix}_x/y/z must be all numbers or all empty "
                    "(inf is not allowed)",
                    row=int(rows[k]),
                    column=name,
                    value=raw_value(k, name, float(arr[k, c])),
                )
    dt_bad = np.flatnonzero(~(np.diff(t) > 0.0))
    if dt_bad.size:
        k = int(dt_bad[0]) + 1
        raise RecordingError(
            f"t not strictly increasing (previous row has t = {float(t[k - 1])!r} s)",
            row=int(rows[k]),
            column="t",
            value=raw_value(k, "t", float(t[k])),
        )
    if check_units:
        _check_units(rec, rows, raw_value, gyr_unit)


def _check_units(
    rec: Recording, rows: NDArray[np.int64], raw: Callable[[int, str, float], str], gyr_unit: GyrUnit
) -> None:
    if rec.t.shape[0] >= 2:
        step = float(np.median(np.diff(rec.t)))
        if step > DT_MAX_S:
            if step <= 500.0:
                hint = f"looks like milliseconds ({1000.0 / step:.4g} Hz if so): divide t by 1000"
            elif step <= 5e5:
                hint = f"looks like microseconds ({1e6 / step:.4g} Hz if so): divide t by 1e6"
            else:
                hint = "looks like nanoseconds: divide t by 1e9"
            raise RecordingError(
                f"median time step is {step:.4g}, implausible for seconds (t must be in s): {hint}",
                row=int(rows[1]),
                column="t",
                value=raw(1, "t", float(rec.t[1])),
            )
    converted = " (already converted from deg/s: check the gyroscope scale)" if gyr_unit == "deg/s" else ""
    fix = "" if converted else "; looks like deg/s: pass gyr_unit='deg/s' (CLI --gyr-deg)"
    for s, gyr, acc in ((1, rec.gyr1, rec.acc1), (2, rec.gyr2, rec.acc2)):
        absg = np.abs(gyr)
        k, c = np.unravel_index(int(np.argmax(absg)), absg.shape)
        peak = float(absg[k, c])
        if peak > GYR_MAX_RAD_S:
            raise RecordingError(
                f"|gyr| of {peak:.4g} rad/s exceeds {GYR_MAX_RAD_S:g} rad/s (≈2000 deg/s){converted}{fix}",
                row=int(rows[k]),
                column=f"gyr{s}_{_AXES[c]}",
                value=raw(int(k), f"gyr{s}_{_AXES[c]}", float(gyr[k, c])),
            )
        norm = np.linalg.norm(gyr, axis=1)
        moving = norm > GYR_MOVING_RAD_S
        if np.count_nonzero(moving) >= 10:
            med = float(np.median(norm[moving]))
            if med > GYR_MOVING_MEDIAN_MAX_RAD_S:
                raise RecordingError(
                    f"median |gyr{s}| while moving is {med:.4g} rad/s (> {GYR_MOVING_MEDIAN_MAX_RAD_S:g}), "
                    f"implausible for a human leg{converted}{fix}",
                    column=f"gyr{s}_x",
                )
        acc_med = float(np.median(np.linalg.norm(acc, axis=1)))
        lo, hi = ACC_NORM_RANGE_M_S2
        if not lo <= acc_med <= hi:
            if 0.4 <= acc_med <= 2.5:
                hint = "looks like g instead of m/s²: multiply by 9.81"
            elif 400.0 <= acc_med <= 2500.0:
                hint = "looks like mg (or cm/s²) instead of m/s²: multiply by 0.00981 (mg) or 0.01 (cm/s²)"
            elif acc_med < 0.4:
                hint = (
                    "looks like gravity was removed (linear acceleration): the contract needs the "
                    "specific force including gravity, ≈ +9.81 m/s² up at rest"
                )
            else:
                hint = "expected ≈ 9.81 m/s² (specific force at rest); check the accelerometer unit"
            raise RecordingError(
                f"median ‖acc{s}‖ is {acc_med:.4g}, implausible for m/s²: {hint}",
                column=f"acc{s}_x",
            )


def write_csv(
    recording: Recording,
    dest: str | Path | IO[str],
    *,
    extra: Mapping[str, ArrayLike] | None = None,
) -> None:
    """Write a recording as a contract CSV (LF line ends, UTF-8, no BOM).

    Floats are written with ``repr`` (shortest round-trip form), so :func:`read_csv` reproduces every
    value bit-exactly; NaN magnetometer rows become empty cells. The recording is validated first
    (structure only: units are not checked, so a raw deg/s file can be written on purpose).

    Args:
        recording: the recording; ``mag`` None writes the 6-D header (``CSV_COLUMNS_6D``).
        dest: a path (``.gz`` is compressed) or an open text stream.
        extra: extra trailing columns, name → (N,) values (NaN written as an empty cell); read them
            back with :func:`read_csv_with_extra`.

    Raises:
        RecordingError: the recording or an extra column breaks the contract.
    """
    validate(recording, check_units=False)
    n = len(recording)
    columns = list(CSV_COLUMNS if recording.has_mag else CSV_COLUMNS_6D)
    parts: list[FloatArray] = [recording.t[:, None]]
    for _prefix, arr in _triples(recording):
        if arr is not None:
            parts.append(np.asarray(arr, dtype=np.float64))
    for name, values in (extra or {}).items():
        if not name or name != name.strip() or any(ch in name for ch in ',"\r\n') or name in columns:
            raise RecordingError(
                "extra column name must be non-empty, unique, free of commas, quotes, newlines and "
                "surrounding spaces, and not a recognised column",
                column=name,
            )
        col = np.asarray(values, dtype=np.float64)
        if col.shape != (n,):
            raise RecordingError(f"extra column must have shape ({n},), got {col.shape}", column=name)
        columns.append(name)
        parts.append(col[:, None])
    table = np.hstack(parts)
    body = "\n".join([",".join(map(repr, row)) for row in table.tolist()])
    if np.isnan(table).any():
        body = body.replace("nan", "")  # repr(nan) == "nan"; no other float repr contains it
    text = ",".join(columns) + "\n" + body + "\n"
    if isinstance(dest, str | Path):
        path = Path(dest)
        if path.suffix == ".gz":
            with gzip.open(path, "wt", encoding="utf-8", newline="") as fz:
                fz.write(text)
        else:
            with path.open("w", encoding="utf-8", newline="") as f:
                f.write(text)
    else:
        dest.write(text)
