"""The axis filter's arrays: configuration and scalar-state indices, event bits, tuning
(``AxisParams``) and the mutable arrays (``AxisState``) that ``pipeline.axis.particle_filter`` and the
kernel share.

The compiled step reads its tuning from one float64 array (``AxisParams.to_array``, indexed by the
C_* constants) and keeps its scalars in another (``AxisState.sc``, the S_* constants), so that the
kernel can carry the whole filter across blocks and the online pipeline gives the batch numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pipeline.axis.model import MODEL_NAMES
from pipeline.axis.moves import new_statistics
from pipeline.axis.relative import new_relative
from pipeline.axis.resampling import RESAMPLING_SCHEMES

FloatArray = NDArray[np.float64]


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
