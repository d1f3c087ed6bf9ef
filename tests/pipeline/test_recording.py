"""Recording CSV contract: round trip, every error kind with its location, 6-D files, units."""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.recording import (
    CSV_COLUMNS,
    CSV_COLUMNS_6D,
    Recording,
    RecordingError,
    iter_csv_chunks,
    iter_csv_rows,
    read_csv,
    read_csv_with_extra,
    validate,
    write_csv,
)

HEADER = ",".join(CSV_COLUMNS)
HEADER_6D = ",".join(CSV_COLUMNS_6D)
REST_6D = "1,0.01,-0.02,0.03,0.1,0.2,9.8,0.0,0.01,0.02,9.81,0.0,0.1"
REST_9D = "1,0.01,-0.02,0.03,0.1,0.2,9.8,20,0,-40,0.0,0.01,0.02,9.81,0.0,0.1,21,1,-41"


def shared_data() -> Path:
    env = os.environ.get("KNEE_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data"


def make_recording(rng: np.random.Generator, n: int = 50, *, mag: bool = True) -> Recording:
    def tri(scale: float, offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        return rng.normal(scale=scale, size=(n, 3)) + np.asarray(offset)

    t = np.cumsum(rng.uniform(0.005, 0.015, n))
    m1 = tri(20.0, (20.0, 0.0, -40.0)) if mag else None
    if m1 is not None:
        m1[rng.random(n) < 0.5] = np.nan
    return Recording(
        t=t,
        gyr1=tri(1.0),
        acc1=tri(0.5, (0.0, 0.0, 9.81)),
        gyr2=tri(1.0),
        acc2=tri(0.5, (9.81, 0.0, 0.0)),
        mag1=m1,
        mag2=tri(20.0, (0.0, 20.0, -40.0)) if mag else None,
    )


def assert_bit_equal(a: np.ndarray | None, b: np.ndarray | None) -> None:
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    assert a.shape == b.shape
    assert a.dtype == b.dtype == np.float64
    # NaN payloads are not part of the contract (empty cell → NaN); compare NaN positions, bits elsewhere
    nan = np.isnan(a)
    np.testing.assert_array_equal(nan, np.isnan(b))
    np.testing.assert_array_equal(a[~nan].view(np.int64), b[~nan].view(np.int64))


def assert_same(a: Recording, b: Recording) -> None:
    for name in ("t", "gyr1", "acc1", "gyr2", "acc2", "mag1", "mag2"):
        assert_bit_equal(getattr(a, name), getattr(b, name))


def csv_text(rec: Recording, **kwargs: object) -> str:
    buf = io.StringIO()
    write_csv(rec, buf, **kwargs)  # type: ignore[arg-type]
    return buf.getvalue()


def error_for(text: str, **kwargs: object) -> RecordingError:
    with pytest.raises(RecordingError) as info:
        read_csv(io.StringIO(text), **kwargs)  # type: ignore[arg-type]
    return info.value


# ------------------------------------------------------------------ round trip

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def recordings(draw: st.DrawFn) -> Recording:
    n = draw(st.integers(1, 12))
    # steps up to 2 s: a longer median step fails the time-unit check (t in ms?) that read_csv applies
    steps = draw(arrays(np.float64, n, elements=st.floats(1e-6, 2.0)))
    t0 = draw(st.floats(-1e3, 1e3))
    t = t0 + np.cumsum(steps)
    if not np.all(np.diff(t) > 0):  # float rounding can swallow a tiny step
        t = t0 + np.arange(n, dtype=np.float64)
    # any finite bits in gyr; acc near 1 g so the value checks (which read_csv applies) pass
    gyr1 = draw(arrays(np.float64, (n, 3), elements=st.floats(-5.0, 5.0)))
    gyr2 = draw(arrays(np.float64, (n, 3), elements=st.floats(-5.0, 5.0)))
    acc1 = draw(arrays(np.float64, (n, 3), elements=st.floats(5.7, 5.8)))
    acc2 = draw(arrays(np.float64, (n, 3), elements=st.floats(-5.8, -5.7)))
    has_mag = draw(st.booleans())
    mag1 = mag2 = None
    if has_mag:
        mag1 = draw(arrays(np.float64, (n, 3), elements=finite))
        mag2 = draw(arrays(np.float64, (n, 3), elements=finite))
        empty1 = draw(arrays(np.bool_, n))
        empty2 = draw(arrays(np.bool_, n))
        mag1[empty1] = np.nan
        mag2[empty2] = np.nan
    return Recording(t=t, gyr1=gyr1, acc1=acc1, gyr2=gyr2, acc2=acc2, mag1=mag1, mag2=mag2)


@settings(max_examples=60, deadline=None)
@given(recordings())
def test_round_trip_is_bit_exact(rec: Recording) -> None:
    back = read_csv(io.StringIO(csv_text(rec)))
    assert_same(rec, back)


@settings(max_examples=30, deadline=None)
@given(rec=recordings(), values=arrays(np.float64, 12, elements=st.floats(width=64)))
def test_round_trip_with_extra_columns(rec: Recording, values: np.ndarray) -> None:
    extra = {"angle_deg": values[: len(rec)], "flag": np.arange(len(rec), dtype=np.float64)}
    text = csv_text(rec, extra=extra)
    back, got = read_csv_with_extra(io.StringIO(text))
    assert_same(rec, back)
    assert list(got) == ["angle_deg", "flag"]
    assert_bit_equal(extra["angle_deg"], got["angle_deg"])
    assert_bit_equal(extra["flag"], got["flag"])
    # read_csv accepts the extra columns only when asked
    assert_same(rec, read_csv(io.StringIO(text), allow_extra=True))
    err = error_for(text)
    assert err.column == "angle_deg" and err.row == 1


def test_round_trip_through_files(tmp_path: Path) -> None:
    rec = make_recording(np.random.default_rng(1), 200)
    for name in ("r.csv", "r.csv.gz"):
        write_csv(rec, tmp_path / name)
        assert_same(rec, read_csv(tmp_path / name))
        assert_same(rec, read_csv(str(tmp_path / name)))
    text = (tmp_path / "r.csv").read_text(encoding="utf-8")
    assert text.splitlines()[0] == HEADER
    assert ",,," in text  # NaN mag rows are empty cells
    assert "nan" not in text


def test_six_d_file_has_no_mag() -> None:
    rec = make_recording(np.random.default_rng(2), 30, mag=False)
    text = csv_text(rec)
    assert text.splitlines()[0] == HEADER_6D
    back = read_csv(io.StringIO(text))
    assert back.mag1 is None and back.mag2 is None and not back.has_mag
    assert_same(rec, back)


def test_bom_crlf_blank_lines_and_quotes() -> None:
    text = "\ufeff" + HEADER_6D + "\r\n" + REST_6D + "\r\n\r\n" + REST_6D.replace("1,", '"2",', 1) + "\r\n"
    rec = read_csv(io.StringIO(text))
    np.testing.assert_array_equal(rec.t, [1.0, 2.0])
    np.testing.assert_array_equal(rec.acc2[1], [9.81, 0.0, 0.1])
    # row numbers stay those of the file across the blank line
    bad = text.replace('"2"', "0")
    assert error_for(bad).row == 4


def test_bom_in_file(tmp_path: Path) -> None:
    path = tmp_path / "bom.csv"
    path.write_bytes(("\ufeff" + HEADER + "\r\n" + REST_9D + "\r\n").encode("utf-8"))
    rec = read_csv(path)
    assert rec.has_mag and len(rec) == 1
    np.testing.assert_array_equal(rec.mag2, [[21.0, 1.0, -41.0]])


def test_empty_mag_cells_are_nan_rows() -> None:
    row2 = REST_9D.replace("1,", "2,", 1).replace(",20,0,-40,", ",,,,")
    rec = read_csv(io.StringIO(HEADER + "\n" + REST_9D + "\n" + row2 + "\n"))
    assert rec.mag1 is not None and rec.mag2 is not None
    assert np.all(np.isnan(rec.mag1[1])) and np.all(np.isfinite(rec.mag1[0]))
    assert np.all(np.isfinite(rec.mag2))
    assert rec.sample(1).mag1 is None and rec.sample(0).mag1 is not None


def test_deg_per_s_option_converts() -> None:
    rec = make_recording(np.random.default_rng(3), 40)
    deg = Recording(
        t=rec.t,
        gyr1=np.rad2deg(rec.gyr1),
        acc1=rec.acc1,
        gyr2=np.rad2deg(rec.gyr2),
        acc2=rec.acc2,
        mag1=rec.mag1,
        mag2=rec.mag2,
    )
    text = csv_text(deg)  # write_csv checks structure only, so a deg/s file can be written
    back = read_csv(io.StringIO(text), gyr_unit="deg/s")
    np.testing.assert_allclose(back.gyr1, rec.gyr1, rtol=1e-15, atol=0)
    np.testing.assert_allclose(back.gyr2, rec.gyr2, rtol=1e-15, atol=0)
    assert_bit_equal(back.acc1, rec.acc1)
    err = error_for(text)  # read as rad/s: the median check flags it
    assert err.column is not None and err.column.startswith("gyr1")
    assert "deg/s" in str(err) and "--gyr-deg" in str(err)
    with pytest.raises(ValueError, match="gyr_unit"):
        read_csv(io.StringIO(text), gyr_unit="rpm")  # type: ignore[arg-type]


def test_max_rows_and_chunks() -> None:
    rec = make_recording(np.random.default_rng(4), 95)
    text = csv_text(rec)
    head = read_csv(io.StringIO(text), max_rows=10)
    assert_same(rec.slice(0, 10), head)
    chunks = list(iter_csv_chunks(io.StringIO(text), chunk_rows=20))
    assert [len(c) for c in chunks] == [20, 20, 20, 20, 15]
    assert_same(rec, Recording(
        t=np.concatenate([c.t for c in chunks]),
        gyr1=np.concatenate([c.gyr1 for c in chunks]),
        acc1=np.concatenate([c.acc1 for c in chunks]),
        gyr2=np.concatenate([c.gyr2 for c in chunks]),
        acc2=np.concatenate([c.acc2 for c in chunks]),
        mag1=np.concatenate([c.mag1 for c in chunks if c.mag1 is not None]),
        mag2=np.concatenate([c.mag2 for c in chunks if c.mag2 is not None]),
    ))  # fmt: skip
    samples = list(iter_csv_rows(io.StringIO(text), chunk_rows=7))
    assert [s.t for s in samples] == rec.t.tolist()
    assert all((s.mag1 is None) == bool(np.isnan(rec.mag1[k, 0])) for k, s in enumerate(samples))  # type: ignore[index]


def test_chunks_check_time_across_boundaries() -> None:
    lines = [REST_6D.replace("1,", f"{t},", 1) for t in (1, 2, 3, 3, 4)]
    text = HEADER_6D + "\n" + "\n".join(lines) + "\n"
    with pytest.raises(RecordingError) as info:
        list(iter_csv_chunks(io.StringIO(text), chunk_rows=3))
    assert info.value.row == 5 and info.value.column == "t"


# ------------------------------------------------------------------ errors, each with its location


def test_error_message_names_row_column_value() -> None:
    err = RecordingError("not a number", row=7, column="acc1_y", value="1,2")
    assert str(err) == "row 7, column acc1_y, value '1,2': not a number"
    assert "\n" not in str(RecordingError("a\nb", row=1, value="x\ny"))
    again = pickle.loads(pickle.dumps(err))
    assert (again.row, again.column, again.value, str(again)) == (7, "acc1_y", "1,2", str(err))
    assert isinstance(err, ValueError)


def test_empty_file_and_header_only(tmp_path: Path) -> None:
    err = error_for("")
    assert err.row is None and "empty file" in str(err)
    (tmp_path / "empty.csv").write_bytes(b"\xef\xbb\xbf\r\n")
    with pytest.raises(RecordingError, match="empty file"):
        read_csv(tmp_path / "empty.csv")
    err = error_for(HEADER + "\n")
    assert err.row == 1 and "no data rows" in str(err)
    err = error_for(HEADER_6D + "\n\n\n")
    assert "no data rows" in str(err)


@pytest.mark.parametrize(
    ("header", "column", "word"),
    [
        (HEADER_6D.replace("acc1_y,", ""), "acc1_y", "missing"),
        (HEADER.replace("mag2_y,", ""), "mag2_y", "missing"),
        (HEADER.replace("mag1_x,mag1_y,mag1_z,", ""), "mag1_x", "missing"),
        (HEADER_6D.replace("gyr1_x,gyr1_y", "gyr1_y,gyr1_x"), "gyr1_y", "misordered"),
        (HEADER_6D.replace("gyr2_z", "gyro2_z"), "gyro2_z", "unknown"),
        ("time," + HEADER_6D[2:], "time", "unknown"),
        (HEADER_6D + ",gyr1_x", "gyr1_x", "duplicated"),
        (HEADER_6D + ",mag1_x,mag1_y,mag1_z", "gyr2_x", "misordered"),
        (HEADER_6D + ",mag1_x,mag1_y,mag1_z,mag2_x,mag2_y,mag2_z", "gyr2_x", "misordered"),
        (HEADER_6D.replace("acc2_x", "gyr1_x"), "gyr1_x", "duplicated"),
    ],
)
def test_header_errors(header: str, column: str, word: str) -> None:
    err = error_for(header + "\n" + REST_6D + "\n", allow_extra=True)
    assert err.row == 1
    assert err.column == column
    assert word in str(err) and column in str(err)


def test_extra_column_needs_permission() -> None:
    text = HEADER_6D + ",angle_deg\n" + REST_6D + ",12.5\n"
    err = error_for(text)
    assert (err.row, err.column) == (1, "angle_deg") and "allow_extra" in str(err)
    rec, extra = read_csv_with_extra(io.StringIO(text))
    assert len(rec) == 1 and extra["angle_deg"].tolist() == [12.5]


def test_wrong_cell_count_names_row() -> None:
    text = HEADER_6D + "\n" + REST_6D + "\n" + REST_6D.replace("1,", "2,", 1) + ",5\n"
    err = error_for(text)
    assert err.row == 3 and "expected 13 cells" in str(err) and "14" in str(err)


@pytest.mark.parametrize(("col", "value"), [(3, "abc"), (0, "1.0.0"), (12, "9.81e"), (4, "0x1p3")])
def test_non_numeric_cell(col: int, value: str) -> None:
    good2 = REST_6D.split(",")
    good2[0] = "2"
    bad = good2.copy()
    bad[col] = value
    text = HEADER_6D + "\n" + REST_6D + "\n" + ",".join(bad) + "\n"
    err = error_for(text)
    assert (err.row, err.column, err.value) == (3, CSV_COLUMNS_6D[col], value)
    assert "not a number" in str(err) and repr(value) in str(err) and "row 3" in str(err)


def test_non_numeric_mag_cell() -> None:
    cells = REST_9D.split(",")
    cells[17] = "n/a"
    err = error_for(HEADER + "\n" + ",".join(cells) + "\n")
    assert (err.row, err.column, err.value) == (2, "mag2_y", "n/a")


@pytest.mark.parametrize(
    ("col", "value", "word"), [(5, "nan", "NaN/inf"), (0, "inf", "NaN/inf"), (8, "", "empty")]
)
def test_non_finite_or_empty_core_cell(col: int, value: str, word: str) -> None:
    cells = REST_6D.split(",")
    cells[col] = value
    text = HEADER_6D + "\n" + REST_6D.replace("1,", "0,", 1) + "\n" + ",".join(cells) + "\n"
    err = error_for(text)
    assert (err.row, err.column, err.value) == (3, CSV_COLUMNS_6D[col], value)
    assert word in str(err)


def test_partial_mag_triple() -> None:
    cells = REST_9D.split(",")
    cells[8] = ""
    err = error_for(HEADER + "\n" + ",".join(cells) + "\n")
    assert (err.row, err.column) == (2, "mag1_y") and "partial" in str(err)


@pytest.mark.parametrize("t2", ["1", "0.5"])
def test_time_not_strictly_increasing(t2: str) -> None:
    rows = [REST_6D, REST_6D.replace("1,", "1.5,", 1), REST_6D.replace("1,", t2 + ",", 1)]
    err = error_for(HEADER_6D + "\n" + "\n".join(rows) + "\n")
    assert (err.row, err.column, err.value) == (4, "t", t2) and "strictly increasing" in str(err)


def moving_recording(n: int = 400, *, gyr_scale: float = 1.0, acc_scale: float = 1.0) -> Recording:
    rng = np.random.default_rng(5)
    t = np.arange(n) * 0.01
    w = np.column_stack([np.sin(2 * np.pi * t), 2 * np.cos(3 * t), 0.5 * np.sin(t)]) * gyr_scale
    a = (np.array([0.0, 0.0, 9.81]) + rng.normal(scale=0.3, size=(n, 3))) * acc_scale
    return Recording(t=t, gyr1=w, acc1=a, gyr2=w[:, ::-1].copy(), acc2=a[:, ::-1].copy())


def test_plausible_units_pass() -> None:
    validate(moving_recording())


@pytest.mark.parametrize(
    ("gyr_scale", "acc_scale", "column", "hint"),
    [
        (180 / np.pi, 1.0, "gyr1_y", "deg/s"),  # peak |gyr| 115 "rad/s"
        (10.0, 1.0, "gyr1_x", "deg/s"),  # peak 20 rad/s, but median while moving 12 rad/s
        (1.0, 1 / 9.81, "acc1_x", "g instead of m/s²"),
        (1.0, 1000 / 9.81, "acc1_x", "mg"),
        (1.0, 0.01, "acc1_x", "gravity was removed"),
        (1.0, 3.0, "acc1_x", "expected ≈ 9.81"),
    ],
)
def test_implausible_units(gyr_scale: float, acc_scale: float, column: str, hint: str) -> None:
    rec = moving_recording(gyr_scale=gyr_scale, acc_scale=acc_scale)
    with pytest.raises(RecordingError) as info:
        validate(rec)
    assert info.value.column == column
    assert hint in str(info.value) and column in str(info.value)
    validate(rec, check_units=False)  # structure is fine
    if hint == "deg/s":
        assert "--gyr-deg" in str(info.value)


@pytest.mark.parametrize(
    ("scale", "hint"), [(1000.0, "milliseconds (100 Hz"), (1e6, "microseconds"), (1e9, "nanoseconds")]
)
def test_time_in_another_unit_than_seconds(scale: float, hint: str) -> None:
    rec = moving_recording()
    rec = Recording(t=rec.t * scale, gyr1=rec.gyr1, acc1=rec.acc1, gyr2=rec.gyr2, acc2=rec.acc2)
    err = error_for(csv_text(rec))
    assert err.column == "t" and err.row == 3 and hint in str(err), str(err)
    validate(rec, check_units=False)
    validate(Recording(t=rec.t / scale * 4.0, gyr1=rec.gyr1, acc1=rec.acc1, gyr2=rec.gyr2, acc2=rec.acc2))


def test_peak_gyro_error_names_row_from_file() -> None:
    rec = moving_recording()
    gyr2 = rec.gyr2.copy()
    gyr2[123, 2] = -40.0
    rec = Recording(t=rec.t, gyr1=rec.gyr1, acc1=rec.acc1, gyr2=gyr2, acc2=rec.acc2)
    err = error_for(csv_text(rec))
    assert (err.row, err.column, err.value) == (125, "gyr2_z", "-40.0")


def test_validate_shapes_and_in_memory_rows() -> None:
    rec = moving_recording(20)
    with pytest.raises(RecordingError, match="gyr1 must have shape"):
        validate(Recording(t=rec.t, gyr1=rec.gyr1[:, :2], acc1=rec.acc1, gyr2=rec.gyr2, acc2=rec.acc2))
    with pytest.raises(RecordingError, match="both be present"):
        validate(
            Recording(t=rec.t, gyr1=rec.gyr1, acc1=rec.acc1, gyr2=rec.gyr2, acc2=rec.acc2, mag1=rec.acc1)
        )
    t = rec.t.copy()
    t[7] = t[6]
    with pytest.raises(RecordingError) as info:
        validate(Recording(t=t, gyr1=rec.gyr1, acc1=rec.acc1, gyr2=rec.gyr2, acc2=rec.acc2))
    assert info.value.row == 9  # sample 7 is row 9 of its file


def test_write_rejects_bad_extra_and_bad_recording() -> None:
    rec = moving_recording(10)
    with pytest.raises(RecordingError) as info:
        write_csv(rec, io.StringIO(), extra={"a,b": np.zeros(10)})
    assert info.value.column == "a,b"
    with pytest.raises(RecordingError, match="shape"):
        write_csv(rec, io.StringIO(), extra={"angle": np.zeros(9)})
    with pytest.raises(RecordingError):
        write_csv(rec, io.StringIO(), extra={"t": np.zeros(10)})
    gyr = rec.gyr1.copy()
    gyr[3, 1] = np.nan
    with pytest.raises(RecordingError) as info:
        write_csv(Recording(t=rec.t, gyr1=gyr, acc1=rec.acc1, gyr2=rec.gyr2, acc2=rec.acc2), io.StringIO())
    assert (info.value.row, info.value.column) == (5, "gyr1_y")


def test_reads_a_long_file(tmp_path: Path) -> None:
    # 300 s at 100 Hz with a 20 Hz magnetometer; speed is measured in the report, not asserted here
    rng = np.random.default_rng(6)
    rec = make_recording(rng, 30_000)
    path = tmp_path / "long.csv"
    write_csv(rec, path)
    assert_same(rec, read_csv(path))


@pytest.mark.shared_data
def test_reads_shared_dfjimu_file() -> None:
    path = shared_data() / "dfjimu_hinge" / "data_1D_01.csv"
    if not path.exists():
        pytest.skip(f"shared data set absent: {path} (set KNEE_SHARED_DATA)")
    rec = read_csv(path)
    assert not rec.has_mag
    assert len(rec) > 1000 and abs(rec.rate_hz - 50.0) < 0.5
    assert 9.0 < float(np.median(np.linalg.norm(rec.acc1, axis=1))) < 10.5


def test_fast_and_line_by_line_parsing_agree() -> None:
    rec = make_recording(np.random.default_rng(7), 60)
    text = csv_text(rec)
    lines = text.splitlines()
    slow = "\n".join([*lines[:30], "   ", *lines[30:]]) + "\n\n"  # a blank line forces the line-by-line path
    assert_same(read_csv(io.StringIO(text)), read_csv(io.StringIO(slow)))
    assert_same(rec, read_csv(io.StringIO(slow)))


def test_hash_is_not_a_comment() -> None:
    cells = REST_6D.split(",")
    cells[6] = "9.8 # resting"
    err = error_for(HEADER_6D + "\n" + ",".join(cells) + "\n")
    assert (err.row, err.column, err.value) == (2, "acc1_z", "9.8 # resting")


def test_rows_keeps_the_chosen_rows_of_every_column() -> None:
    rec = moving_recording(20)
    rec = Recording(
        t=rec.t, gyr1=rec.gyr1, acc1=rec.acc1, gyr2=rec.gyr2, acc2=rec.acc2, mag1=rec.acc1, mag2=rec.acc2
    )
    keep = np.arange(20) % 3 != 1
    out = rec.rows(keep)
    assert len(out) == int(keep.sum())
    np.testing.assert_array_equal(out.t, rec.t[keep])
    np.testing.assert_array_equal(out.gyr2, rec.gyr2[keep])
    assert out.mag2 is not None and rec.mag2 is not None
    np.testing.assert_array_equal(out.mag2, rec.mag2[keep])
    assert rec.slice(0, 5).rows(np.ones(5, dtype=bool)).mag1 is not None
