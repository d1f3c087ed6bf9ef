"""The angle stage alone (``pipeline.angle.angle_step``) on hand-built poses."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

import pipeline.angle as angle_stage
import pipeline.angle_state as state
from pipeline.eq39 import rotz_matrix
from pipeline.zero_pose import zero_pose_angle

# the thigh sensor pitched and turned since the zero pose, the knee flexed 40° about sensor 1's y axis;
# sensor 2 mounted at an arbitrary rotation M on the shank
M = Rotation.from_euler("xyz", [20, -50, 70], degrees=True).as_matrix()
R1_ZERO, R2_ZERO = np.eye(3), M
R1 = Rotation.from_euler("YZ", [30, 60], degrees=True).as_matrix()
R2 = R1 @ Rotation.from_euler("y", 40, degrees=True).as_matrix() @ M
J1 = np.array([0.0, 1.0, 0.0])
J2 = M.T @ J1


class Stage:
    """One angle-stage state fed the same still pose sample after sample (rates zero)."""

    def __init__(self) -> None:
        self.cfg = state.AngleParams().to_array()
        self.st, self.zq, _ = state.new_angle_state()
        self.zq[state.ZQ1] = Rotation.from_matrix(R1_ZERO).as_quat(scalar_first=True)
        self.zq[state.ZQ2] = Rotation.from_matrix(R2_ZERO).as_quat(scalar_first=True)
        self.scratch = [np.empty((3, 3)), np.empty((6, 3)), np.empty(3)]
        self.j1 = J1.copy()
        self.m, self.j2 = M, J2  # sensor 2's mounting on the shank and its axis (a slip changes both)

    def step(
        self, delta_deg: float, *, converged: bool, spread_deg: float = 10.0, flex_deg: float = 40.0
    ) -> float:
        """One 10 ms sample with the hinge heading δ now at ``delta_deg`` and the knee at ``flex_deg``
        (the thigh as in R1); returns the output, deg."""
        prev = self.st[state.A_DELTA_FULL]
        self.st[state.A_DELTA_FULL] = math.radians(delta_deg)
        rz = np.empty((3, 3))
        rotz_matrix(self.st[state.A_DELTA_FULL], rz)
        r2c, work, j2s = self.scratch
        zero = np.zeros(3)
        r2 = R1 @ Rotation.from_euler("y", flex_deg, degrees=True).as_matrix() @ self.m
        angle_stage.angle_step(
            self.cfg, self.st, self.zq, R1, r2, self.j1, self.j2, zero, zero, 0.01, converged,
            math.radians(spread_deg), r2c, rz, work, j2s, prev,
        )  # fmt: skip
        return math.degrees(self.st[state.A_ALPHA])


def test_the_pose_reads_its_flexion_with_the_right_heading() -> None:
    assert math.isclose(Stage().step(0.0, converged=False), 40.0, abs_tol=1e-9)


def test_a_heading_correction_on_a_new_axis_reaches_the_output_at_once() -> None:
    """δ learned on an earlier, wrong axis (30° off) is corrected in one sample while the new axis is
    roughly known but not yet converged: the output must not lag behind (it read 52.7° with δ = 30°,
    and took the 0.3 s fusion time constant to come back: 52.3° after the correcting sample)."""
    stage = Stage()
    for _ in range(200):  # 2 s at rest with the old δ: the output has settled on what it implies
        wrong = stage.step(30.0, converged=False)
    assert wrong > 50.0
    assert math.isclose(stage.step(0.0, converged=False), 40.0, abs_tol=0.1)
    # and stays there
    for _ in range(20):
        held = stage.step(0.0, converged=False)
    assert math.isclose(held, 40.0, abs_tol=0.1)


def test_an_unknown_axis_keeps_the_fusion_low_pass() -> None:
    """With the cloud still wide (40°), δ's moves follow an axis that means nothing yet: they are
    low-passed like the rest of eq. 3.9 (passing them through made the first second of the real hinge
    worse)."""
    stage = Stage()
    for _ in range(200):
        stage.step(30.0, converged=False, spread_deg=40.0)
    assert stage.step(0.0, converged=False, spread_deg=40.0) > 50.0


def _zero_angle(zq2_heading_deg: float, delta_deg: float, own: bool) -> float:
    """Eq. 3.9 at the zero pose (deg) with sensor 2's zero orientation turned about the vertical."""
    zq = np.zeros((6, 4))
    zq[state.ZQ1] = Rotation.from_matrix(R1_ZERO).as_quat(scalar_first=True)
    turned = Rotation.from_euler("z", zq2_heading_deg, degrees=True).as_matrix() @ R2_ZERO
    zq[state.ZQ2] = Rotation.from_matrix(turned).as_quat(scalar_first=True)
    rz = np.empty((3, 3))
    rotz_matrix(math.radians(delta_deg), rz)
    return math.degrees(zero_pose_angle(zq, rz, J1, J2, np.empty((6, 3)), own))


def test_the_zero_pose_keeps_its_angle_when_a_heading_moves_after_it() -> None:
    """Sensor 2's north at the zero pose differs from today's (gyro drift without magnetometer, or
    magnetometers dropped as out of their gyroscopes' frames): with its own hinge heading the zero
    pose reads what it read in today's frames; with today's δ it did not."""
    here = _zero_angle(0.0, 0.0, own=True)
    assert math.isclose(here, _zero_angle(0.0, 0.0, own=False), abs_tol=1e-9)
    for heading in (35.0, -120.0):
        assert math.isclose(_zero_angle(heading, 0.0, own=True), here, abs_tol=1e-9)
        assert abs(_zero_angle(heading, 0.0, own=False) - here) > 1.0
        # today's δ is right only where it undoes that turn
        assert math.isclose(_zero_angle(heading, -heading, own=False), here, abs_tol=1e-9)


def _steps(stage: Stage, n: int, delta_deg: float, spread_deg: float) -> float:
    """``n`` converged samples; the stage's clock advances as ``heading_and_branch`` would move it
    (the ring of 1 s minima before a slip runs on it). Returns the last output, deg."""
    for _ in range(n):
        stage.st[state.A_T] += 0.01
        out = stage.step(delta_deg, converged=True, spread_deg=spread_deg)
    return out


def _slipped_stage(low_delta_deg: float) -> tuple[Stage, float]:
    """7 s converged at δ = 0 (the ring holds minima of 40°), then a slip: re-initialisation, and the
    new axis re-converges (a tight cloud) at once. Returns the stage and how much δ = ``low_delta_deg``
    lowers the reading, deg (< 0: a lower angle)."""
    probe = Stage()
    at_zero = probe.step(0.0, converged=False)
    for _ in range(300):  # the output settles on what δ implies (0.3 s fusion)
        low = probe.step(low_delta_deg, converged=False)
    stage = Stage()
    _steps(stage, 700, 0.0, 0.5)
    angle_stage.note_reinitialisation(stage.st)
    assert math.isclose(math.degrees(stage.st[state.A_PRE_MIN]), 40.0, abs_tol=1e-6)
    _steps(stage, 1, 0.0, 0.5)  # re-converged: the window after the slip opens
    assert stage.st[state.A_ANCHOR_PENDING] == 0.0 and stage.st[state.A_WIN_LEFT] > 0.0
    return stage, low - at_zero


def test_after_a_slip_the_zero_waits_for_a_settled_axis() -> None:
    """While the new cloud is still wide (spread 3° > 0.4 × 5°) its angle's offset moves: the window
    that re-anchors the zero must not take a minimum from then. Here the offset first reads the
    angle 13.7° low and then right, both while the cloud is wide; the settled seconds read it right,
    so the zero must not move (9692bb8 kept the early minimum and moved the zero 13.7° up)."""
    stage, low = _slipped_stage(-30.0)
    assert low < -10.0
    _steps(stage, 300, -30.0, 3.0)  # 3 s unsettled: the output follows eq. 3.9 to the low reading
    _steps(stage, 200, 0.0, 3.0)  # 2 s still unsettled, the offset back where it belongs
    out = _steps(stage, 600, 0.0, 0.5)  # 6 s settled: the window's 4 s
    assert stage.st[state.A_WIN_LEFT] <= 0.0  # re-anchored
    assert math.isclose(out, 40.0, abs_tol=0.2)


def test_after_a_slip_the_zero_comes_back_even_if_the_axis_never_settles() -> None:
    """A cloud that stays wider than the settled limit still gets its zero back, WIN_MAX_WAIT_S after
    re-convergence: the minimum of the last window then matches the one before the slip."""
    stage, low = _slipped_stage(-30.0)
    out = _steps(stage, int(angle_stage.WIN_MAX_WAIT_S * 100) - 100, -30.0, 3.0)
    assert stage.st[state.A_WIN_LEFT] > 0.0  # still waiting, on the low reading
    assert out < 40.0 + 0.5 * low
    out = _steps(stage, int((state.WIN_S + 2.0) * 100), -30.0, 3.0)
    assert stage.st[state.A_WIN_LEFT] <= 0.0
    assert math.isclose(out, 40.0, abs_tol=0.2)  # the zero moved so its minimum is the old 40°


def test_after_a_slip_a_new_basis_for_eq_3_9s_c_does_not_move_the_zero() -> None:
    """Eq. 3.9 builds c from the basis axis least aligned with j: J1 = (0, 1, 0) ties x and z, and
    a wobble of 1e-4 switches between them, which shifts eq. 3.9 by a constant (90° here). Before a
    slip the zero pose, evaluated with the same c, takes it out; after one the anchor carries the
    zero, and the shift stayed in the output (9D walk seed 10: the zero 91° off for good)."""
    stage, _ = _slipped_stage(-30.0)
    out = _steps(stage, 600, 0.0, 0.5)
    assert stage.st[state.A_WIN_LEFT] <= 0.0 and math.isclose(out, 40.0, abs_tol=0.2)
    for wobble in (1e-4, -1e-4, 0.0, 1e-4):
        stage.j1 = np.array([wobble, 1.0, 0.0]) / math.hypot(wobble, 1.0)
        assert math.isclose(_steps(stage, 50, 0.0, 0.5), 40.0, abs_tol=0.2), wobble


def test_after_a_slip_the_zero_waits_for_a_settled_heading() -> None:
    """The new cloud is tight at once, but δ still relaxes onto it (from -10° to 0° over 8 s): the
    angle's offset moves with δ, and a window minimum taken meanwhile would put the zero off (9D walk
    seed 19: 6.3°). The window starts again while δ moves more than WIN_DELTA_TOL within it."""
    stage, low = _slipped_stage(-10.0)
    assert low < -2.0
    for k in range(800):
        _steps(stage, 1, -10.0 + 10.0 * k / 800, 0.5)
    assert stage.st[state.A_WIN_LEFT] > 0.0  # not re-anchored while δ moved
    out = _steps(stage, 600, 0.0, 0.5)
    assert stage.st[state.A_WIN_LEFT] <= 0.0
    # the last window started with δ within WIN_DELTA_TOL of its end: so much of the offset remains
    assert abs(out - 40.0) < 0.2 * abs(low), (out, low)


def test_after_a_slip_f_follows_the_kept_axis_back_onto_its_line() -> None:
    """The zero is anchored on a tight cloud that is still in a wrong mode: the kept (thigh) axis 36°
    off its old line, reversed, too far to tell f by. When the cloud reaches the axis, j1 reversed,
    f must follow (eq. 3.9 changes sign with both axes): the knee then flexing from 40° to 60° must
    read 60°, not 20° (9D walk seed 17 read mirrored after its slip, its zero 58° off)."""
    stage = Stage()
    _steps(stage, 700, 0.0, 0.5)
    angle_stage.note_reinitialisation(stage.st)
    # sensor 2 slipped: a new mounting, its axis far from its old line (|cos| < 0.5), and found
    stage.m = M @ Rotation.from_euler("y", 75.0, degrees=True).as_matrix()
    stage.j2 = stage.m.T @ J1
    assert abs(float(stage.j2 @ J2)) < 0.5
    tilt = Rotation.from_euler("x", 36.0, degrees=True).as_matrix()
    stage.j1 = -(tilt @ J1)  # reversed and 36° off: |cos| = 0.81 < SAME_AXIS_COS
    _steps(stage, 1, 0.0, 0.5)  # re-converged: anchored, f kept
    f_anchored = stage.st[state.A_FLEX]
    stage.j1 = -J1.copy()  # the cloud on the axis, j1 reversed
    _steps(stage, 600, 0.0, 0.5)  # the window's 4 s and more, at 40°
    assert stage.st[state.A_FLEX] == -f_anchored
    assert stage.st[state.A_WIN_LEFT] <= 0.0
    for k in range(1, 201):  # flex to 60° over 1 s, then hold (the gyro rates are zero here: the
        # output follows eq. 3.9 through the fusion's 0.3 s low-pass)
        stage.st[state.A_T] += 0.01
        out = stage.step(0.0, converged=True, spread_deg=0.5, flex_deg=40.0 + 0.2 * min(k, 100))
    assert math.isclose(out, 60.0, abs_tol=1.0), out


def _locked_stage() -> Stage:
    """Flexed from 0° to 40° on a tight cloud at δ = 0: f is locked positive."""
    stage = Stage()
    for k in range(1, 101):
        stage.st[state.A_T] += 0.01
        stage.step(0.0, converged=True, spread_deg=0.5, flex_deg=0.4 * k)
    assert stage.st[state.A_FLEX_LOCKED] == 1.0 and stage.st[state.A_FLEX] == 1.0
    return stage


def test_a_heading_that_jumps_after_the_lock_decides_f_again() -> None:
    """f was locked under a δ that then jumps by 80° (δ relaxing onto an axis that had just jumped
    moved 89° in 0.5 s in a seated extension with 15° of off-axis rotation, which then read mirrored
    for good, 130° RMSE): the excursions f was decided on were measured in another geometry. Under
    the new δ the flexed knee reads −29° in eq. 3.9; with f decided again the output is flexion,
    with the old f it stayed at −29° (a knee 29° hyper-extended)."""
    stage = _locked_stage()
    for _ in range(200):
        stage.st[state.A_T] += 0.01
        out = stage.step(-80.0, converged=True, spread_deg=0.5, flex_deg=40.0)
    assert stage.st[state.A_FLEX] == -1.0
    assert math.isclose(out, 28.6, abs_tol=1.0), out


def test_a_heading_that_drifts_keeps_the_locked_f() -> None:
    """δ drifting 40° over 80 s (a 6D heading drift, 0.5°/s) never re-decides f."""
    stage = _locked_stage()
    for k in range(1, 8001):
        stage.st[state.A_T] += 0.01
        stage.step(0.005 * k, converged=True, spread_deg=0.5, flex_deg=40.0)
    assert stage.st[state.A_FLEX_LOCKED] == 1.0 and stage.st[state.A_FLEX] == 1.0


def test_excursions_read_under_a_wide_cloud_do_not_hold_f_once_it_is_tight() -> None:
    """Under a wide cloud (36°) the first excursion reads mirrored (−25°, as a wrong axis can read
    it) and f follows it; then, the cloud tight (7°, not yet tight enough to lock f), the knee flexes
    to 20°. f must follow that excursion, not stay on the larger one of the wide cloud: before the
    rule it read −20° (the real hinge mounted at random, trial 5, seed 0: f mirrored for 0.6 s)."""
    stage = Stage()
    for k in range(100):  # 0 → −25° → 0 in eq. 3.9, on a wide cloud
        stage.step(0.0, converged=False, spread_deg=36.0, flex_deg=-25.0 * math.sin(math.pi * k / 99))
    assert stage.st[state.A_FLEX] == -1.0  # followed the only excursion there was
    for k in range(1, 151):  # to 20° and held there (the harness's rates are zero: the fusion lags)
        out = stage.step(0.0, converged=False, spread_deg=7.0, flex_deg=0.4 * min(k, 50))
    assert stage.st[state.A_FLEX_LOCKED] == 0.0  # below the 30° lock: the follow rule decided
    assert stage.st[state.A_FLEX] == 1.0
    assert math.isclose(out, 20.0, abs_tol=1.0), out


def test_stillness_follows_each_accelerometers_norm_at_rest() -> None:
    """``still_step``: a still sensor reading 0.8 m/s² over g (an uncalibrated offset along gravity)
    counts as still within a third of a second, as it stays; a jolt of 1 m/s² along gravity does not
    (sideways it barely changes the norm), nor do rates above the limit; a reading 3 m/s² off g is
    no offset and never counts."""
    from pipeline.zero_pose import still_rows

    n = 200  # 2 s at 100 Hz
    t = np.arange(n) * 0.01
    g = np.zeros((n, 3))
    a1 = np.tile([0.0, 0.0, 9.81], (n, 1))
    a2 = np.tile([0.0, 0.0, 9.81 + 0.8], (n, 1))
    still = still_rows(0.15, 0.6, np.full(2, 9.81), math.nan, t, g, g, a1, a2)
    assert not still[0]
    assert 0.2 < t[np.argmax(still)] < 0.35
    assert still[np.argmax(still) :].all()
    rest = np.full(2, 9.81)
    still_rows(0.15, 0.6, rest, math.nan, t, g, g, a1, a2)
    jolt = a2.copy()
    jolt[100:110, 0] += 1.0  # sideways: 0.05 m/s² in norm, still
    jolt[150:160, 2] += 1.0
    s2 = still_rows(0.15, 0.6, rest.copy(), t[-1], t + 2.0, g, g, a1, jolt)
    assert s2[:150].all() and not s2[150:160].any()
    turning = g.copy()
    turning[:, 1] = 0.2
    assert not still_rows(0.15, 0.6, rest.copy(), t[-1], t + 2.0, turning, g, a1, a2).any()
    far = np.tile([0.0, 0.0, 9.81 + 3.0], (n, 1))
    assert not still_rows(0.15, 0.6, np.full(2, 9.81), math.nan, t, g, g, a1, far).any()
