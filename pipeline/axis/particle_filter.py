"""Sequential importance sampling of the knee axis (thesis 3.4) with the machinery of thesis 3.4.3.

State: one particle is a pair of unit vectors (j1 in sensor-1 coordinates, j2 in sensor-2 coordinates);
the thesis's (θ1, φ1, θ2, φ2) are the spherical coordinates of the same pair. The process model is
static, x_k = x_{k-1} + N(0, σ²) (eq. 3.4); as measured in the feasibility study, the noise is applied
only when particles are resampled (*separate roughening*), which keeps the cloud smooth and is cheap.

Per informative sample (either gyro moving): log-weights += tempered log-likelihood of the measurement
model; ESS = 1/Σw² (eq. 3.8) below a fraction of N triggers residual systematic resampling, then
roughening of the resampled particles with a Gordon-style scale K·E·N^(-1/d) (E the cloud's current
angular spread, d = 4). Divergence: the best particle's normalised residual, averaged over the last
seconds of motion, above a threshold ⇒ re-initialisation (a sensor slipped or was re-strapped).

What the thesis leaves open, handled here:
- j and −j satisfy the constraint alike: the estimate is the principal eigenvector of Σ wᵢ jᵢ jᵢᵀ,
  power-iterated from the previous estimate so its sign is continuous over time;
- convergence from nothing within seconds: an annealed (wider) likelihood for the first seconds of
  motion and a warm start that injects particles around the dominant direction of the relative
  angular rate (with both magnetometers) or of each gyroscope;
- rate independence: the log-likelihood is scaled by dt / dt_ref, so evidence accrues per second,
  not per sample, at 40-300 Hz alike;
- memory: a static-parameter filter forgets what resampling and roughening jitter away. The hinge in
  the relative orientation (``pipeline.axis.relative``) has sufficient statistics over all recent
  data: it adds a per-sample term to the weights, makes roughening a Metropolis-Hastings move, and its
  own fit is offered to the cloud and judges the window refinements.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.axis.filter_state import (
    C_ANNEAL_GAIN,
    C_ANNEAL_TAU,
    C_CONV_SPREAD,
    C_DIV_MIN_MOTION,
    C_DIV_RATIO,
    C_DIV_TAU,
    C_DIV_THRESH,
    C_DT_REF,
    C_ESS_FRAC,
    C_GN_CHECK_EVERY,
    C_GN_CHECK_GAIN,
    C_GN_CHECK_MIN_DEG,
    C_GN_EVERY,
    C_GN_FRAC,
    C_GN_ITERS,
    C_GN_MIN,
    C_GN_ON,
    C_GN_PLANAR,
    C_GN_SPACING,
    C_HYBRID_W,
    C_KAPPA,
    C_MAX_DT,
    C_MH_FIT_S,
    C_MH_GATE,
    C_MH_OBS_MIN,
    C_MH_ON,
    C_MH_PRIOR,
    C_MH_TAU,
    C_MODEL,
    C_ORI_BRANCH_S,
    C_ORI_EVERY,
    C_ORI_MAX_MIS,
    C_ORI_MIN_VAR,
    C_ORI_OFFER_VAR,
    C_ORI_PRIOR,
    C_ORI_SIGMA,
    C_ORI_TAU,
    C_ORI_W,
    C_PLANAR_DOM,
    C_PLANAR_GAIN,
    C_ROUGH_K,
    C_ROUGH_MAX,
    C_ROUGH_MIN,
    C_SCHEME,
    C_SIGMA0,
    C_STILL_GYR,
    C_WARM_FRAC,
    C_WARM_MIN_DOM,
    C_WARM_REL,
    C_WARM_SIGMA,
    C_WARM_TAU,
    C_WARM_WINDOW,
    EV_CONVERGED,
    EV_REINIT,
    EV_RESAMPLED,
    EV_SKIPPED,
    S_BUF_N,
    S_BUF_POS,
    S_BUF_T,
    S_CHECKS,
    S_CONVERGED,
    S_DIV,
    S_DIV_BASE,
    S_DIV_BASE_W,
    S_DOM1,
    S_DOM2,
    S_GN_MOVES,
    S_LAST_BEST,
    S_MH_ACCEPTED,
    S_MH_FIT_T,
    S_MH_OBS,
    S_MH_PSI,
    S_MH_TRIED,
    S_MH_W,
    S_ORI_FLIP,
    S_ORI_MIS,
    S_ORI_MOVES,
    S_ORI_PSI,
    S_ORI_SINCE,
    S_ORI_VAR,
    S_RATE1,
    S_RATE2,
    S_REINITS,
    S_RESAMPLES,
    S_SINCE_GN,
    S_SPREAD1,
    S_SPREAD2,
    S_T_MOTION,
)
from pipeline.axis.model import (
    HYBRID,
    SEEL,
    THESIS,
    own_heading_loglik,
    seel_loglik,
    thesis_loglik,
)
from pipeline.axis.moves import (
    accumulate,
    axis_cost,
    fit_heading,
    heading_observability,
    metropolis_correct,
    refresh,
)
from pipeline.axis.refine import B_G1, B_G2, B_W, refine_seel, seel_window_cost
from pipeline.axis.relative import (
    R_W,
    accumulate_relative,
    fit_relative,
    orientation_loglik,
    profile_headings,
    relative_cost,
)
from pipeline.axis.resampling import effective_sample_size, resample
from pipeline.axis.sphere import (
    dominant_direction,
    draw_around,
    draw_uniform,
    principal_axis,
    rotate,
    to_columns,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: while the refinement window holds fewer than refine_min_samples rows, the relative-orientation fit
#: is offered to the cloud every this many new rows (0.1 s of motion at refine_spacing_s)
EARLY_FIT_ROWS = 5


@nb.njit(cache=True)
def normalise_weights(logw: FloatArray, w: FloatArray) -> None:
    """w := exp(logw − max) / Σ; logw is shifted so its max is 0 (keeps it bounded)."""
    mx = -1e300
    for i in range(logw.shape[0]):
        if logw[i] > mx:
            mx = logw[i]
    s = 0.0
    for i in range(logw.shape[0]):
        logw[i] -= mx
        w[i] = math.exp(logw[i])
        s += w[i]
    for i in range(w.shape[0]):
        w[i] /= s


@nb.njit(cache=True)
def forget_headings(
    p1: FloatArray, p2: FloatArray, sc: FloatArray, rel: FloatArray, hd: FloatArray
) -> None:  # fmt: skip
    """Forget the relative-orientation statistics and the fits on them (and the magnetometer-heading
    fit); the cloud stays. On a re-initialisation (a slipped sensor changes the relative
    orientation) and where the orientation filters' headings so far are void (the magnetometers
    that set them were dropped)."""
    rel[:, :, :] = 0.0
    profile_headings(rel, p1, p2, hd)
    sc[S_ORI_SINCE] = 0.0
    sc[S_ORI_VAR] = 0.0
    sc[S_ORI_PSI] = 0.0
    sc[S_ORI_FLIP] = 1.0
    sc[S_ORI_MIS] = 1.0
    sc[S_MH_PSI] = 0.0
    sc[S_MH_W] = 0.0
    sc[S_MH_FIT_T] = 0.0
    sc[S_MH_OBS] = 0.0


@nb.njit(cache=True)
def initialise(
    p1: FloatArray, p2: FloatArray, logw: FloatArray, w: FloatArray, est: FloatArray, sc: FloatArray,
    stat: FloatArray, rel: FloatArray, hd: FloatArray, rng: np.random.Generator,
) -> None:  # fmt: skip
    """Uniform prior on both spheres; forgets the cloud and the move statistics, keeps the sign of
    the previous estimate."""
    draw_uniform(p1, rng)
    draw_uniform(p2, rng)
    n = logw.shape[0]
    for i in range(n):
        logw[i] = 0.0
        w[i] = 1.0 / n
    sc[S_T_MOTION] = 0.0
    sc[S_DIV] = 0.0
    sc[S_DIV_BASE] = 0.0
    sc[S_DIV_BASE_W] = 0.0
    sc[S_CONVERGED] = 0.0
    sc[S_BUF_N] = 0.0  # the window holds samples from before a slip: forget them too
    sc[S_BUF_POS] = 0.0
    sc[S_SINCE_GN] = 0.0
    sc[S_BUF_T] = -1e300
    stat[:, :, :] = 0.0  # from before a slip as well
    forget_headings(p1, p2, sc, rel, hd)  # the relative orientation changes with a slipped sensor
    # the estimate itself is kept: the next power iterations start from it, so after a re-initialisation
    # the axis comes back with the sign it had (continuity of the angle's sign)
    sc[S_SPREAD1] = principal_axis(p1, w, est[0].copy(), 30)
    sc[S_SPREAD2] = principal_axis(p2, w, est[1].copy(), 30)


@nb.njit(cache=True)
def _roughen(p: FloatArray, sigma: float, rng: np.random.Generator) -> None:
    for i in range(p.shape[0]):
        x = p[i, 0] + sigma * rng.standard_normal()
        y = p[i, 1] + sigma * rng.standard_normal()
        z = p[i, 2] + sigma * rng.standard_normal()
        n = math.sqrt(x * x + y * y + z * z)
        p[i, 0], p[i, 1], p[i, 2] = x / n, y / n, z / n


@nb.njit(cache=True)
def _update_moment(m: FloatArray, g0: float, g1: float, g2: float, a: float) -> None:
    """Decaying second moment m (3, 3) += a·(g gᵀ − m) of the vector (g0, g1, g2)."""
    g = (g0, g1, g2)
    for r in range(3):
        for c in range(3):
            m[r, c] += a * (g[r] * g[c] - m[r, c])


@nb.njit(cache=True)
def _move_to(
    cfg: FloatArray, sc: FloatArray, p1: FloatArray, p2: FloatArray, logw: FloatArray, w: FloatArray,
    j1: FloatArray, j2: FloatArray, rng: np.random.Generator, at_top: bool,
    est: FloatArray, stat: FloatArray, use_moves: bool, rel: FloatArray, rel_scale: float,
) -> bool:  # fmt: skip
    """Move the lightest particles next to (j1, j2) (resample-move), at the weight of the heaviest
    (``at_top``) or of the median particle (the data that follow decide whether they win).

    With the move statistics in use (``use_moves``), or the relative-orientation statistics once the
    knee has turned enough for them (``rel_scale`` > 0 and the last fit's variety), (j1, j2) must
    explain all data so far at least as well as the estimate ``est`` (2, 3): the window refinements
    fit Seel's heading-free residual over the last seconds, which soft tissue can bend to a wrong
    minimum. Returns whether it moved.
    """
    here = 0.0
    there = 0.0
    if use_moves:
        refresh(stat, 0.0)
        here += axis_cost(stat, 0, est[0, 0], est[0, 1], est[0, 2]) + axis_cost(
            stat, 1, est[1, 0], est[1, 1], est[1, 2]
        )
        there += axis_cost(stat, 0, j1[0], j1[1], j1[2]) + axis_cost(stat, 1, j2[0], j2[1], j2[2])
    if rel_scale > 0.0 and _relative_trusted(cfg, sc, cfg[C_ORI_MIN_VAR]):
        here += rel_scale * relative_cost(rel, est[0], est[1])
        there += rel_scale * relative_cost(rel, j1, j2)
    if there > here:
        return False
    n_move = int(cfg[C_GN_FRAC] * p1.shape[0])
    order = np.argsort(w)
    spread = max(sc[S_SPREAD1], sc[S_SPREAD2])
    sigma = min(max(0.3 * spread, cfg[C_ROUGH_MIN]), cfg[C_ROUGH_MAX])
    top = logw.max() if at_top else logw[order[order.shape[0] // 2]]
    for k in range(n_move):
        i = order[k]
        draw_around(p1, i, j1, sigma, rng)
        draw_around(p2, i, j2, sigma, rng)
        logw[i] = top
    normalise_weights(logw, w)
    sc[S_GN_MOVES] += 1.0
    return True


@nb.njit(cache=True)
def _relative_trusted(cfg: FloatArray, sc: FloatArray, min_variety: float) -> bool:
    """The last relative-orientation fit saw enough turning of the knee, and one heading fitted it."""
    return bool(sc[S_ORI_VAR] > min_variety and sc[S_ORI_MIS] < cfg[C_ORI_MAX_MIS])


@nb.njit(cache=True)
def relative_fit_rests_on(cfg: FloatArray, sc: FloatArray, rel: FloatArray, min_s: float) -> bool:
    """The last relative-orientation fit is trusted (it saw the knee turn, one heading fitted it)
    and rests on at least ``min_s`` of motion (s)."""
    return _relative_trusted(cfg, sc, cfg[C_ORI_MIN_VAR]) and rel[R_W, 0, 0] >= min_s


@nb.njit(cache=True)
def relative_fit_settled(cfg: FloatArray, sc: FloatArray, rel: FloatArray) -> bool:
    """The last relative-orientation fit is trusted and rests on at least C_ORI_BRANCH_S of motion:
    its heading offset ψ̂ may then pull the particles' (the prior), decide the angle stage's branch
    where decisive, and refute the magnetometers' relative heading (``pipeline.kernel``)."""
    return relative_fit_rests_on(cfg, sc, rel, cfg[C_ORI_BRANCH_S])


@nb.njit(cache=True)
def _relative_move(
    cfg: FloatArray, sc: FloatArray, p1: FloatArray, p2: FloatArray, logw: FloatArray, w: FloatArray,
    est: FloatArray, rng: np.random.Generator, stat: FloatArray, use_moves: bool, rel: FloatArray,
    rel_scale: float, gain: float, min_gap: float,
) -> bool:  # fmt: skip
    """Fit the relative orientations (``fit_relative``); move particles to the fit if the knee has
    turned enough, the fit is more than ``min_gap`` (rad) from the estimate and its misfit is below
    ``gain`` times the estimate's (all data so far). Returns whether it moved."""
    if rel_scale <= 0.0:
        return False
    c1 = np.empty(3)
    c2 = np.empty(3)
    info = np.empty(3)
    sc[S_ORI_VAR] = fit_relative(rel, c1, c2, info)
    sc[S_ORI_PSI] = info[0]
    sc[S_ORI_FLIP] = info[1]
    sc[S_ORI_MIS] = info[2]
    trusted = relative_fit_settled(cfg, sc, rel)
    rel[R_W, 0, 1] = info[0]
    rel[R_W, 0, 2] = cfg[C_ORI_PRIOR] * rel[R_W, 0, 0] if trusted else 0.0
    if not _relative_trusted(cfg, sc, cfg[C_ORI_OFFER_VAR]):
        return False
    if max(_axis_gap(c1, est[0]), _axis_gap(c2, est[1])) <= min_gap:
        return False
    if not relative_cost(rel, c1, c2) < gain * relative_cost(rel, est[0], est[1]):
        return False
    if _move_to(cfg, sc, p1, p2, logw, w, c1, c2, rng, True, est, stat, use_moves, rel, rel_scale):
        sc[S_ORI_MOVES] += 1.0
        return True
    return False


@nb.njit(cache=True)
def _refine_move(
    cfg: FloatArray, sc: FloatArray, p1: FloatArray, p2: FloatArray, logw: FloatArray, w: FloatArray,
    est: FloatArray, m1: FloatArray, m2: FloatArray, dir1: FloatArray, dir2: FloatArray,
    buf: FloatArray, rng: np.random.Generator, stat: FloatArray, use_moves: bool,
    rel: FloatArray, rel_scale: float,
) -> bool:  # fmt: skip
    """While searching: offer the relative-orientation fit if it explains all data so far better;
    else refine from the estimate and from the dominant gyro directions, and move particles if that
    explains the window better."""
    if _relative_move(cfg, sc, p1, p2, logw, w, est, rng, stat, use_moves, rel, rel_scale, 0.95, 0.0):
        return True
    n = int(sc[S_BUF_N])
    best1 = est[0].copy()
    best2 = est[1].copy()
    current = seel_window_cost(buf, n, best1, best2)
    dom1 = dominant_direction(m1, dir1)
    dom2 = dominant_direction(m2, dir2)
    if min(dom1, dom2) > cfg[C_GN_PLANAR]:
        # both segments turn about one direction each (squats): Seel's residual then has a family of
        # minima and Gauss-Newton drifts along it to fit the noise; the dominant directions are the
        # axes themselves, so offer them unrefined and leave the rest to the filter
        if seel_window_cost(buf, n, dir1, dir2) < 0.95 * current:
            return _move_to(
                cfg, sc, p1, p2, logw, w, dir1.copy(), dir2.copy(), rng, True, est, stat, use_moves,
                rel, rel_scale,
            )  # fmt: skip
        return False
    best = refine_seel(buf, n, best1, best2, int(cfg[C_GN_ITERS]))
    if dom1 > 0.0 and dom2 > 0.0:
        c1 = dir1.copy()
        c2 = dir2.copy()
        cost = refine_seel(buf, n, c1, c2, int(cfg[C_GN_ITERS]))
        if cost < best:
            best, best1, best2 = cost, c1, c2
    if not best < 0.95 * current:
        return False
    return _move_to(cfg, sc, p1, p2, logw, w, best1, best2, rng, True, est, stat, use_moves, rel, rel_scale)


@nb.njit(cache=True)
def _axis_gap(a: FloatArray, b: FloatArray) -> float:
    """Angle (rad) between the lines of unit vectors a and b (sign-free)."""
    c = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    return math.acos(min(1.0, c))


@nb.njit(cache=True)
def _escape_check(
    cfg: FloatArray, sc: FloatArray, p1: FloatArray, p2: FloatArray, logw: FloatArray, w: FloatArray,
    est: FloatArray, m1: FloatArray, m2: FloatArray, dir1: FloatArray, dir2: FloatArray,
    buf: FloatArray, rng: np.random.Generator, stat: FloatArray, use_moves: bool,
    rel: FloatArray, rel_scale: float,
) -> bool:  # fmt: skip
    """After convergence: is there a clearly better, distinct minimum of the window than the estimate?

    First the relative-orientation fit over all data so far, if it is distinct from the estimate and
    explains those data clearly better; then Seel's residual on the window:

    Starts from the dominant gyro directions and one random pair; the estimate's own cost on the
    window is the yardstick (not its local refinement: the window optimum near the estimate follows
    the window's noise, and the cloud's long memory is the better estimate there).
    """
    gain, far = cfg[C_GN_CHECK_GAIN], cfg[C_GN_CHECK_MIN_DEG]
    if _relative_move(cfg, sc, p1, p2, logw, w, est, rng, stat, use_moves, rel, rel_scale, gain, far):
        sc[S_CHECKS] += 1.0
        return True
    n = int(sc[S_BUF_N])
    current = seel_window_cost(buf, n, est[0], est[1])
    iters = int(cfg[C_GN_ITERS]) + 4
    best = cfg[C_GN_CHECK_GAIN] * current
    found = False
    b1 = np.empty(3)
    b2 = np.empty(3)
    c1 = np.empty(3)
    c2 = np.empty(3)
    pair = np.empty((2, 3))
    for start in range(2):
        if start == 0:
            if not (dominant_direction(m1, dir1) > 0.0 and dominant_direction(m2, dir2) > 0.0):
                continue
            c1[:] = dir1
            c2[:] = dir2
        else:
            draw_uniform(pair, rng)
            c1[:] = pair[0]
            c2[:] = pair[1]
        cost = refine_seel(buf, n, c1, c2, iters)
        far = max(_axis_gap(c1, est[0]), _axis_gap(c2, est[1])) > cfg[C_GN_CHECK_MIN_DEG]
        if far and cost < best:
            best = cost
            b1[:] = c1
            b2[:] = c2
            found = True
    if found and _move_to(cfg, sc, p1, p2, logw, w, b1, b2, rng, False, est, stat, use_moves, rel, rel_scale):
        sc[S_CHECKS] += 1.0
        return True
    return False


@nb.njit(cache=True)
def axis_step(
    cfg: FloatArray, sc: FloatArray,
    p1: FloatArray, p2: FloatArray, logw: FloatArray, w: FloatArray, ll: FloatArray,
    anc: IntArray, tmp1: FloatArray, tmp2: FloatArray, est: FloatArray,
    m1: FloatArray, m2: FloatArray, dir1: FloatArray, dir2: FloatArray,
    g1: FloatArray, g2: FloatArray, d1: FloatArray, d2: FloatArray, dt: float,
    rng: np.random.Generator, buf: FloatArray, r1: FloatArray, r2: FloatArray, rz: FloatArray,
    stat: FloatArray, mag_heading: bool, rel: FloatArray, hd: FloatArray, mr: FloatArray,
) -> int:  # fmt: skip
    """One sample: likelihood update, ESS-triggered resampling + roughening, divergence, estimate.

    Args:
        g1, g2: (3,) gyro rad/s in sensor-1 / sensor-2 frames.
        d1, d2: (3,) relative rates for the thesis model (g1 − R1ᵀR2 g2, g2 − R2ᵀR1 g1, with the
            angle stage's heading correction in R2); used by THESIS only.
        dt: s since the previous sample.
        r1, r2: (3, 3) q_earth_sensor of each sensor; rz: (3, 3) Rz(δ) of the angle stage. Used by
            HYBRID (``own_heading_loglik``).
        stat: (2, 12, 9) move statistics; mag_heading: both magnetometers are recent, so R1, R2 share
            one heading reference and the sample feeds ``stat`` (``pipeline.axis.moves``).
        rel, hd: relative-orientation statistics and the particles' heading offsets (HYBRID,
            ``pipeline.axis.relative``).
    Returns the event bits (EV_*).
    """
    events = 0
    dt = min(max(dt, 0.0), cfg[C_MAX_DT])
    n1 = math.sqrt(g1[0] ** 2 + g1[1] ** 2 + g1[2] ** 2)
    n2 = math.sqrt(g2[0] ** 2 + g2[1] ** 2 + g2[2] ** 2)
    if (n1 < cfg[C_STILL_GYR] and n2 < cfg[C_STILL_GYR]) or dt <= 0.0:
        return EV_SKIPPED
    n = p1.shape[0]

    a_warm = min(1.0, dt / cfg[C_WARM_TAU])
    _update_moment(m1, g1[0], g1[1], g1[2], a_warm)
    _update_moment(m2, g2[0], g2[1], g2[2], a_warm)
    if mag_heading and sc[S_T_MOTION] < cfg[C_WARM_WINDOW]:  # read by the warm start only
        # relative rate in sensor 2's frame, g2 − R2ᵀR1 g1 (both in the magnetometers' north)
        u0, u1, u2 = rotate(r1, g1)
        _update_moment(
            mr,
            g2[0] - (r2[0, 0] * u0 + r2[1, 0] * u1 + r2[2, 0] * u2),
            g2[1] - (r2[0, 1] * u0 + r2[1, 1] * u1 + r2[2, 1] * u2),
            g2[2] - (r2[0, 2] * u0 + r2[1, 2] * u1 + r2[2, 2] * u2),
            a_warm,
        )

    t_motion = sc[S_T_MOTION]
    rate = 0.5 * (n1 + n2)
    var = cfg[C_SIGMA0] ** 2 + (cfg[C_KAPPA] * rate) ** 2
    widen = 1.0 + cfg[C_ANNEAL_GAIN] * math.exp(-t_motion / cfg[C_ANNEAL_TAU])
    var_eff = var * widen * widen
    inv_two_var = (dt / cfg[C_DT_REF]) / (2.0 * var_eff)
    model = int(cfg[C_MODEL])
    rel_scale = 0.0  # log-likelihood per second of relative-orientation misfit (HYBRID)
    if model == HYBRID and cfg[C_ORI_W] > 0.0:
        rel_scale = cfg[C_ORI_W] / (cfg[C_DT_REF] * cfg[C_ORI_SIGMA] ** 2 * widen * widen)
    # how much both segments move (τ = 1 s): a still segment says nothing about its own axis
    moving = min(1.0, math.sqrt(sc[S_RATE1]) / 0.3, math.sqrt(sc[S_RATE2]) / 0.3)
    use_moves = False
    if mag_heading and cfg[C_MH_ON] != 0.0:
        forget = min(1.0, dt / cfg[C_MH_TAU])
        accumulate(stat, r1, r2, g1, g2, moving * inv_two_var, forget)
        sc[S_MH_W] = (1.0 - forget) * sc[S_MH_W] + moving * inv_two_var
        if t_motion - sc[S_MH_FIT_T] >= cfg[C_MH_FIT_S]:
            sc[S_MH_FIT_T] = t_motion
            prior = sc[S_MH_W] * cfg[C_MH_PRIOR] ** 2
            sc[S_MH_PSI] = fit_heading(stat, prior)
            sc[S_MH_OBS] = heading_observability(stat, sc[S_MH_PSI], prior)
        # the magnetometers' heading is used as it is, and only while the gyros confirm it: they see
        # the heading better than the prior states it, and do not ask for a clearly different one (a
        # local field turned one sensor's north). In motion in one plane they cannot tell a wrong
        # heading from a right one, and moves built on a wrong one pull the axis tens of degrees off
        use_moves = sc[S_MH_OBS] > cfg[C_MH_OBS_MIN] and abs(sc[S_MH_PSI]) < cfg[C_MH_GATE]
    # the particles as columns for the likelihoods (tmp1, tmp2 are scratch until resampling)
    c1 = tmp1.reshape((3, n))
    c2 = tmp2.reshape((3, n))
    to_columns(p1, c1)
    to_columns(p2, c2)
    if model == SEEL:
        best = seel_loglik(c1, c2, g1, g2, inv_two_var, ll)
    elif model == THESIS:
        best = thesis_loglik(c1, c2, d1, d2, inv_two_var, ll)
    else:
        best = seel_loglik(c1, c2, g1, g2, inv_two_var, ll)
        for i in range(n):
            logw[i] += ll[i]
        # the thesis term ties j1 to j2 through the relative orientation; its heading is each
        # particle's own (see own_heading_loglik). With one segment still (a seated thigh) that term
        # alone decides the still segment's axis, and it can settle on a wrong one
        # divergence stays judged on Seel's residual: the thesis one also carries tilt error and
        # non-hinge motion, which is no slipped sensor
        own_heading_loglik(c1, c2, r1, r2, g1, g2, rz, moving * cfg[C_HYBRID_W] * inv_two_var, ll)
        if cfg[C_ORI_W] > 0.0:
            accumulate_relative(rel, r1, r2, dt, min(1.0, dt / cfg[C_ORI_TAU]))
            sc[S_ORI_SINCE] += 1.0
            if sc[S_ORI_SINCE] >= cfg[C_ORI_EVERY]:
                sc[S_ORI_SINCE] = 0.0
                profile_headings(rel, p1, p2, hd)
            if _relative_trusted(cfg, sc, cfg[C_ORI_MIN_VAR]):
                orientation_loglik(c1, c2, r1, r2, hd, rel_scale * dt, ll)
    for i in range(n):
        logw[i] += ll[i]
    # planar-motion prior (see AxisParams.planar_dominance); only while the gyro actually moves
    scale = cfg[C_PLANAR_GAIN] * dt / cfg[C_DT_REF]
    dom_lo = cfg[C_PLANAR_DOM]
    for m, p, d, gn in ((m1, p1, dir1, n1), (m2, p2, dir2, n2)):
        # a second of one rotation is not yet "planar motion": wait for several seconds of it
        if t_motion < 4.0 or gn < 0.3 or m[0, 0] + m[1, 1] + m[2, 2] < 0.09:
            continue
        dom = dominant_direction(m, d)
        if dom <= dom_lo:
            continue
        wgt = scale * (dom - dom_lo) / (1.0 - dom_lo)
        for i in range(n):
            c = p[i, 0] * d[0] + p[i, 1] * d[1] + p[i, 2] * d[2]
            logw[i] -= wgt * (1.0 - c * c)
    normalise_weights(logw, w)
    sc[S_T_MOTION] = t_motion + dt
    a_rate = min(1.0, dt / 1.0)
    sc[S_RATE1] += a_rate * (n1 * n1 - sc[S_RATE1])
    sc[S_RATE2] += a_rate * (n2 * n2 - sc[S_RATE2])

    # divergence: the best particle explains the data badly, for a while, after convergence
    r = best / var
    sc[S_LAST_BEST] = r
    a_div = min(1.0, dt / cfg[C_DIV_TAU])
    sc[S_DIV] += a_div * (r - sc[S_DIV])
    # a slip is a sudden change: compare with this recording's own level of model error (soft tissue,
    # a non-ideal hinge), so a steadily imperfect knee is not mistaken for a slipped sensor
    a_base = min(1.0, dt / 20.0)
    sc[S_DIV_BASE] += a_base * (r - sc[S_DIV_BASE])
    sc[S_DIV_BASE_W] += a_base * (1.0 - sc[S_DIV_BASE_W])
    baseline = sc[S_DIV_BASE] / sc[S_DIV_BASE_W]
    if (
        sc[S_T_MOTION] > cfg[C_DIV_MIN_MOTION]
        and sc[S_DIV] > cfg[C_DIV_THRESH]
        and sc[S_DIV] > cfg[C_DIV_RATIO] * baseline
    ):
        initialise(p1, p2, logw, w, est, sc, stat, rel, hd, rng)
        # the gyros' second moments are in the old mounting's frame as well
        m1[:, :] = 0.0
        m2[:, :] = 0.0
        mr[:, :] = 0.0
        sc[S_REINITS] += 1.0
        return EV_REINIT

    iterations = 3
    if effective_sample_size(w) < cfg[C_ESS_FRAC] * n:
        resample(int(cfg[C_SCHEME]), w, rng.random(), anc)
        for i in range(n):  # the heading offsets travel with their particles (tmp1 as scratch first)
            for k in range(2):
                tmp1[i, k] = hd[k, anc[i]]
        for i in range(n):
            hd[0, i] = tmp1[i, 0]
            hd[1, i] = tmp1[i, 1]
        for i in range(n):
            for k in range(3):
                tmp1[i, k] = p1[anc[i], k]
                tmp2[i, k] = p2[anc[i], k]
        p1[:, :] = tmp1
        p2[:, :] = tmp2
        for i in range(n):
            logw[i] = 0.0
            w[i] = 1.0 / n
        # separate roughening, Gordon's scale K·E·N^(-1/d) with the spread before resampling as E
        shrink = cfg[C_ROUGH_K] * n ** (-0.25)
        s1 = min(max(shrink * sc[S_SPREAD1], cfg[C_ROUGH_MIN]), cfg[C_ROUGH_MAX])
        s2 = min(max(shrink * sc[S_SPREAD2], cfg[C_ROUGH_MIN]), cfg[C_ROUGH_MAX])
        # roughen only what the data constrain now: a still segment (a seated thigh) says nothing
        # about its axis, and jittering it anyway lets it random-walk away from what earlier motion
        # found (Gordon's spread-proportional scale then feeds on its own growth)
        s1 *= min(1.0, math.sqrt(sc[S_RATE1]) / 0.3)
        s2 *= min(1.0, math.sqrt(sc[S_RATE2]) / 0.3)
        _roughen(p1, s1, rng)
        _roughen(p2, s2, rng)
        # the roughening step as a Metropolis-Hastings move against all data so far: the thesis term
        # at the magnetometers' heading (when the gyros confirm it) and the relative orientation
        # (the latter once the knee has turned enough for it)
        mh_scale = rel_scale if _relative_trusted(cfg, sc, cfg[C_ORI_MIN_VAR]) else 0.0
        if use_moves or mh_scale > 0.0:
            if use_moves:
                refresh(stat, 0.0)  # S at the magnetometers' own heading
            sc[S_MH_TRIED] += n
            sc[S_MH_ACCEPTED] += metropolis_correct(stat, p1, p2, tmp1, tmp2, rng, use_moves, rel, mh_scale)
        # warm start: during the first seconds, re-seed a share around the dominant direction of the
        # relative rate (both magnetometers) or of each gyro (see AxisParams.warm_min_dominance)
        if sc[S_T_MOTION] < cfg[C_WARM_WINDOW]:
            n_warm = int(cfg[C_WARM_FRAC] * n)
            # (not while the gyros see the magnetometers' relative heading off: a local field)
            mag_refuted = sc[S_MH_OBS] > cfg[C_MH_OBS_MIN] and abs(sc[S_MH_PSI]) > cfg[C_MH_GATE]
            if (
                cfg[C_WARM_REL] != 0.0
                and mag_heading
                and not mag_refuted
                and dominant_direction(mr, dir2) > cfg[C_WARM_MIN_DOM]
            ):
                # the relative rate's direction is j2; j1 the same line through today's R1ᵀR2
                w0, w1, w2 = rotate(r2, dir2)
                for k in range(3):
                    dir1[k] = r1[0, k] * w0 + r1[1, k] * w1 + r1[2, k] * w2
                for _k in range(n_warm):
                    i = int(rng.random() * n) % n
                    draw_around(p1, i, dir1, cfg[C_WARM_SIGMA], rng)
                    draw_around(p2, i, dir2, cfg[C_WARM_SIGMA], rng)
            else:
                sc[S_DOM1] = dominant_direction(m1, dir1)
                sc[S_DOM2] = dominant_direction(m2, dir2)
                use1 = sc[S_DOM1] > cfg[C_WARM_MIN_DOM]
                use2 = sc[S_DOM2] > cfg[C_WARM_MIN_DOM]
                if use1 or use2:
                    for _k in range(n_warm):
                        i = int(rng.random() * n) % n
                        if use1:
                            draw_around(p1, i, dir1, cfg[C_WARM_SIGMA], rng)
                        if use2:
                            draw_around(p2, i, dir2, cfg[C_WARM_SIGMA], rng)
        sc[S_RESAMPLES] += 1.0
        events |= EV_RESAMPLED
        iterations = 8

    if cfg[C_GN_ON] != 0.0 and model != THESIS and sc[S_T_MOTION] - sc[S_BUF_T] >= cfg[C_GN_SPACING]:
        # remember the sample for the refinement window (one row per C_GN_SPACING s of motion)
        sc[S_BUF_T] = sc[S_T_MOTION]
        pos = int(sc[S_BUF_POS])
        for k in range(3):
            buf[pos, B_G1 + k] = g1[k]
            buf[pos, B_G2 + k] = g2[k]
        buf[pos, B_W] = 1.0 / math.sqrt(var)
        sc[S_BUF_POS] = (pos + 1) % buf.shape[0]
        sc[S_BUF_N] = min(sc[S_BUF_N] + 1.0, buf.shape[0])
        sc[S_SINCE_GN] += 1.0
        # to find the axis (start, re-initialisation, lost convergence) refine often; once the cloud
        # is tight, only look now and then for a clearly better minimum elsewhere
        searching = sc[S_CONVERGED] == 0.0 or sc[S_T_MOTION] < cfg[C_WARM_WINDOW]
        if sc[S_BUF_N] < cfg[C_GN_MIN]:
            # too few rows for Gauss-Newton, but the relative-orientation fit rests on all data so
            # far and gates itself (its variety): on the real hinge it is within 4-7° of the axis
            # after 0.3 s of motion, when the cloud can still sit 55° off in another mode. Offered
            # every EARLY_FIT_ROWS rows, on a schedule of its own: the refinements' stays as it was
            if (
                searching
                and int(sc[S_BUF_N]) % EARLY_FIT_ROWS == 0
                and _relative_move(
                    cfg, sc, p1, p2, logw, w, est, rng, stat, use_moves, rel, rel_scale, 0.95, 0.0
                )
            ):  # fmt: skip
                iterations = 8
        else:
            if searching and sc[S_SINCE_GN] >= cfg[C_GN_EVERY]:
                sc[S_SINCE_GN] = 0.0
                if _refine_move(
                    cfg, sc, p1, p2, logw, w, est, m1, m2, dir1, dir2, buf, rng, stat, use_moves,
                    rel, rel_scale,
                ):  # fmt: skip
                    iterations = 8
            elif not searching and sc[S_SINCE_GN] * cfg[C_GN_SPACING] >= cfg[C_GN_CHECK_EVERY]:
                sc[S_SINCE_GN] = 0.0
                if _escape_check(
                    cfg, sc, p1, p2, logw, w, est, m1, m2, dir1, dir2, buf, rng, stat, use_moves,
                    rel, rel_scale,
                ):  # fmt: skip
                    iterations = 8

    sc[S_SPREAD1] = principal_axis(p1, w, est[0], iterations)
    sc[S_SPREAD2] = principal_axis(p2, w, est[1], iterations)
    # hysteresis: converged below the threshold, unconverged again only above twice that
    # a segment that has been still for a while (a seated thigh) leaves its axis undetermined, and
    # the angle does not depend on it then (its rate along the axis is ~0): judge the others
    spread = 0.0
    judged = 0
    for sp, rate2 in ((sc[S_SPREAD1], sc[S_RATE1]), (sc[S_SPREAD2], sc[S_RATE2])):
        if rate2 > 0.09:
            spread = max(spread, sp)
            judged += 1
    if judged == 0:  # both (nearly) still: nothing new to judge by
        spread = max(sc[S_SPREAD1], sc[S_SPREAD2])
    limit = cfg[C_CONV_SPREAD] * (2.0 if sc[S_CONVERGED] != 0.0 else 1.0)
    conv = sc[S_T_MOTION] > 1.0 and spread < limit
    if conv and sc[S_CONVERGED] == 0.0:
        events |= EV_CONVERGED
    sc[S_CONVERGED] = 1.0 if conv else 0.0
    return events
