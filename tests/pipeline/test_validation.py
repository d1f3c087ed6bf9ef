"""Tests for pipeline.validation (reference axis/angle, glitches, metrics, tables) and pipeline.report."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline import quaternion as pq
from pipeline.recording import read_csv
from pipeline.validation import (
    ComparisonError,
    Reference,
    ReferenceError,
    TableError,
    _quat,  # private, tested against pipeline.quaternion
    axis_error_deg,
    axis_variability,
    compare_angles,
    detect_reference_glitches,
    ground_truth,
    load_reference,
    reference_angle,
    reference_axis,
    relative_rate,
    rmse_table,
    run_validate,
    settling_time,
    validate,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "dfjimu"
README_AXIS_02 = np.array([0.0038, 1.0000, -0.0065])


def shared_data() -> Path:
    env = os.environ.get("KNEE_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data"


def shared_trial(k: int) -> Path:
    base = shared_data() / "dfjimu_hinge"
    if not (base / f"data_1D_0{k}.gt_quat.csv").exists():
        pytest.skip(f"shared data set absent: {base} (set KNEE_SHARED_DATA)")
    return base / f"data_1D_0{k}"


def load_gt(path: Path) -> tuple[np.ndarray, np.ndarray]:
    gt = np.loadtxt(path, delimiter=",", skiprows=1)
    return gt[:, 0], gt[:, 1]


def unit(v: np.ndarray) -> np.ndarray:
    out: np.ndarray = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return out


def random_quat(rng: np.random.Generator, size: tuple[int, ...] = ()) -> np.ndarray:
    return unit(rng.normal(size=(*size, 4)))


def axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(N, 4) rotations by ``angle`` (N,) rad about the unit ``axis`` (3,)."""
    half = 0.5 * np.asarray(angle)[:, None]
    return np.concatenate((np.cos(half), np.sin(half) * axis), axis=1)


def synthetic_hinge(
    rng: np.random.Generator, n: int = 1500, rate: float = 100.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An ideal hinge at a random mounting: (t, q1, q2, j1, j2, theta_rad)."""
    t = np.arange(n) / rate
    theta = 0.9 * np.sin(2 * np.pi * 0.7 * t) + 0.3 * np.sin(2 * np.pi * 1.9 * t + 1.0)
    j1 = unit(rng.normal(size=3))
    q0 = random_quat(rng)
    q_rel = _quat.mul(axis_angle(j1, theta), q0)  # sensor 2 → sensor 1
    # thigh: slow tumbling about a random axis, plus a random start
    q1 = _quat.mul(random_quat(rng), axis_angle(unit(rng.normal(size=3)), 0.4 * np.sin(0.5 * t)))
    q2 = _quat.mul(q1, q_rel)
    j2 = _quat.rotate(_quat.conj(q0), j1)
    return t, q1, q2, j1, j2, theta


# --------------------------------------------------------------------------- private quaternions


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_private_quaternions_agree_with_pipeline_quaternion(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p, q = random_quat(rng, (5,)), random_quat(rng, (5,))
    v = rng.normal(size=(5, 3))
    np.testing.assert_allclose(_quat.mul(p, q), pq.multiply(p, q), atol=1e-12)
    np.testing.assert_allclose(_quat.rotate(p, v), pq.rotate(p, v), atol=1e-12)
    np.testing.assert_allclose(_quat.to_rotvec(p), pq.to_rotvec(p), atol=1e-9)


# --------------------------------------------------------------------------- load_reference


def test_load_reference_excerpt() -> None:
    ref = load_reference(DATA / "data_1D_02.gt_quat.first20s.csv")
    assert len(ref) == 1000 and ref.q1.shape == (1000, 4) and ref.q2.shape == (1000, 4)
    assert ref.rate_hz == pytest.approx(50.0)
    np.testing.assert_allclose(np.linalg.norm(ref.q1, axis=1), 1.0, atol=1e-12)


HEAD = "t,q1_w,q1_x,q1_y,q1_z,q2_w,q2_x,q2_y,q2_z\n"
GOOD = "0.0,1,0,0,0,1,0,0,0\n0.01,1,0,0,0,1,0,0,0\n"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty file"),
        ("t,q1_w,q1_x,q1_y,q1_z,q2_w,q2_x,q2_y\n" + GOOD, "missing column.*q2_z"),
        (HEAD + GOOD + "0.02,1,0,abc,0,1,0,0,0\n", r"row 2, column q1_y: not a number: 'abc'"),
        (HEAD + GOOD + "0.02,1,0,0,0,1,0,nan,0\n", r"row 2, column q2_y: not finite"),
        (HEAD + GOOD + "0.02,1,0,0,0,1,0,0\n", r"row 2 has 8 fields"),
        (HEAD + GOOD + "0.02,1,0,0,0,2,0,0,0\n", r"row 2, columns q2_w..q2_z: quaternion norm 2.0000"),
        (HEAD + GOOD + "0.01,1,0,0,0,1,0,0,0\n", r"strictly increasing: row 2"),
        (HEAD + "0.0,1,0,0,0,1,0,0,0\n", "at least 2 data rows"),
    ],
)
def test_load_reference_errors_name_row_and_column(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "ref.csv"
    path.write_text(text)
    with pytest.raises(ReferenceError, match=match):
        load_reference(path)
    assert issubclass(ReferenceError, ValueError)


def test_load_reference_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ReferenceError, match="cannot open"):
        load_reference(tmp_path / "nope.csv")


def test_load_reference_column_order_free(tmp_path: Path) -> None:
    path = tmp_path / "ref.csv"
    path.write_text(
        "q2_w,q2_x,q2_y,q2_z,t,q1_w,q1_x,q1_y,q1_z,extra\n1,0,0,0,0,0,1,0,0,9\n0,0,1,0,1,1,0,0,0,9\n"
    )
    ref = load_reference(path)
    np.testing.assert_array_equal(ref.t, [0.0, 1.0])
    np.testing.assert_array_equal(ref.q1[0], [0, 1, 0, 0])
    np.testing.assert_array_equal(ref.q2[1], [0, 0, 1, 0])


# --------------------------------------------------------------------------- reference axis and angle


def test_reference_axis_dfjimu_excerpt_matches_readme() -> None:
    ref = load_reference(DATA / "data_1D_02.gt_quat.first20s.csv")
    j1, j2 = reference_axis(ref.q1, ref.q2, ref.rate_hz)
    assert np.linalg.norm(j1) == pytest.approx(1.0) and np.linalg.norm(j2) == pytest.approx(1.0)
    assert j1[1] > 0.99  # signed: largest component positive (+y here)
    # the README fits one axis for both frames over the whole trial; ours is per frame, 20 s
    assert axis_error_deg(j1[None], README_AXIS_02)[0] < 1.0
    assert axis_error_deg(j2[None], README_AXIS_02)[0] < 1.0


def test_reference_angle_reproduces_gt_csv_excerpt() -> None:
    ref = load_reference(DATA / "data_1D_02.gt_quat.first20s.csv")
    j1, _ = reference_axis(ref.q1, ref.q2, ref.rate_hz)
    _, gt = load_gt(DATA / "data_1D_02.gt.first20s.csv")
    angle = reference_angle(ref.q1, ref.q2, j1)
    assert np.ptp(gt) > 100.0  # the excerpt moves
    d = angle - gt
    assert np.max(np.abs(d - np.mean(d))) < 0.05
    assert abs(np.mean(d)) < 0.05  # same zero and sign as the README's definition


def test_reference_angle_on_kept_rows_with_glitch_excerpt() -> None:
    ref = load_reference(DATA / "data_1D_01.gt_quat.rows650-849.csv")
    rec = read_csv(DATA / "data_1D_01.rows650-849.csv")
    truth = ground_truth(ref, t_imu=rec.t, gyr1=rec.gyr1, gyr2=rec.gyr2)
    assert truth.glitch_rows == [95, 96, 97, 98]
    t_gt, gt = load_gt(DATA / "data_1D_01.gt.rows650-849.csv")
    kept = ~truth.glitch
    np.testing.assert_allclose(ref.t[kept], t_gt)
    assert np.all(np.isnan(truth.angle_deg[truth.glitch]))
    d = truth.angle_deg[kept] - gt
    assert np.max(np.abs(d - np.mean(d))) < 0.1


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_reference_axis_and_angle_exact_on_synthetic_hinge(seed: int) -> None:
    rng = np.random.default_rng(seed)
    _, q1, q2, j1, j2, theta = synthetic_hinge(rng)
    e1, e2 = reference_axis(q1, q2, 100.0)
    assert axis_error_deg(e1[None], j1)[0] < 0.01
    assert axis_error_deg(e2[None], j2)[0] < 0.01
    # j1 and j2 describe the same physical axis: q_rel ⊗ j2 = j1, sign included
    q_rel = _quat.mul(_quat.conj(q1[0]), q2[0])
    np.testing.assert_allclose(_quat.rotate(q_rel, e2), e1, atol=1e-4)
    angle = reference_angle(q1, q2, e1)
    s = 1.0 if e1 @ j1 > 0 else -1.0  # the angle is right-handed about the returned axis
    d = angle - s * np.degrees(theta)
    np.testing.assert_allclose(d - d[0], 0.0, atol=1e-9)
    # relative_rate is the derivative of the angle (gyros from the orientation differences)
    gyr1 = _quat.to_rotvec(_quat.mul(_quat.conj(q1[:-1]), q1[1:])) * 100.0
    gyr2 = _quat.to_rotvec(_quat.mul(_quat.conj(q2[:-1]), q2[1:])) * 100.0
    rate = relative_rate(gyr1, gyr2, s * j1, s * j2)
    np.testing.assert_allclose(rate, np.radians(np.diff(angle)) * 100.0, atol=1e-3)  # finite steps: O(dt²)
    assert np.max(np.abs(rate)) > 3.0


def test_reference_axis_rejects_no_motion() -> None:
    q = np.tile([1.0, 0.0, 0.0, 0.0], (200, 1))
    with pytest.raises(ReferenceError, match="no knee motion"):
        reference_axis(q, q, 50.0)
    with pytest.raises(ReferenceError, match="shape"):
        reference_axis(q, q[:, :3], 50.0)


# --------------------------------------------------------------------------- glitches


def test_glitch_detector_synthetic_rule() -> None:
    t = np.arange(100) * 0.02
    angle = 30.0 * np.sin(t)
    rate = np.radians(30.0 * np.cos(t))
    bad = angle.copy()
    bad[40:43] += (50.0, -80.0, 120.0)  # a 3-row glitch
    bad[70:] += 15.0  # a genuine single jump (step in only): not a glitch
    flagged = detect_reference_glitches(t, bad, t, rate)
    assert np.flatnonzero(flagged).tolist() == [40, 41, 42]
    assert not detect_reference_glitches(t, angle, t, rate).any()


def test_glitch_detector_full_dfjimu_trials() -> None:
    for k in range(1, 6):
        base = shared_trial(k)
        ref = load_reference(base.with_name(base.name + ".gt_quat.csv"))
        rec = read_csv(base.with_name(base.name + ".csv"))
        truth = ground_truth(ref, t_imu=rec.t, gyr1=rec.gyr1, gyr2=rec.gyr2)
        assert truth.glitch_rows == ([745, 746, 747, 748] if k == 1 else []), k
        t_gt, gt = load_gt(base.with_name(base.name + ".gt.csv"))
        np.testing.assert_allclose(ref.t[~truth.glitch], t_gt)
        d = truth.angle_deg[~truth.glitch] - gt
        assert np.max(np.abs(d - np.mean(d))) < 0.1, k


# --------------------------------------------------------------------------- compare_angles


def _signal(n: int = 2000, rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / rate
    return t, 40.0 * np.sin(2 * np.pi * 0.5 * t) + 25.0 * np.sin(2 * np.pi * 1.3 * t) + 30.0


@pytest.mark.parametrize(
    ("lag", "sign", "offset"), [(0, 1, 0.0), (2, -1, 7.25), (-3, 1, -12.5), (1, -1, 170.0)]
)
def test_compare_angles_finds_injected_lag_sign_offset(lag: int, sign: int, offset: float) -> None:
    t, ref = _signal()
    est = np.full_like(ref, np.nan)
    # estimate row k + lag carries the reference of row k: ref[k] = sign·est[k+lag] + offset
    src = np.arange(t.size) - lag
    ok = (src >= 0) & (src < t.size)
    est[ok] = (ref[src[ok]] - offset) * sign
    cmp = compare_angles(t, est, t, ref)
    assert (cmp.lag_samples, cmp.sign) == (lag, sign)
    assert cmp.offset_deg == pytest.approx(offset, abs=1e-9)
    assert cmp.rmse_deg == pytest.approx(0.0, abs=1e-9)
    assert cmp.n_nan == 0 and cmp.n == cmp.n_window == t.size - abs(lag)
    expected_raw = math.sqrt(np.mean(((offset + 180.0) % 360.0 - 180.0) ** 2))
    assert cmp.rmse_no_offset_deg == pytest.approx(expected_raw, abs=1e-9)


def test_compare_angles_noise_nan_and_window() -> None:
    rng = np.random.default_rng(1)
    t, ref = _signal()
    noise = rng.normal(scale=0.5, size=t.size)
    est = ref + 3.0 + noise
    est[:300] = np.nan  # no estimate for the first 3 s
    est[1200:1210] = np.nan  # a dropout later on
    cmp = compare_angles(t, est, t, ref)
    assert cmp.n_nan == 310 and cmp.n == t.size - 310
    assert cmp.nan_fraction == pytest.approx(310 / t.size)
    assert cmp.rmse_deg == pytest.approx(0.5, rel=0.1)
    assert cmp.offset_deg == pytest.approx(-3.0, abs=0.1)
    assert cmp.rmse_no_offset_deg == pytest.approx(math.hypot(3.0, 0.5), rel=0.05)
    late = compare_angles(t, est, t, ref, t_min=10.0)
    assert late.n_window == t.size - 1000 and late.n_nan == 10
    assert "NaN 10 (" in late.describe()


def test_compare_angles_wraps_360_jumps_and_matches_times() -> None:
    t, ref = _signal()
    est = ref.copy()
    est[500:] -= 360.0  # same angle on another branch
    cmp = compare_angles(t + 0.002, est, t, ref)  # estimate clock 2 ms off: still matched row by row
    assert cmp.rmse_deg == pytest.approx(0.0, abs=1e-9) and cmp.lag_samples == 0


def test_compare_angles_all_nan_and_errors() -> None:
    t, ref = _signal(200)
    cmp = compare_angles(t, np.full_like(ref, np.nan), t, ref)
    assert math.isnan(cmp.rmse_deg) and cmp.n == 0 and cmp.n_nan == cmp.n_window == 200
    with pytest.raises(ComparisonError, match="angle_est"):
        compare_angles(t, ref[:-1], t, ref)
    with pytest.raises(ComparisonError, match="max_lag_samples"):
        compare_angles(t, ref, t, ref, max_lag_samples=-1)


# --------------------------------------------------------------------------- axis metrics


def test_axis_error_is_sign_free() -> None:
    rng = np.random.default_rng(2)
    j = unit(rng.normal(size=(50, 3)))
    np.testing.assert_allclose(axis_error_deg(j, j), 0.0, atol=1e-5)
    np.testing.assert_allclose(axis_error_deg(-j, j), 0.0, atol=1e-5)
    np.testing.assert_allclose(axis_error_deg(3.0 * j, -j), 0.0, atol=1e-5)
    tilt = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [np.nan, 0, 0]])
    np.testing.assert_allclose(axis_error_deg(tilt, np.array([1.0, 0.0, 0.0]))[:4], [0.0, 0.0, 45.0, 90.0])
    assert np.isnan(axis_error_deg(tilt, np.array([1.0, 0.0, 0.0]))[4])
    with pytest.raises(ComparisonError, match="j_true"):
        axis_error_deg(j, j[:3])


def test_axis_variability_ignores_sign_flips() -> None:
    rng = np.random.default_rng(3)
    j = np.tile([0.0, 1.0, 0.0], (400, 1))
    j[::3] *= -1.0
    v = axis_variability(j)
    np.testing.assert_allclose(v.std_xyz, 0.0, atol=1e-12)
    assert v.n == 400
    noisy = unit(np.array([0.0, 1.0, 0.0]) + rng.normal(scale=0.01, size=(400, 3)))
    v2 = axis_variability(noisy, np.arange(400) >= 100)
    assert v2.n == 300
    assert v2.std_xyz[0] == pytest.approx(0.01, rel=0.2) and v2.std_xyz[1] < 1e-3
    assert v2.angular_rms_deg == pytest.approx(math.degrees(0.01 * math.sqrt(2)), rel=0.2)


def test_settling_time() -> None:
    t = np.arange(100) * 0.1
    err = np.linspace(10.0, 0.0, 100)
    assert settling_time(t, err, 5.0) == pytest.approx(t[np.flatnonzero(err < 5.0)[0]])
    err2 = err.copy()
    err2[80] = 6.0  # a late excursion resets the clock
    assert settling_time(t, err2, 5.0) == pytest.approx(8.1)
    assert math.isnan(settling_time(t, np.full(100, 9.0), 5.0))
    assert settling_time(t, np.zeros(100), 5.0) == 0.0
    assert settling_time(t, err2, 5.0, t_start=5.0) == pytest.approx(3.1)
    err3 = err.copy()
    err3[90] = np.nan  # NaN counts as not below
    assert settling_time(t, err3, 5.0) == pytest.approx(9.1)


# --------------------------------------------------------------------------- tables


def test_rmse_table_single_and_pivot() -> None:
    rows = [
        {"trial": "a", "condition": "9D", "rmse_deg": 1.0},
        {"trial": "a", "condition": "6D", "rmse_deg": 2.0},
        {"trial": "b", "condition": "9D", "rmse_deg": 3.0},
        {"trial": "b", "condition": "6D", "rmse_deg": float("nan")},
    ]
    one = rmse_table(rows, ["condition"]).splitlines()
    assert one[0].startswith("| condition | n | mean | std | median | max | failed |")
    assert one[2] == "| 9D | 2 | 2.00 | 1.41 | 2.00 | 3.00 | 0 |"
    assert one[3] == "| 6D | 1 | 2.00 | — | 2.00 | 2.00 | 1 |"
    pivot = rmse_table(rows, ["trial", "condition"]).splitlines()
    assert pivot[0] == "| trial ╲ condition | 9D | 6D | Mean | Std | failed |"
    assert pivot[2] == "| a | 1.00 | 2.00 | 1.50 | 0.71 | 0 |"
    assert pivot[3] == "| b | 3.00 | — | 3.00 | — | 1 |"
    with pytest.raises(TableError, match="row 1 has no key 'exercise'"):
        rmse_table([{"exercise": "x", "rmse_deg": 1.0}, {"rmse_deg": 2.0}], ["exercise"])
    with pytest.raises(TableError, match="not a number"):
        rmse_table([{"exercise": "x", "rmse_deg": "bad"}], ["exercise"])


# --------------------------------------------------------------------------- validate + report


@dataclass(frozen=True)
class FakeResult:
    """Truth plus known errors, shaped like pipeline.Result."""

    t: np.ndarray
    angle_deg: np.ndarray
    j1: np.ndarray
    j2: np.ndarray
    converged: np.ndarray
    q1: np.ndarray
    q2: np.ndarray


def test_validate_truth_plus_noise_and_report_pngs(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    rec = read_csv(DATA / "data_1D_02.first20s.csv")
    ref = load_reference(DATA / "data_1D_02.gt_quat.first20s.csv")
    truth = ground_truth(ref, t_imu=rec.t, gyr1=rec.gyr1, gyr2=rec.gyr2)
    n = len(rec)
    # estimate = −(reference one row later) + 20° + 0.3° noise, NaN for the first 2 s
    angle = np.full(n, np.nan)
    angle[1:] = -truth.angle_deg[:-1] + 20.0 + rng.normal(scale=0.3, size=n - 1)
    angle[:100] = np.nan
    # axis: starts 30° off, error decays with a 1.5 s time constant
    tilt = np.radians(30.0) * np.exp(-rec.t / 1.5)
    perp = unit(np.cross(truth.j1, [1.0, 0.0, 0.0]))
    j1 = np.cos(tilt)[:, None] * truth.j1 + np.sin(tilt)[:, None] * perp
    j2 = np.tile(-truth.j2, (n, 1))  # sign-flipped, otherwise exact
    result = FakeResult(rec.t, angle, j1, j2, rec.t > 3.0, ref.q1.copy(), ref.q2.copy())
    report = validate(rec, ref, result, report_dir=tmp_path, name="trial02")
    assert (report.whole.sign, report.whole.lag_samples) == (-1, 1)
    assert report.whole.offset_deg == pytest.approx(20.0, abs=0.1)
    assert report.whole.rmse_deg == pytest.approx(0.3, rel=0.15)
    assert report.whole.n_nan == 99  # ref rows 0-98 meet NaN estimates at lag 1
    assert report.whole.n_window == 999  # ref row 999 has no estimate row 1000
    assert report.settled.n_nan == 0
    hidden = np.count_nonzero(rec.t[1:] <= 3.0)  # unconverged rows are counted, not dropped (lag 1)
    assert report.converged_only.n_nan == hidden
    assert report.converged_only.rmse_deg == pytest.approx(0.3, rel=0.15)
    # 30°·exp(−t/1.5) < 5° from t = 1.5·ln 6 = 2.69 s, < 2° from 1.5·ln 15 = 4.06 s
    assert report.axis_settle_5_s == pytest.approx(1.5 * math.log(6.0), abs=0.03)
    assert report.axis_settle_2_s == pytest.approx(1.5 * math.log(15.0), abs=0.03)
    assert report.rel_orientation_err_deg == pytest.approx(0.0, abs=1e-6)
    assert report.converged_fraction == pytest.approx(np.mean(rec.t > 3.0))
    lines = report.summary_lines()
    assert 5 <= len(lines) <= 12 and all(len(line) <= 120 for line in lines[:-1])
    assert any("whole trial: RMSE 0.3" in line for line in lines)
    assert lines[-1].endswith("trial02_angle.png, trial02_axis.png")
    assert [p.name for p in report.plots] == ["trial02_angle.png", "trial02_axis.png"]
    for p in report.plots:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_validate_rejects_mismatched_result() -> None:
    rec = read_csv(DATA / "data_1D_02.first20s.csv")
    ref = load_reference(DATA / "data_1D_02.gt_quat.first20s.csv")
    n = len(rec) - 1
    bad = FakeResult(
        rec.t[:n], np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, bool), ref.q1, ref.q2
    )
    with pytest.raises(ComparisonError, match="does not match the recording"):
        validate(rec, ref, bad)


def test_reference_dataclass_checks() -> None:
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    with pytest.raises(ReferenceError, match="strictly increasing: row 2"):
        Reference(np.array([0.0, 1.0, 1.0]), q, q)
    with pytest.raises(ReferenceError, match=r"q2 must have shape \(3, 4\)"):
        Reference(np.array([0.0, 1.0, 2.0]), q, q[:2])


def test_run_validate_end_to_end_on_excerpt(tmp_path: Path) -> None:
    report = run_validate(
        DATA / "data_1D_02.first20s.csv", DATA / "data_1D_02.gt_quat.first20s.csv", tmp_path, seed=0
    )
    assert report.name == "data_1D_02.first20s"
    assert report.whole.n + report.whole.n_nan == report.whole.n_window >= 990
    assert math.isfinite(report.settled.rmse_deg) and report.settled.n > 0
    assert report.axis_err1_deg.shape == (1000,)
    assert len(report.summary_lines()) <= 12
    assert all(p.stat().st_size > 20_000 for p in report.plots)
