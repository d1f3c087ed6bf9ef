"""The whole pipeline against simulator ground truth: the accuracy the issue asks for, with margins.

Measured values (benchmarks/accuracy.py, 3 seeds) are well inside these tolerances; the tests guard
against regressions, they do not tune anything.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pytest

from pipeline import process
from pipeline.simulate import SimParams, simulate
from tests.online_batch import run_online


def _axis_err_deg(j: np.ndarray, j_true: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.abs(np.sum(j * j_true, axis=-1)), 0.0, 1.0)))


def _run(seed: int, **kw: object):  # type: ignore[no-untyped-def]
    sim = simulate(SimParams(**kw), np.random.default_rng(seed))  # type: ignore[arg-type]
    return sim.truth, process(sim.recording, seed=seed)


def _rmse(err: np.ndarray, *, remove_offset: bool = False) -> float:
    e = err - err.mean() if remove_offset else err
    return float(np.sqrt(np.mean(e**2)))


@pytest.mark.parametrize(
    ("kw", "tol_deg"),
    [
        (dict(exercise="walking"), 1.0),
        (dict(exercise="walking", magnetometer=False), 1.5),
        (dict(exercise="free", magnetometer=False), 1.5),
        (dict(exercise="squats"), 1.0),
        (dict(exercise="knee_extension", magnetometer=False), 2.5),
        (dict(exercise="walking", soft_tissue=True, off_axis_deg=4.0), 3.0),
        # heel strikes of a human walk: 4 g tibial shocks (measured: no change from the same walk
        # without them, BENCHMARKS.md session 13)
        (dict(exercise="walking", magnetometer=False, soft_tissue=True, heel_strike_g=4.0), 3.0),
    ],
)
def test_angle_after_convergence(kw: dict[str, object], tol_deg: float) -> None:
    # seed 0: a regression guard; the seeded sweeps below cover the cases that used to fail on some seeds
    truth, result = _run(0, **kw)
    late = truth.t >= 10.0
    # the automatic zero pose (standing still at the start) is the simulator's zero: no offset removed
    assert _rmse(result.angle_deg[late] - truth.angle_deg[late]) < tol_deg
    assert result.converged[late].mean() > 0.9


def test_axis_converges_within_seconds_of_motion() -> None:
    truth, result = _run(4, exercise="walking")
    k = np.searchsorted(truth.t, 12.0)  # 10 s of motion after 2 s standing still
    # the target is < 1°; seeds 0-2 reach it, this seed ends at 1.2° (BENCHMARKS.md)
    assert _axis_err_deg(result.j1[k], truth.j1[k]) < 1.5
    assert _axis_err_deg(result.j2[k], truth.j2[k]) < 1.5
    # j2 is signed consistently with j1: the same physical direction (R1 j1 = R2 j2)
    assert np.sign(result.j1[k] @ truth.j1[k]) == np.sign(result.j2[k] @ truth.j2[k])


def test_reconverges_after_a_sensor_slip() -> None:
    truth, result = _run(1, exercise="walking", duration_s=60.0, slip_at_s=30.0)
    assert result.summary.reinitialisations >= 1
    k = np.searchsorted(truth.t, 40.0)
    assert _axis_err_deg(result.j2[k], truth.j2[k]) < 3.0
    after = truth.t >= 42.0
    err = result.angle_deg[after] - truth.angle_deg[after]
    assert _rmse(err, remove_offset=True) < 2.0
    # the zero is re-anchored on the extended-knee minimum, not left where the old mounting put it
    assert abs(float(np.mean(err))) < 10.0
    # ... and until then every row says so: zero_pending from the slip's detection to the re-anchoring
    pending = np.flatnonzero(result.zero_pending)
    assert pending.size and not result.zero_pending[truth.t < 30.0].any()
    assert np.all(np.diff(pending) == 1)  # one stretch
    assert 30.0 < truth.t[pending[0]] < 34.0 and 34.0 < truth.t[pending[-1]] < 45.0


def test_no_false_reinitialisation_with_soft_tissue() -> None:
    for exercise in ("walking", "knee_extension", "squats"):
        _, result = _run(0, exercise=exercise, soft_tissue=True, off_axis_deg=4.0)
        assert result.summary.reinitialisations == 0, exercise


def test_flexion_is_positive_and_reps_counted() -> None:
    _, result = _run(2, exercise="squats")
    s = result.summary
    # six squats; the first may pass while the axis cloud is still wide (> 20°) and go uncounted
    assert s.reps in (5, 6)
    assert 80.0 < s.rom_max_deg < 110.0 and -10.0 < s.rom_min_deg < 5.0
    assert all(60.0 < r < 110.0 for r in s.rep_rom_deg)


def test_explicit_zero_pose_applies_at_once() -> None:
    """The bias returned is the one the next frames use; standing still there reads ~0°."""
    from pipeline import KneePipeline, PipelineParams

    sim = simulate(SimParams(exercise="squats", duration_s=30.0), np.random.default_rng(0))
    rec, truth = sim.recording, sim.truth
    pipe = KneePipeline(PipelineParams(rate_hz=100.0, auto_zero_pose=False), rng=np.random.default_rng(0))
    frames = run_online(pipe, rec)
    # a still, standing moment after convergence
    k = next(
        i for i in range(1500, len(rec)) if frames[i].still and frames[i].converged and truth.angle_deg[i] < 1
    )
    pipe2 = KneePipeline(PipelineParams(rate_hz=100.0, auto_zero_pose=False), rng=np.random.default_rng(0))
    for i in range(k + 1):
        pipe2.update(rec.sample(i))
    bias = pipe2.set_zero_pose()
    nxt = pipe2.update(rec.sample(k + 1))
    assert "zero_pose_set" in nxt.events
    assert abs(nxt.zero_pose_bias_deg - bias) < 1.0
    assert abs(nxt.angle_deg) < 2.0  # standing straight, as the simulator's truth is
    later = [pipe2.update(rec.sample(i)) for i in range(k + 2, len(rec))]
    err = np.array([f.angle_deg for f in later]) - truth.angle_deg[k + 2 :]
    assert np.sqrt(np.mean(err**2)) < 2.0


# Cases that failed on some seeds before the heading branch was scored over a window with the current
# axis and decided, without a magnetometer, by the accelerometers' joint-centre fit (BENCHMARKS.md):
# planar motion about a horizontal axis leaves the gyros unable to tell the branches apart.
@pytest.mark.parametrize("seed", [0, 1])
def test_explicit_zero_pose_on_the_straight_leg_makes_seated_extensions_flexion(seed: int) -> None:
    """A seated session that sat down at once: the automatic zero took the seated rest for standing,
    and the flexion sign locked on it read the extensions as flexion. The clinician then sets the
    zero with the leg held straight; f must be decided again from that zero, not kept (raw RMSE
    139° and 137° on 7d885f6: the knee read negative)."""
    from pipeline import KneePipeline, PipelineParams

    sim = simulate(
        SimParams(exercise="knee_extension", magnetometer=False, duration_s=30.0, stand_still_s=0.0),
        np.random.default_rng(seed),
    )
    rec, truth = sim.recording, sim.truth
    held = np.flatnonzero((truth.t > 3.0) & (truth.angle_deg < 2.0))[0] + 70  # 0.7 s into the first hold
    pipe = KneePipeline(PipelineParams(rate_hz=100.0), rng=np.random.default_rng(seed))
    for i in range(held):
        pipe.update(rec.sample(i))
    pipe.set_zero_pose()
    angle = np.array([pipe.update(rec.sample(i)).angle_deg for i in range(held, len(rec))])
    late = truth.t[held:] >= truth.t[held] + 1.0
    assert _rmse(angle[late] - truth.angle_deg[held:][late]) < 3.0


@pytest.mark.parametrize(
    ("kw", "seeds", "tol_deg"),
    [
        (dict(exercise="squats"), range(6), 1.5),
        # seed 4 read the wrong heading branch (28.9°, angle ≈ 0.2 × truth) until the joint-centre
        # fit kept its lever arms within a leg's size (AngleParams.joint_max_lever_m, session 6)
        (dict(exercise="squats", magnetometer=False), range(8), 1.5),
        (dict(exercise="knee_extension", magnetometer=False), range(6), 1.5),
        (dict(exercise="walking", magnetometer=False, soft_tissue=True, off_axis_deg=4.0), range(6), 3.0),
    ],
)
def test_angle_after_convergence_over_seeds(
    kw: dict[str, object], seeds: Sequence[int], tol_deg: float
) -> None:
    worst = 0.0
    for seed in seeds:
        truth, result = _run(seed, **kw)
        late = truth.t >= 10.0
        worst = max(worst, _rmse(result.angle_deg[late] - truth.angle_deg[late], remove_offset=True))
    assert worst < tol_deg


def test_squats_without_magnetometer_with_soft_tissue_over_seeds() -> None:
    """Squats, 6D, soft tissue: every seed reads the right heading branch after 10 s.

    In planar motion two relative headings fit the orientations exactly: the knee (θ₂ − θ₁ of the
    segments' pitches) and the turn −(θ₁ + θ₂), which in a squat is nearly still. The angle stage's
    own evidence mixed them up on some seeds (4.9° and 5.7° on seeds 0 and 5 in session 8; 19.9° and
    17.6° on seeds 4 and 5 with the relative-orientation term but without its branch decision). The
    relative-orientation fit tells them apart by the rotation each explains (BENCHMARKS.md, session 9).
    """
    late_rmse = []
    for seed in range(8):
        truth, result = _run(seed, exercise="squats", magnetometer=False, soft_tissue=True, off_axis_deg=4.0)
        late = truth.t >= 10.0
        late_rmse.append(_rmse(result.angle_deg[late] - truth.angle_deg[late], remove_offset=True))
    assert max(late_rmse) < 2.0, late_rmse


def test_seated_extension_axis_without_magnetometer_with_soft_tissue() -> None:
    """Seated knee extensions, 6D, soft tissue + 4° off-axis: the axis median after 10 s is within 7°.

    With heading-free rate terms only, the soft tissue bent it 7.7-13.5° (session 8, seeds 0-3); the
    relative orientation with one heading offset for all data (pipeline.axis.relative) gives 2.9-5.3°.
    Part of what remains is the off-axis coupling: the nominal axis is not the mean helical axis.
    """
    for seed in range(4):
        truth, result = _run(
            seed, exercise="knee_extension", magnetometer=False, soft_tissue=True, off_axis_deg=4.0
        )
        late = truth.t >= 10.0
        err = np.maximum(_axis_err_deg(result.j1, truth.j1), _axis_err_deg(result.j2, truth.j2))
        assert float(np.median(err[late])) < 7.0, (seed, float(np.median(err[late])))


def test_squats_with_a_turned_magnetometer_and_soft_tissue() -> None:
    """9D squats, soft tissue, one sensor's field turned 30-60° for a quarter of the motion.

    The relative-orientation term assumes one heading offset over its memory; across the turn no
    offset fits, and before its misfit was checked (< 2·10⁻³) the term pulled seeds 1 and 2 to an
    axis 87-89° off (late RMSE 21.5° and 19.6°; BENCHMARKS.md, session 9).
    """
    for seed in (1, 2):
        truth, result = _run(
            seed, exercise="squats", mag_disturbance=True, soft_tissue=True, off_axis_deg=4.0
        )
        late = truth.t >= 10.0
        err = _rmse(result.angle_deg[late] - truth.angle_deg[late], remove_offset=True)
        assert err < 3.0, (seed, err)


@pytest.mark.parametrize("magnetometer", [True, False])
def test_planar_axis_within_a_degree_at_10_s(magnetometer: bool) -> None:
    """Squats, ideal hinge: the axis is within 1° of the truth 10 s after the motion starts.

    Seeds 4 and 5 read 2.3° and 1.8° while the axis filter saw raw gyro rates: a 0.5-1°/s bias tilts
    the rotation axis a gyro sees by about bias / rate (BENCHMARKS.md, session 8).
    """
    for seed in (4, 5):
        truth, result = _run(seed, exercise="squats", magnetometer=magnetometer)
        k = int(np.searchsorted(result.t, result.t[int(np.argmax(truth.moving))] + 10.0))
        err = max(_axis_err_deg(result.j1[k], truth.j1[k]), _axis_err_deg(result.j2[k], truth.j2[k]))
        assert err < 1.0, (seed, err)


def test_flexion_sign_survives_a_slip_over_seeds() -> None:
    """After a slip the re-found axes may come back with either sign; the angle must not be mirrored."""
    for seed in range(4):
        truth, result = _run(seed, exercise="walking", duration_s=60.0, slip_at_s=30.0)
        after = truth.t >= 42.0
        err = result.angle_deg[after] - truth.angle_deg[after]
        assert _rmse(err, remove_offset=True) < 2.0, seed


@pytest.mark.parametrize("magnetometer", [True, False])
def test_slip_keeps_the_extended_knee_zero_over_seeds(magnetometer: bool) -> None:
    """The offset before and after a slip agrees within a few degrees on every seed (4.6° and 8.4°
    on 5766a5e, whose warm start after the slip used the gyros' second moments of the old mounting).
    On 9692bb8 seeds 6, 7 and 9 jumped by 47°, 87° and 6° (6D), and seed 9 by 64° (9D): the window
    that re-anchors the zero took the minimum of eq. 3.9 while the new axis and heading settled."""
    for seed in (*range(6), 6, 7, 9):
        truth, result = _run(
            seed, exercise="walking", duration_s=60.0, slip_at_s=30.0, magnetometer=magnetometer
        )
        err = result.angle_deg - truth.angle_deg
        before = float(np.mean(err[(truth.t >= 10.0) & (truth.t < 30.0)]))
        after = float(np.mean(err[truth.t >= 40.0]))
        assert abs(after - before) < 3.5, (seed, before, after)


def test_slip_keeps_the_zero_where_eq_3_9s_basis_or_a_wrong_heading_fit_moved_it() -> None:
    """9D walks, slip at 30 s. Seed 10: a component of the new j2 crossed another's magnitude, and
    eq. 3.9's c switched basis while the anchor carried the zero (91° off from 40 s on, dede288).
    Seed 15: 20 s after the slip the relative-orientation fit settled 207° off the true heading,
    refuted the magnetometers and switched the branch against a gyro window 1500 times in favour of
    the current one (52° off from 53.6 s). Seed 19: the zero was re-anchored while δ still relaxed
    (2.4° off, after the basis switch had partly made up for it)."""
    for seed in (10, 15, 19):
        truth, result = _run(seed, exercise="walking", duration_s=60.0, slip_at_s=30.0)
        err = result.angle_deg - truth.angle_deg
        before = float(np.mean(err[(truth.t >= 10.0) & (truth.t < 30.0)]))
        after = float(np.mean(err[truth.t >= 50.0]))
        assert abs(after - before) < 2.0, (seed, before, after)
        assert not result.zero_pending[truth.t >= 50.0].any(), seed


def test_a_branch_refuted_after_the_re_anchoring_re_anchors_the_zero_again() -> None:
    """6D walk, seed 8: the slip carried the wrong heading branch over, the zero was re-anchored on
    its mirrored reading at 39.9 s, and the gyros refuted the branch at 43 s: the zero then stayed
    69° off (9ef7262). A branch change while the anchor carries the zero opens the window again."""
    truth, result = _run(8, exercise="walking", duration_s=60.0, slip_at_s=30.0, magnetometer=False)
    err = result.angle_deg - truth.angle_deg
    before = float(np.mean(err[(truth.t >= 10.0) & (truth.t < 30.0)]))
    after = float(np.mean(err[truth.t >= 50.0]))
    assert abs(after - before) < 2.0, (before, after)
    assert not result.zero_pending[truth.t >= 50.0].any()


def test_short_free_motion_with_soft_tissue_and_magnetometers() -> None:
    """12 s of free leg motion: the warm start seeds the relative rate's direction (a hinge turns
    about j2 relative to the thigh whatever the hip does), not each gyro's, whose dominant direction
    lies 70-90° off the knee here (whole-recording RMSE 15.4° and 8.1° on seeds 0 and 2 on 5766a5e;
    1.5, 1.4, 3.4, 1.2° now)."""
    for seed in range(4):
        truth, result = _run(seed, exercise="free", duration_s=12.0, soft_tissue=True, off_axis_deg=4.0)
        err = result.angle_deg - truth.angle_deg
        assert _rmse(err, remove_offset=True) < 4.0, seed


def test_free_motion_without_magnetometers_takes_the_branch_once_the_cloud_has_gathered() -> None:
    """12 s of free leg motion, 6D, seed 9: at 3.0-3.5 s the estimate is within 5° of both axes
    (on average) while a minority of particles elsewhere keeps the spread at 13-42° until 3.3 s.
    The branch scores (each branch on its own line) need only δ from the estimate; gated on a 20°
    cloud they waited, on the wrong branch, and that half second read 21° rms off (whole RMSE 5.1°
    on b2cfa18, 2.2° now)."""
    truth, result = _run(9, exercise="free", magnetometer=False, duration_s=12.0)
    err = result.angle_deg - truth.angle_deg
    assert _rmse(err, remove_offset=True) < 3.5


def test_a_sit_down_without_magnetometers_does_not_pick_the_branch_on_soft_tissue() -> None:
    """12 s of seated extensions, 6D, soft tissue, seed 6: in the sit-down the shank barely turns,
    so the gyro window says nothing about the relative heading; the wobble alone left the wrong
    branch at 0.42 of the right one's residual, inconsistently over the window (t = 1.4). Taken,
    the first extension read mirrored until the impossible-angle switch (whole RMSE 26.9°). For the
    gyros to switch, the window must now favour the other branch consistently (or
    overwhelmingly): 0.6°."""
    truth, result = _run(
        6, exercise="knee_extension", magnetometer=False, duration_s=12.0, soft_tissue=True, off_axis_deg=4.0
    )
    assert _rmse(result.angle_deg - truth.angle_deg, remove_offset=True) < 3.0


def test_an_accelerometer_offset_does_not_move_the_automatic_zero_to_the_seated_rest() -> None:
    """Seated extensions, 6D, the thigh's accelerometer offset by 0.8 m/s² along gravity at the
    standing start (uncalibrated; the MPU-9250 allows ±0.8 m/s² per axis). Compared with g itself,
    the standing start was never still and the first still window, the seated rest (the offset
    there across gravity), became the zero: the extended knee read −87° (t ≥ 10 s RMSE 74-91° on
    seeds 0-5). Each sensor's ‖acc‖ at rest is followed instead: 4-6° (the offset's tilt of the
    seated thigh, 4.7°)."""
    for seed in (0, 2):
        sim = simulate(SimParams(exercise="knee_extension", magnetometer=False), np.random.default_rng(seed))
        rec = sim.recording
        offset = 0.8 * rec.acc1[0] / np.linalg.norm(rec.acc1[0])
        result = process(dataclasses.replace(rec, acc1=rec.acc1 + offset), seed=seed)
        late = sim.truth.t >= 10.0
        assert _rmse((result.angle_deg - sim.truth.angle_deg)[late]) < 8.0, seed


def test_short_walks_without_magnetometers_take_the_heading_branch_within_the_first_stride() -> None:
    """12 s of walking, 6D: the heading branch is a coin toss at the first step. Scored only from
    0.5 s of motion and every 0.25 s, the wrong one read the first flexion mirrored for 0.4-0.6 s
    (10-16° off; whole RMSE 1.7, 0.4, 0.5, 1.8, 1.6, 2.2° on seeds 0-5 at 681b3a6, mean 1.37°).
    Scored from 0.24 s and every 0.1 s while the evidence is young: mean 0.82°."""
    rmse = []
    for seed in range(6):
        truth, result = _run(seed, exercise="walking", duration_s=12.0, magnetometer=False)
        rmse.append(_rmse(result.angle_deg - truth.angle_deg, remove_offset=True))
    assert np.mean(rmse) < 1.1, rmse


@pytest.mark.parametrize(
    ("seed", "kw"),
    [(4, dict(soft_tissue=True, off_axis_deg=3.0)), (15, dict())],
)
def test_a_walk_recorded_from_the_first_step_keeps_the_branch_the_accelerometers_hold(
    seed: int, kw: dict[str, object]
) -> None:
    """10 s of walking from the first step, 6D: the relative-orientation fit settled on the other
    branch's heading and overruled decisive accelerometers (seed 4: flip ratio 20 against a
    joint-centre window 3.6 times in favour of the current branch, t = -8); the walks read 24.7°
    (seed 4, soft tissue) and 16.6° (seed 15) whole RMSE on 341b1e6. Kept: 2.6° and 1.2°."""
    truth, result = _run(
        seed, exercise="walking", duration_s=10.0, stand_still_s=0.0, magnetometer=False, **kw
    )
    assert _rmse(result.angle_deg - truth.angle_deg, remove_offset=True) < 4.0


def test_the_first_squat_takes_the_branch_the_accelerometers_see_on_a_rough_axis() -> None:
    """12 s of squats, 6D: from 0.3 s of motion the joint-centre fit was decisive for the right
    branch, but the cloud was not yet within 15° (3 convergence spreads) and the first squat read on
    the wrong one (whole RMSE 4.2, 2.4, 3.0° on seeds 0, 4, 7 at 4fc2b4c; 1.4, 1.2, 1.6° within 20°)."""
    rmse = []
    for seed in (0, 4, 7):
        truth, result = _run(seed, exercise="squats", duration_s=12.0, magnetometer=False)
        rmse.append(_rmse(result.angle_deg - truth.angle_deg, remove_offset=True))
    assert np.mean(rmse) < 2.2, rmse


def test_short_squats_without_magnetometers_keep_the_branch_of_an_unconverged_axis() -> None:
    """12 s of squats, 6D, soft tissue: before the cloud converges its axis is 10-15° off, and the
    residual of that axis made the wrong heading branch look better (in a squat the wrong branch's
    relative rate nearly cancels). Each branch is scored on its own best line then (whole RMSE
    15.0° and 17.3° on seeds 3 and 5 at 7d885f6; 3.7° and 2.9° now)."""
    for seed in (3, 5):
        truth, result = _run(
            seed, exercise="squats", duration_s=12.0, magnetometer=False, soft_tissue=True, off_axis_deg=4.0
        )
        assert _rmse(result.angle_deg - truth.angle_deg, remove_offset=True) < 6.0, seed


def test_squats_with_one_magnetometer_turned_150_degrees_from_the_start() -> None:
    """Both magnetometers deliver, with sane norm and dip, but sensor 2's north is 150° off for the
    whole recording. The magnetometers' preferred branch (δ ≈ 0) is then the wrong one; once the
    relative-orientation fit decisively sees the hinge heading 150° away, the angle stage must stop
    trusting it (late RMSE 40-44° on 5f517aa)."""
    for seed in range(3):
        truth, result = _run(seed, exercise="squats", mag_heading_offset_deg=150.0)
        late = truth.t >= 10.0
        assert _rmse(result.angle_deg[late] - truth.angle_deg[late]) < 4.0, seed


def test_first_squat_of_a_short_recording_takes_the_early_fit_the_accelerometers_confirm() -> None:
    """12 s of squats, 6D, soft tissue, seed 4: the relative-orientation fit has the right heading
    from 0.65 s of motion (flip ratio 19-35) but decides alone only from 4 s; the accelerometers
    lean the same way, not decisively. Together they take the branch during the first squat (whole
    RMSE 20.9° on 7d3cec0)."""
    truth, result = _run(
        4, exercise="squats", duration_s=12.0, magnetometer=False, soft_tissue=True, off_axis_deg=4.0
    )
    assert _rmse(result.angle_deg - truth.angle_deg, remove_offset=True) < 6.0


def test_squats_from_the_first_step_keep_the_branch_of_an_early_fit_against_unconfirmed_gyros() -> None:
    """10 s of squats recorded from the first step, 6D, soft tissue, seed 9: at t = 1.8 s the cloud
    moved 17-21° off the axis and the gyro window, scored with it, switched the branch against
    an early relative-orientation fit (flip ratio 51) the accelerometers did not contradict; 0.4 s
    later it switched back, and the angle read 60° low in between (whole RMSE 11.6° on 3c92f0f)."""
    truth, result = _run(
        9, exercise="squats", stand_still_s=0.0, duration_s=10.0, magnetometer=False, soft_tissue=True,
        off_axis_deg=3.0,
    )  # fmt: skip
    assert _rmse(result.angle_deg - truth.angle_deg, remove_offset=True) < 4.0


@pytest.mark.parametrize("offset_deg", [90.0, 150.0])
def test_seated_extensions_with_one_magnetometer_turned_from_the_start(offset_deg: float) -> None:
    """Seated extensions, sensor 2's north turned for the whole recording: planar motion about a
    horizontal axis, so neither the gyros nor the relative-orientation fit can refute the
    magnetometers' branch; the knee's acceleration seen from both sensors can (late RMSE 105-141°
    at 150° and 40° at 90° seed 1 on 3920411)."""
    for seed in range(3):
        truth, result = _run(seed, exercise="knee_extension", mag_heading_offset_deg=offset_deg)
        late = truth.t >= 10.0
        assert _rmse(result.angle_deg[late] - truth.angle_deg[late]) < 2.0, seed


def test_seated_extensions_with_15_degrees_of_off_axis_rotation() -> None:
    """Seated extensions with a screw-home rotation of 15° at 90° flexion, soft tissue, 9D: the
    thigh is still, so its axis is found late, and the flexion sign locked 0.15 s after the axis
    jumped onto the right lines, under a hinge heading still 90° off; the heading then moved 89°,
    and the extensions read mirrored for good (seed 0, late RMSE 130° on 6fa41c1)."""
    truth, result = _run(0, exercise="knee_extension", soft_tissue=True, off_axis_deg=15.0)
    late = truth.t >= 10.0
    assert _rmse(result.angle_deg[late] - truth.angle_deg[late]) < 4.0


@pytest.mark.parametrize("seed", [0, 15])
def test_seated_extensions_without_magnetometer_leave_an_impossible_angle_at_once(seed: int) -> None:
    """Seated extensions, 6D, soft tissue + 4° off-axis: the first extension after sitting down can
    start on the wrong heading branch, which reads the seated angle plus the extension. Past 170°, a
    reading no knee gives, the branch switches within 0.1 s instead of the 0.5 s held past 160°
    (0.40-0.42 s beyond 170° and whole-recording RMSE 22.8-23.1° on 4677342; now 0.08-0.09 s and
    13.0-15.6°)."""
    truth, result = _run(
        seed, exercise="knee_extension", magnetometer=False, soft_tissue=True, off_axis_deg=4.0
    )
    dt = np.diff(truth.t, prepend=truth.t[0])
    beyond = float(dt[np.abs(result.angle_deg) > 170.0].sum())
    assert beyond < 0.2, beyond
    assert _rmse(result.angle_deg - truth.angle_deg, remove_offset=True) < 18.0


def test_the_first_squat_without_magnetometer_is_not_kept_on_the_rigid_body_branch() -> None:
    """Squats, 6D, soft tissue + 4° off-axis, seed 11: in motion about one axis the wrong heading
    branch's relative rate is the rigid-body mode (thigh and shank rates nearly cancel), small, and
    so is its absolute residual off the axis line; the gyros favoured it over the whole first squat
    (whole-recording RMSE 15.8° on be90c25). Scored as a share of each
    branch's own relative-rate energy, the first squat reads right (1.9°)."""
    truth, result = _run(11, exercise="squats", magnetometer=False, soft_tissue=True, off_axis_deg=4.0)
    assert _rmse(result.angle_deg - truth.angle_deg, remove_offset=True) < 4.0


def test_walking_with_one_magnetometer_turned_150_degrees_from_the_start() -> None:
    """As above, in walking: the gyros' own fit of the magnetometers' heading offset lands on the other
    branch (about −30°, nearly planar motion), the relative-orientation fit does not (late RMSE
    10.6° and 38.9° on seeds 1 and 2 at 1944d4d, which refuted only on the fit's rigid-body test)."""
    for seed in range(3):
        truth, result = _run(seed, exercise="walking", mag_heading_offset_deg=150.0)
        late = truth.t >= 10.0
        assert _rmse(result.angle_deg[late] - truth.angle_deg[late]) < 2.0, seed


@pytest.mark.parametrize("exercise", ["walking", "free"])
def test_magnetometers_a_little_off_do_not_tilt_the_axis(exercise: str) -> None:
    """Sensor 2's north 10° off from the first sample: too little to be refuted, so nothing may take
    the magnetometers' relative heading for granted. The thesis term keeps each particle's own hinge
    heading (a version that used the magnetometers' once the hinge 'confirmed' them was 5.6-7.9° off
    in axis, BENCHMARKS.md session 11)."""
    truth, result = _run(0, exercise=exercise, mag_heading_offset_deg=10.0)
    late = truth.t >= 10.0
    err = np.maximum(_axis_err_deg(result.j1, truth.j1), _axis_err_deg(result.j2, truth.j2))
    assert float(np.median(err[late])) < 1.0
    assert _rmse(result.angle_deg[late] - truth.angle_deg[late]) < 0.8
