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
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pipeline.axis.model import (
    HYBRID,
    MODEL_NAMES,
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
    new_statistics,
    refresh,
)
from pipeline.axis.refine import B_G1, B_G2, B_W, refine_seel, seel_window_cost
from pipeline.axis.relative import (
    R_W,
    accumulate_relative,
    fit_relative,
    new_relative,
    orientation_loglik,
    profile_headings,
    relative_cost,
)
from pipeline.axis.resampling import RESAMPLING_SCHEMES, effective_sample_size, resample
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

# --- indices into the float64 configuration array (built by AxisParams.to_array) ---
C_MODEL = 0
C_SIGMA0 = 1
C_KAPPA = 2
C_ANNEAL_GAIN = 3
C_ANNEAL_TAU = 4
C_DT_REF = 5
C_ESS_FRAC = 6
C_ROUGH_K = 7
C_ROUGH_MIN = 8
C_ROUGH_MAX = 9
C_DIV_THRESH = 10
C_DIV_TAU = 11
C_DIV_MIN_MOTION = 12
C_WARM_FRAC = 13
C_WARM_SIGMA = 14
C_WARM_MIN_DOM = 15
C_WARM_TAU = 16
C_WARM_WINDOW = 17
C_CONV_SPREAD = 18
C_SCHEME = 19
C_STILL_GYR = 20
C_MAX_DT = 21
C_GN_EVERY = 22
C_GN_MIN = 23
C_GN_FRAC = 24
C_GN_ITERS = 25
C_GN_ON = 26
C_DIV_RATIO = 27
C_PLANAR_DOM = 28
C_PLANAR_GAIN = 29
C_GN_SPACING = 30
C_GN_CHECK_EVERY = 31
C_GN_CHECK_GAIN = 32
C_GN_CHECK_MIN_DEG = 33
C_GN_PLANAR = 34
C_HYBRID_W = 35
C_MH_ON = 36
C_MH_TAU = 37
C_MH_FIT_S = 38
C_MH_PRIOR = 39
C_MH_GATE = 40
C_MH_OBS_MIN = 41
C_ORI_W = 42
C_ORI_SIGMA = 43
C_ORI_TAU = 44
C_ORI_EVERY = 45
C_ORI_MIN_VAR = 46
C_ORI_OFFER_VAR = 47
C_ORI_BRANCH = 48
C_ORI_BRANCH_S = 49
C_ORI_MAX_MIS = 50
C_ORI_PRIOR = 51
C_WARM_REL = 52
N_CFG = 53

# --- indices into the float64 scalar state array ---
S_T_MOTION = 0  # s of informative motion since (re)initialisation
S_DIV = 1  # divergence statistic (EMA of best normalised squared residual)
S_SPREAD1 = 2  # rad
S_SPREAD2 = 3  # rad
S_RESAMPLES = 4
S_REINITS = 5
S_CONVERGED = 6  # 0/1
S_DOM1 = 7  # dominance λmax/trace of the gyro second moment, sensor 1
S_DOM2 = 8
S_LAST_BEST = 9  # last best normalised squared residual
S_BUF_N = 10  # filled rows of the refinement window
S_BUF_POS = 11
S_SINCE_GN = 12  # informative samples since the last refinement
S_GN_MOVES = 13  # refinements that moved particles
S_RATE1 = 14  # decaying mean square gyro rate of each sensor, rad²/s² (τ = 1 s)
S_RATE2 = 15
S_DIV_BASE = 16  # slow EMA (τ = 20 s) of the same statistic: what this recording's model error looks like
S_DIV_BASE_W = 17  # weight of that EMA so far (bias correction while it fills up)
S_BUF_T = 18  # motion time (s) of the newest window row
S_CHECKS = 19  # converged-phase checks that moved particles (diagnostic)
S_MH_TRIED = 20  # Metropolis-Hastings moves proposed / accepted (diagnostic)
S_MH_ACCEPTED = 21
S_MH_PSI = 22  # fitted heading offset of sensor 2's magnetic heading against sensor 1's, rad
S_MH_W = 23  # total likelihood scale in the statistics (same forgetting), s²/rad²
S_MH_FIT_T = 24  # motion time of the last heading fit, s
S_MH_OBS = 25  # heading observability at the last fit (pipeline.axis.moves.heading_observability)
S_ORI_SINCE = 26  # informative samples since the particles' heading offsets were last profiled
S_ORI_VAR = 27  # variety (1 − σ₂) of the last relative-orientation fit (pipeline.axis.relative.fit_relative)
S_ORI_MOVES = 28  # moves to the relative-orientation fit (diagnostic)
S_ORI_PSI = 29  # heading offset ψ̂ of the last fit, rad (the hinge heading, branch included)
S_ORI_FLIP = 30  # how decisively ψ̂ beats ψ̂ + π (fit_relative's info[1]; 1 = not at all)
S_ORI_MIS = 31  # misfit 1 − σ₁ of the last fit (fit_relative's info[2])
N_STATE = 32

# --- event bits returned by axis_step ---
EV_REINIT = 1
EV_RESAMPLED = 2
EV_CONVERGED = 4
EV_SKIPPED = 8


@dataclass(frozen=True, slots=True)
class AxisParams:
    """Tuning of the axis particle filter. Rates in rad/s, times in s, angles in degrees.

    The defaults are physical scales, not fits to one recording: σ₀ covers gyro noise and small
    model error, κ the share of the rate lost to soft tissue and non-hinge motion.
    """

    n_particles: int = 300
    model: str = "hybrid"
    resampling: str = "residual_systematic"
    sigma0_rad_s: float = 0.05
    kappa: float = 0.1
    anneal_gain: float = 3.0  # σ is (1 + gain·exp(-t/τ)) wider at first
    anneal_tau_s: float = 1.5
    dt_ref_s: float = 0.01  # log-likelihood scaled by dt/dt_ref
    ess_fraction: float = 0.5
    roughening_k: float = 0.5
    roughening_min_deg: float = 0.2
    roughening_max_deg: float = 15.0
    divergence_threshold: float = 4.0  # best residual / σ, squared, sustained (1.5 s) ...
    divergence_ratio: float = 4.0  # ... and that many times its own 20 s baseline
    divergence_tau_s: float = 1.5
    divergence_min_motion_s: float = 4.0
    warm_fraction: float = 0.25
    warm_sigma_deg: float = 8.0
    # the warm start seeds around a dominant direction only while the rate turns about one direction
    # (dominance λmax/trace above this: off-axis rms rate below a third of the main one).
    # With both magnetometers (one north) it is the relative rate g2 − R2ᵀR1 g1, which on a hinge is
    # θ̇·j2 whatever the segments do; the pair (j1, j2) is seeded through today's relative orientation.
    # Without them, each gyro's own rate: the knee's own turning, or in walking the hip's flexion,
    # parallel to the knee (simulated walking: 0.95-0.99, 3-10° off the axis). In free leg motion the
    # hip turns the thigh about several axes; its dominant direction then lies 70-90° off the knee at a
    # dominance of 0.6-0.9, and particles seeded there won a second of soft-tissue wobble often enough
    # to pull the estimate over
    warm_min_dominance: float = 0.9
    warm_relative: bool = True
    warm_tau_s: float = 2.0
    warm_window_s: float = 6.0
    converged_spread_deg: float = 5.0
    still_gyro_rad_s: float = 0.1  # both gyros below: the sample is uninformative (no update)
    max_dt_s: float = 0.05
    refine: bool = True  # Gauss-Newton moves on a window of recent samples (Seel's residual)
    # the window holds one informative sample per refine_spacing_s of motion: 512 rows ≈ 10 s, long
    # enough that its optimum is the hinge and not the soft tissue of the last seconds (a 2.5 s window
    # of free leg motion with soft tissue has a wrong minimum 25-45° away; 10 s has the right one)
    refine_window: int = 512  # rows
    refine_spacing_s: float = 0.02
    refine_every: int = 10  # new rows between refinements while searching
    refine_min_samples: int = 25  # rows (0.5 s of motion)
    # after convergence: every refine_check_every_s of motion, refine from fresh starting points; a
    # minimum more than refine_check_min_deg away that explains the window refine_check_gain times
    # better than the estimate gets particles (escape from a wrong mode the cloud settled in)
    refine_check_every_s: float = 2.0
    refine_check_gain: float = 0.85
    refine_check_min_deg: float = 5.0
    refine_fraction: float = 0.2  # share of particles moved to the refined axes
    refine_iterations: int = 6
    refine_planar_dominance: float = 0.9  # above this for both gyros, no Gauss-Newton (see _refine_move)
    # model "hybrid": weight of the thesis term's log-likelihood. Seel's term needs no heading; the
    # thesis term ties the axis to the relative rate (soft-tissue walks no longer settle on a wrong
    # member of Seel's family). With each particle's own heading (model.own_heading_loglik) it no
    # longer leans on the angle stage's δ, which before convergence comes from a wrong axis, so it
    # counts as much as Seel's: both residuals are rates with the same noise (σ below)
    hybrid_thesis_weight: float = 1.0
    # with both magnetometers (one north for both sensors) and while the gyros confirm that north,
    # roughening is a Metropolis-Hastings move against all data so far (see pipeline.axis.moves); the
    # statistics forget over this time
    mh_moves: bool = True
    mh_memory_s: float = 60.0
    # the magnetometers' relative heading is trusted only as a prior: every mh_fit_every_s of motion the
    # heading offset that best explains all data so far is fitted (a local field can turn one sensor's
    # north by tens of degrees with no change of norm or dip); mh_prior_rate_rad_s is the prior's
    # strength as the rate whose heading error it outweighs (where the gyros cannot see the heading,
    # motion in one plane, the prior decides)
    mh_fit_every_s: float = 1.0
    mh_prior_rate_rad_s: float = 0.5
    mh_heading_gate_deg: float = 10.0
    mh_min_observability: float = 0.5
    # planar motion (squats): when a gyro turns about one direction only (dominance of its second
    # moment above this), Seel's constraint has a family of solutions; that direction is then the
    # axis itself, so it becomes a weak prior, ramping in from this dominance to 1
    planar_dominance: float = 0.95
    planar_gain: float = 2.0
    # model "hybrid": the hinge in the relative orientation, R1 j1 = Rz(ψ) R2 j2 with one heading
    # offset ψ per particle over the last orientation_memory_s of motion (pipeline.axis.relative).
    # σ is the angle between the two views of the axis that soft tissue, off-axis knee motion and
    # orientation error leave (a few degrees), widened for their correlation over a second or two;
    # weight 0 turns the term off
    orientation_weight: float = 1.0
    orientation_sigma_deg: float = 10.0
    orientation_memory_s: float = 20.0
    orientation_every: int = 5  # informative samples between profiling the heading offsets
    # the relative-orientation fit over all data so far (fit_relative) is offered to the cloud, and
    # judges the window refinements, once the knee has turned enough for it: 1 − σ₂ ≈ half the
    # variance of the flexion angle in rad², 0.02 ≈ 11° of standard deviation
    orientation_min_variety: float = 0.02
    # the fit is offered to the cloud from this variety on (≈ 4°): a proposal, the data decide (0.005,
    # ≈ 6°, until session 18: the real hinge's first 10 s read 2.30° mean over 50 runs, now 2.16°)
    orientation_offer_variety: float = 0.0025
    # the fit's heading offset decides the angle stage's branch (δ or δ + π) once it beats the other
    # branch by this ratio of misfit ratios (squats in 6D: the gyros cannot tell, see fit_relative)
    orientation_branch_ratio: float = 4.0
    orientation_branch_min_s: float = 4.0  # ... on at least this much motion in the statistics
    # and all of it only while one heading offset fits the memory: misfit 1 − σ₁ below this
    # (soft tissue + 4° off-axis: 3-8·10⁻⁴; a local field turning one 9D sensor's north by 30-60°
    # for a while, or a slipped sensor, give far more, and the term then pulled squats 90° off)
    orientation_max_misfit: float = 2e-3
    # each particle's heading offset is pulled towards the fit's (a prior of this many times the
    # statistics' weight, once the fit is trusted): without it a wrong pair finds a heading of its own
    # in another mode of planar-ish motion and the relative orientation no longer rules it out
    orientation_heading_prior: float = 0.3

    def __post_init__(self) -> None:
        if self.n_particles < 10:
            raise ValueError(f"n_particles must be >= 10, got {self.n_particles}")
        if self.model not in MODEL_NAMES:
            raise ValueError(f"unknown axis model {self.model!r}; choose one of {sorted(MODEL_NAMES)}")
        if self.resampling not in RESAMPLING_SCHEMES:
            raise ValueError(
                f"unknown resampling {self.resampling!r}; choose one of {sorted(RESAMPLING_SCHEMES)}"
            )
        if not 0.0 < self.ess_fraction <= 1.0:
            raise ValueError(f"ess_fraction must be in (0, 1], got {self.ess_fraction}")

    def to_array(self) -> FloatArray:
        c = np.zeros(N_CFG)
        c[C_MODEL] = MODEL_NAMES[self.model]
        c[C_SIGMA0] = self.sigma0_rad_s
        c[C_KAPPA] = self.kappa
        c[C_ANNEAL_GAIN] = self.anneal_gain
        c[C_ANNEAL_TAU] = self.anneal_tau_s
        c[C_DT_REF] = self.dt_ref_s
        c[C_ESS_FRAC] = self.ess_fraction
        c[C_ROUGH_K] = self.roughening_k
        c[C_ROUGH_MIN] = math.radians(self.roughening_min_deg)
        c[C_ROUGH_MAX] = math.radians(self.roughening_max_deg)
        c[C_DIV_THRESH] = self.divergence_threshold
        c[C_DIV_RATIO] = self.divergence_ratio
        c[C_PLANAR_DOM] = self.planar_dominance
        c[C_PLANAR_GAIN] = self.planar_gain
        c[C_DIV_TAU] = self.divergence_tau_s
        c[C_DIV_MIN_MOTION] = self.divergence_min_motion_s
        c[C_WARM_FRAC] = self.warm_fraction
        c[C_WARM_SIGMA] = math.radians(self.warm_sigma_deg)
        c[C_WARM_MIN_DOM] = self.warm_min_dominance
        c[C_WARM_TAU] = self.warm_tau_s
        c[C_WARM_WINDOW] = self.warm_window_s
        c[C_WARM_REL] = 1.0 if self.warm_relative else 0.0
        c[C_CONV_SPREAD] = math.radians(self.converged_spread_deg)
        c[C_SCHEME] = RESAMPLING_SCHEMES[self.resampling]
        c[C_STILL_GYR] = self.still_gyro_rad_s
        c[C_MAX_DT] = self.max_dt_s
        c[C_GN_EVERY] = self.refine_every
        c[C_GN_MIN] = self.refine_min_samples
        c[C_GN_FRAC] = self.refine_fraction
        c[C_GN_ITERS] = self.refine_iterations
        c[C_GN_ON] = 1.0 if self.refine else 0.0
        c[C_GN_SPACING] = self.refine_spacing_s
        c[C_GN_CHECK_EVERY] = self.refine_check_every_s
        c[C_GN_CHECK_GAIN] = self.refine_check_gain
        c[C_GN_CHECK_MIN_DEG] = math.radians(self.refine_check_min_deg)
        c[C_GN_PLANAR] = self.refine_planar_dominance
        c[C_HYBRID_W] = self.hybrid_thesis_weight
        c[C_MH_ON] = 1.0 if self.mh_moves else 0.0
        c[C_MH_TAU] = self.mh_memory_s
        c[C_MH_FIT_S] = self.mh_fit_every_s
        c[C_MH_PRIOR] = self.mh_prior_rate_rad_s
        c[C_MH_GATE] = math.radians(self.mh_heading_gate_deg)
        c[C_MH_OBS_MIN] = self.mh_min_observability
        c[C_ORI_W] = self.orientation_weight
        c[C_ORI_SIGMA] = math.radians(self.orientation_sigma_deg)
        c[C_ORI_TAU] = self.orientation_memory_s
        c[C_ORI_EVERY] = self.orientation_every
        c[C_ORI_MIN_VAR] = self.orientation_min_variety
        c[C_ORI_OFFER_VAR] = self.orientation_offer_variety
        c[C_ORI_BRANCH] = self.orientation_branch_ratio
        c[C_ORI_BRANCH_S] = self.orientation_branch_min_s
        c[C_ORI_MAX_MIS] = self.orientation_max_misfit
        c[C_ORI_PRIOR] = self.orientation_heading_prior
        return c


class AxisState:
    """Mutable arrays of the axis filter (all float64 unless noted).

    Attributes:
        p1, p2: (N, 3) particles, unit axis candidates in sensor-1 / sensor-2 coordinates.
        logw: (N,) log-weights; w: (N,) normalised weights.
        est: (2, 3) current estimate [j1, j2], unit, sign-continuous.
        m1, m2: (3, 3) decaying second moments of each gyro (rad²/s²), for the warm start.
        mr: (3, 3) the same of the relative rate g2 − R2ᵀR1 g1 in sensor 2's frame (samples with
            both magnetometers only).
        sc: (N_STATE,) scalars, see the S_* indices.
        buf: (W, 7) window of recent informative samples for the refinement: g1, g2 (rad/s), 1/σ.
        stat: (2, 12, 9) statistics of the thesis term for the moves, see ``pipeline.axis.moves``.
        rel: (4, 3, 3) relative-orientation statistics; hd: (2, N) each particle's heading offset
            (cos ψ, sin ψ), see ``pipeline.axis.relative``.
    """

    def __init__(self, n: int, window: int = 256) -> None:
        self.buf = np.zeros((window, 7))
        self.p1 = np.zeros((n, 3))
        self.p2 = np.zeros((n, 3))
        self.logw = np.zeros(n)
        self.w = np.full(n, 1.0 / n)
        self.ll = np.zeros(n)
        self.anc = np.zeros(n, dtype=np.int64)
        self.tmp1 = np.zeros((n, 3))
        self.tmp2 = np.zeros((n, 3))
        self.est = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
        self.m1 = np.zeros((3, 3))
        self.m2 = np.zeros((3, 3))
        self.mr = np.zeros((3, 3))
        self.dir1 = np.zeros(3)
        self.dir2 = np.zeros(3)
        self.sc = np.zeros(N_STATE)
        self.stat = new_statistics()
        self.rel = new_relative()
        self.hd = np.zeros((2, n))
        self.hd[0] = 1.0
        self.sc[S_SPREAD1] = self.sc[S_SPREAD2] = math.pi / 2
        self.sc[S_BUF_T] = -1e300
        self.sc[S_ORI_FLIP] = 1.0
        self.sc[S_ORI_MIS] = 1.0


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
    rel[:, :, :] = 0.0  # the relative orientation changes with a slipped sensor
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
