"""``python -m pipeline``: real subprocesses, real files; bad input exits 2 with one line naming it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.recording import CSV_COLUMNS_6D, read_csv

ROOT = Path(__file__).resolve().parents[2]
EXCERPT = ROOT / "tests" / "data" / "dfjimu" / "data_1D_02.first20s.csv"


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args], cwd=ROOT, capture_output=True, text=True, timeout=300
    )


def write(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text(header + "\n" + "".join(r + "\n" for r in rows))
    return path


def good_rows(n: int = 20) -> list[str]:
    rows = []
    for k in range(n):
        t = k * 0.01
        rows.append(f"{t},0.1,0,0,0,0,9.81,0.1,0,0,0,0,9.81")
    return rows


def test_process_writes_one_row_per_input_row(tmp_path: Path) -> None:
    out = tmp_path / "out.csv"
    proc = run("process", str(EXCERPT), "--out", str(out), "--particles", "100", "--seed", "3")
    assert proc.returncode == 0, proc.stderr
    assert "range of motion" in proc.stdout and "knee axis j1" in proc.stdout
    header = out.read_text().splitlines()[0]
    assert header.startswith("t,angle_deg,j1_x,j1_y,j1_z,j2_x,j2_y,j2_z,axis_spread_deg")
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape[0] == len(read_csv(EXCERPT))
    assert np.all(np.isfinite(data[:, 1]))


@pytest.mark.parametrize(
    ("header", "rows", "expected"),
    [
        ("t,gyr1_x", ["0,1"], "gyr1_y"),  # missing column
        (",".join(CSV_COLUMNS_6D), [], "no data rows"),  # header only
        (",".join(CSV_COLUMNS_6D), [*good_rows(5), "0.02,0,0,0,0,0,9.81,0,0,0,0,0,9.81"], "row 7"),  # t back
        (",".join(CSV_COLUMNS_6D), [*good_rows(5), "0.05,nan,0,0,0,0,9.81,0,0,0,0,0,9.81"], "gyr1_x"),
        (",".join(CSV_COLUMNS_6D), [*good_rows(5), "0.05,abc,0,0,0,0,9.81,0,0,0,0,0,9.81"], "abc"),
        (",".join(CSV_COLUMNS_6D), [r.replace(",9.81", ",1.0") for r in good_rows(50)], "acc1"),  # in g
    ],
    ids=["missing-column", "empty", "time-backwards", "nan", "not-a-number", "acc-in-g"],
)
def test_bad_input_exits_2_naming_the_problem(
    tmp_path: Path, header: str, rows: list[str], expected: str
) -> None:
    path = write(tmp_path / "bad.csv", header, rows)
    proc = run("process", str(path))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert expected in lines[0]


def test_gyro_in_degrees_is_detected_and_accepted_with_the_flag(tmp_path: Path) -> None:
    rec = read_csv(EXCERPT)
    deg = tmp_path / "deg.csv"
    lines = EXCERPT.read_text().splitlines()
    out = [lines[0]]
    for k, line in enumerate(lines[1:]):
        cells = line.split(",")
        for c in (1, 2, 3, 7, 8, 9):  # gyr1_*, gyr2_* in the 6D layout
            cells[c] = repr(float(np.degrees(float(cells[c]))))
        out.append(",".join(cells))
        assert k < len(rec)
    deg.write_text("\n".join(out) + "\n")
    proc = run("process", str(deg))
    assert proc.returncode == 2 and "deg/s" in proc.stderr
    assert run("process", str(deg), "--gyr-deg", "--particles", "50").returncode == 0


def test_empty_file_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "empty.csv"
    path.write_text("")
    proc = run("process", str(path))
    assert proc.returncode == 2 and "empty file" in proc.stderr


def test_missing_file_exits_2(tmp_path: Path) -> None:
    proc = run("process", str(tmp_path / "nope.csv"))
    assert proc.returncode == 2 and "nope.csv" in proc.stderr


def test_simulate_then_process_then_validate_round_trip(tmp_path: Path) -> None:
    rec, truth = tmp_path / "rec.csv", tmp_path / "truth.csv"
    proc = run(
        "simulate", "--exercise", "walking", "--duration", "15", "--out", str(rec), "--truth", str(truth)
    )
    assert proc.returncode == 0, proc.stderr
    assert read_csv(rec).has_mag
    t = np.loadtxt(truth, delimiter=",", skiprows=1, usecols=range(16))
    ref = tmp_path / "ref.csv"
    np.savetxt(ref, t[:, [0, 8, 9, 10, 11, 12, 13, 14, 15]], delimiter=",", comments="",
               header="t,q1_w,q1_x,q1_y,q1_z,q2_w,q2_x,q2_y,q2_z")  # fmt: skip
    report = tmp_path / "report"
    proc = run("validate", str(rec), "--reference", str(ref), "--report", str(report))
    assert proc.returncode == 0, proc.stderr
    assert "RMSE" in proc.stdout
    assert list(report.glob("*.png"))


def test_extra_trailing_columns_are_refused_by_name_and_ignored_with_the_flag(tmp_path: Path) -> None:
    """A device's counter or temperature after the recognised columns: exit 2 naming the column and
    the flag; with ``--allow-extra-columns`` the same numbers as without the column (process and
    validate)."""
    lines = EXCERPT.read_text().splitlines()[:401]
    extra = tmp_path / "extra.csv"
    extra.write_text("\n".join([lines[0] + ",temp_c"] + [line + ",24.5" for line in lines[1:]]) + "\n")
    plain = tmp_path / "plain.csv"
    plain.write_text("\n".join(lines) + "\n")
    proc = run("process", str(extra))
    assert proc.returncode == 2
    assert "temp_c" in proc.stderr and "--allow-extra-columns" in proc.stderr
    out_extra, out_plain = tmp_path / "a.csv", tmp_path / "b.csv"
    args = ("--particles", "50", "--seed", "1")
    assert run("process", str(extra), "--allow-extra-columns", "--out", str(out_extra), *args).returncode == 0
    assert run("process", str(plain), "--out", str(out_plain), *args).returncode == 0
    assert out_extra.read_text() == out_plain.read_text()
    ref = ROOT / "tests" / "data" / "dfjimu" / "data_1D_02.gt_quat.first20s.csv"
    assert run("validate", str(extra), "--reference", str(ref), *args).returncode == 2
    proc = run("validate", str(extra), "--reference", str(ref), "--allow-extra-columns", *args)
    assert proc.returncode == 0, proc.stderr
    assert "RMSE" in proc.stdout


def test_warmup_compiles_the_kernels_into_the_cache_folder(tmp_path: Path) -> None:
    """``make run`` warms the cache so the demo is live at once: an empty cache folder is not
    ``compiled()``; after ``python -m pipeline warmup`` into it, it is, and the CLI no longer warns."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    probe = [sys.executable, "-c", "from pipeline.warmup import compiled; print(compiled())"]
    before = subprocess.run(probe, cwd=ROOT, capture_output=True, text=True, env=env, timeout=60)
    assert before.stdout.strip() == "False", before.stderr
    warm = subprocess.run(
        [sys.executable, "-m", "pipeline", "warmup"], cwd=ROOT, capture_output=True, text=True, env=env,
        timeout=600,
    )  # fmt: skip
    assert warm.returncode == 0, warm.stderr
    assert "compiling" in warm.stdout and "ready" in warm.stdout
    after = subprocess.run(probe, cwd=ROOT, capture_output=True, text=True, env=env, timeout=60)
    assert after.stdout.strip() == "True"
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline", "process", str(EXCERPT), "--particles", "50"],
        cwd=ROOT, capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0 and "compiling" not in proc.stderr
