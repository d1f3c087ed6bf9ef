"""Does each magnetometer measure in its gyroscope's frame? The gyroscope says how the sensor turned.

A field fixed in the earth, seen from a sensor that turned by ΔR (body frame, from the integrated
rate) between two magnetometer samples, must have turned by ΔRᵀ: m_b = ΔRᵀ m_a. Many 9-axis boards
put a magnetometer chip in the package with axes of its own: the MPU-9250's AK8963 has x and y
swapped and z reversed against the accelerometer and gyroscope, the LSM9DS1's magnetometer has x
reversed. A recording that passes such readings on unrotated gives each orientation filter a north
that swings with every turn of the segment, and the knee angle follows it (simulator, one sensor's
axes swapped as the AK8963's: walking 2.5-3.2°, squats 1.5-33°, seated extensions 1.1-134° at
t ≥ 10 s, against 0.8-1.5° for the same recordings without magnetometer; ``mag_axes`` rows of
``benchmarks/quick_robustness.py``).

:class:`MagFrameCheck` scores pairs of unit readings between which the sensor turned at least
MIN_TURN_DEG, both taken while it turned slowly (ENDPOINT_RATE): the squared angle between the
predicted ΔRᵀ m̂_a and the measured m̂_b, against the squared turn of m̂_a itself. On BROAD's real
IMU (all 8 trials, three 60-s windows each) the ratio is 0.02-0.38 in the gyroscope's frame: 20
windows pass, 2 stay undecided (0 and 1 slow-ended turns), and 2 of the trial with a magnet attached
to the IMU are dropped for its offset (below). The same readings in AK8963 axes, or with x
reversed, were dropped in 22 of the 24 windows each, most after 3 pairs. Per sensor, causally and
once:

- ``aligned``: ratio ≤ ALIGNED_RATIO after MIN_PAIRS pairs, every other axis-aligned frame (below)
  fits at least DISTINCT times worse, and the turns have pinned a constant offset in two directions
  and found none; the readings pass unchanged and the check stops;
- ``inconsistent``: ratio ≥ INCONSISTENT_RATIO after QUICK_PAIRS pairs, or another axis-aligned
  frame fitting within FITS_RATIO and DISTINCT times better, or a constant offset (below), or above
  LATE_RATIO after MAX_PAIRS; from then on both sensors' magnetometers are dropped and the
  pipeline runs 6D, as it would without magnetometer columns.

Until then (``undecided``: turns too few, or about one axis only) the readings pass unchanged and
the check goes on.

The same ratio is computed for the 23 other axis-aligned frames (the proper rotations of a cube,
every signed permutation of the axes, one of each pair C, −C, which see the same turns). Where one of
them fits (ratio ≤ FITS_RATIO), the status names it, so that the set-up can be fixed at the source.
Readings are never rotated into that frame: the filters would have to change their north
mid-recording, and every estimate that holds the relative heading with them. Tried on walking with
the shank's axes swapped: rotated readings that VQF converged to read up to 16° off within 7 s;
restarting the filter's heading on them, 40-120° until the zero pose and branch were found again;
dropped, 0.8-1.5° at t ≥ 10 s, as without magnetometer. Holding the readings back until the check
has passed cost aligned magnetometers their first seconds (9D squats 1.1 → 10.4° at t ≥ 10 s on one
seed; a still thigh never passes).

The same pairs also fit a constant offset b in the readings (a magnet in the strap, iron near the
sensor, an uncalibrated hard iron): m_b − ΔRᵀ m_a = (I − ΔRᵀ) b, linear in b, pinned in the
directions the turns so far span. An offset of HARD_IRON_SHARE of the field or more drops the
magnetometers as well. Simulated seated extensions with 27-29 µT offsets on both sensors (49 µT
field, soft tissue, seeds 0-1) read 91° and 154° at t ≥ 10 s before, 1.5° and 0.9° after; on
BROAD only the trial with a magnet attached 3 cm from the IMU shows one (31 % of the field over the
whole trial; 3-12 % in the others). Slow changes of the field are not what this looks for: the
orientation filters' disturbance rejection and the hinge's own heading check (``pipeline.kernel``)
deal with those.
"""

from __future__ import annotations

import itertools
import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: the pair of readings counts once the sensor has turned this much between them
MIN_TURN_DEG = 25.0
#: ... within this long (s); longer, the anchor moves on (gyroscope bias and a changing field)
MAX_SPAN_S = 2.0
#: both readings of a pair are taken while the sensor turns slower than this (rad/s): a reading
#: late against the gyroscope by τ is then off by at most this·τ (10 ms: 0.9°). At any rate, BROAD's
#: fast-rotation trial read 0.47 in its gyroscope's frame, barely apart from other frames
ENDPOINT_RATE = 1.5
#: a clearly wrong frame is dropped after this many pairs ...
QUICK_PAIRS = 3
INCONSISTENT_RATIO = 1.2
#: ... otherwise the decision waits for this many (1-3 s of walking, 5-15 s of squats)
MIN_PAIRS = 4
ALIGNED_RATIO = 0.5
#: ... and until the turns so far tell the gyroscope's frame from every other: each of them fits
#: at least this many times worse (turns about one axis only, a squat's, fit every frame that
#: shares that axis: an x-reversed magnetometer passed 4 pairs about x on BROAD)
DISTINCT = 2.0
#: between the two, this many pairs take this ratio as the limit for dropping them
MAX_PAIRS = 12
LATE_RATIO = 0.7
#: another axis-aligned frame this consistent is named in the status
FITS_RATIO = 0.4
#: a constant offset in the readings (an uncalibrated hard iron, a magnet in the strap) fits
#: m_b − ΔRᵀ m_a = (I − ΔRᵀ) b; in the directions the turns so far pin (eigenvalues of
#: Σ (I − ΔRᵀ)ᵀ(I − ΔRᵀ) at least HARD_IRON_INFO: 25° turns add 0.19 in their plane), an offset of
#: HARD_IRON_SHARE of the field or more drops the magnetometers; passing needs two pinned directions
HARD_IRON_INFO = 0.4
HARD_IRON_SHARE = 0.25

UNDECIDED = 0
ALIGNED = 1
INCONSISTENT = 2
STATUS_NAMES = {UNDECIDED: "undecided", ALIGNED: "aligned", INCONSISTENT: "inconsistent"}

# scalar state of one sensor's check
M_STATUS = 0
M_PAIRS = 1
M_ANCHORED = 2  # 1 once an anchor reading is held
M_SPAN = 3  # s since the anchor
N_SCALARS = 4


def _cube_rotations() -> FloatArray:
    """The 24 signed permutation matrices with determinant +1, the identity first, (24, 3, 3)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            c = np.zeros((3, 3))
            for row, (col, s) in enumerate(zip(perm, signs, strict=True)):
                c[row, col] = s
            if np.linalg.det(c) > 0:
                out.append(c)
    out.sort(key=lambda c: 0 if np.array_equal(c, np.eye(3)) else 1)
    return np.array(out)


#: (24, 3, 3) candidate frames C: readings in the gyroscope's frame would be ±C m
CANDIDATES = _cube_rotations()
N_CANDIDATES = CANDIDATES.shape[0]


class MagFrameCheck:
    """The check for both sensors of a recording (state arrays for :func:`check_block`).

    Attributes:
        sc: (2, N_SCALARS) per-sensor scalars (M_*).
        dr: (2, 3, 3) body rotation since the anchor reading, R_anchor_now.
        anchor: (2, 3) the anchor's unit reading (magnetometer frame).
        err, turn: (2, N_CANDIDATES) Σ squared prediction error / Σ squared predicted turn, rad².
        raw: (2, 3) the anchor reading as measured (reading units).
        hi: (2, 4, 4) the offset fit's normal equations: [:3, :3] Σ MᵀM, [:3, 3] Σ Mᵀd with
            M = I − ΔRᵀ, d = m_b − ΔRᵀ m_a; [3, 0] Σ |m_b|, [3, 1] the number of pairs.
    """

    def __init__(self) -> None:
        self.sc = np.zeros((2, N_SCALARS))
        self.dr = np.tile(np.eye(3), (2, 1, 1))
        self.anchor = np.zeros((2, 3))
        self.err = np.zeros((2, N_CANDIDATES))
        self.turn = np.zeros((2, N_CANDIDATES))
        self.raw = np.zeros((2, 3))
        self.hi = np.zeros((2, 4, 4))
        #: the row of the last ``apply`` on which the magnetometers were dropped (−1: none)
        self.drop_row = -1

    @property
    def dropped(self) -> bool:
        """A sensor was found inconsistent: both magnetometers are dropped from then on."""
        return _dropped(self.sc)

    @property
    def aligned(self) -> bool:
        """Both sensors were found aligned: the readings pass unchanged from then on."""
        return bool(self.sc[0, M_STATUS] == ALIGNED and self.sc[1, M_STATUS] == ALIGNED)

    def restart(self) -> None:
        """A gap in the data: the anchors lapse (decisions and sums stay)."""
        self.sc[:, M_ANCHORED] = 0.0

    def apply(
        self, gyr: tuple[FloatArray, FloatArray], mag: tuple[FloatArray, FloatArray], dt: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Check the next rows and return both sensors' readings as the filters should see them.

        gyr, mag: per sensor (N, 3) rad/s and any unit (NaN rows: no reading); dt: (N,) s.
        Returns new (N, 3) arrays, unchanged until either sensor is found inconsistent and NaN from
        that row on.
        """
        out1 = np.ascontiguousarray(mag[0], dtype=np.float64).copy()
        out2 = np.ascontiguousarray(mag[1], dtype=np.float64).copy()
        self.drop_row = check_block(
            self.sc, self.dr, self.anchor, self.err, self.turn, self.raw, self.hi, CANDIDATES,
            np.ascontiguousarray(gyr[0], dtype=np.float64), np.ascontiguousarray(gyr[1], dtype=np.float64),
            np.ascontiguousarray(dt, dtype=np.float64), out1, out2,
        )  # fmt: skip
        return out1, out2

    def status(self) -> str:
        """One line: what was decided for each sensor."""
        parts = []
        for n in range(2):
            code = int(self.sc[n, M_STATUS])
            text = f"sensor {n + 1} {STATUS_NAMES[code]}"
            if code == INCONSISTENT:
                r = _ratios(self.err[n], self.turn[n])
                best = int(np.argmin(r))
                offset = hard_iron_share(self.hi[n])
                if best != 0 and r[best] <= FITS_RATIO:  # (an offset fitted in the wrong frame means nothing)
                    axes = _axes_text(CANDIDATES[best])
                    text += f" (its readings fit the gyroscope's x, y, z as its {axes}, up to sign)"
                elif offset >= HARD_IRON_SHARE:
                    text += (
                        f" (its readings fit a constant offset of {100 * offset:.0f} % of the field:"
                        " a magnet or iron near it, or an uncalibrated magnetometer)"
                    )
            parts.append(text)
        if self.dropped:
            parts.append("magnetometers ignored")
        return ", ".join(parts)


def _axes_text(c: FloatArray) -> str:
    """'(+y, +x, -z)': which reading axis gives each gyroscope-frame axis (up to an overall sign)."""
    names = "xyz"
    cols = [int(np.flatnonzero(row)[0]) for row in c]
    return "(" + ", ".join(("+" if c[i, cols[i]] > 0 else "-") + names[cols[i]] for i in range(3)) + ")"


@nb.njit(cache=True)
def _rotate_by_rate(dr: FloatArray, g: FloatArray, dt: float) -> None:
    """dr := dr · exp([g dt]×) (Rodrigues), dr (3, 3), g (3,) rad/s."""
    wx, wy, wz = g[0] * dt, g[1] * dt, g[2] * dt
    th = math.sqrt(wx * wx + wy * wy + wz * wz)
    if th < 1e-12:
        return
    kx, ky, kz = wx / th, wy / th, wz / th
    s, c = math.sin(th), math.cos(th)
    v = 1.0 - c
    e = np.empty((3, 3))
    e[0, 0] = c + kx * kx * v
    e[0, 1] = kx * ky * v - kz * s
    e[0, 2] = kx * kz * v + ky * s
    e[1, 0] = ky * kx * v + kz * s
    e[1, 1] = c + ky * ky * v
    e[1, 2] = ky * kz * v - kx * s
    e[2, 0] = kz * kx * v - ky * s
    e[2, 1] = kz * ky * v + kx * s
    e[2, 2] = c + kz * kz * v
    dr[:, :] = dr @ e


@nb.njit(cache=True)
def _angle(u: FloatArray, v: FloatArray) -> float:
    """Angle (rad) between unit vectors u, v (3,)."""
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    return math.acos(min(1.0, max(-1.0, d)))


@nb.njit(cache=True)
def _score_pair(
    dr: FloatArray, ma: FloatArray, mb: FloatArray, cands: FloatArray, err: FloatArray, turn: FloatArray
) -> None:
    """Add one pair: for each candidate C, ∠(ΔRᵀ C m̂_a, C m̂_b)² to err and ∠(C m̂_a, ΔRᵀ C m̂_a)² to turn."""
    for k in range(cands.shape[0]):
        u = cands[k] @ ma
        p = dr.T @ u
        v = cands[k] @ mb
        e = _angle(p, v)
        t = _angle(u, p)
        err[k] += e * e
        turn[k] += t * t


@nb.njit(cache=True)
def _add_offset_pair(dr: FloatArray, ma: FloatArray, mb: FloatArray, hi: FloatArray) -> None:
    """Add one pair of readings (3,) to the offset fit: M = I − ΔRᵀ, d = m_b − ΔRᵀ m_a."""
    m = np.eye(3) - dr.T
    d = mb - dr.T @ ma
    hi[:3, :3] += m.T @ m
    hi[:3, 3] += m.T @ d
    hi[3, 0] += math.sqrt(mb[0] * mb[0] + mb[1] * mb[1] + mb[2] * mb[2])
    hi[3, 1] += 1.0


@nb.njit(cache=True)
def _ratios(err: FloatArray, turn: FloatArray) -> FloatArray:
    r = np.empty(err.shape[0])
    for k in range(err.shape[0]):
        r[k] = math.sqrt(err[k] / turn[k]) if turn[k] > 0.0 else math.inf
    return r


@nb.njit(cache=True)
def hard_iron_share(hi: FloatArray) -> float:
    """The fitted constant offset b of one sensor's readings, in the directions the turns so far pin
    (eigenvalues of Σ MᵀM at least HARD_IRON_INFO; turns about one axis never pin b along it, and
    there a constant offset acts as a steady field, harmless to a relative heading), as a share of the
    mean reading. 0 before any direction is pinned. hi: (4, 4), see :class:`MagFrameCheck`."""
    if hi[3, 1] <= 0.0:
        return 0.0
    lam, vec = np.linalg.eigh(hi[:3, :3])
    b = np.zeros(3)
    for k in range(3):
        if lam[k] >= HARD_IRON_INFO:
            c = (vec[0, k] * hi[0, 3] + vec[1, k] * hi[1, 3] + vec[2, k] * hi[2, 3]) / lam[k]
            for i in range(3):
                b[i] += c * vec[i, k]
    field = hi[3, 0] / hi[3, 1]
    return float(math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]) / max(field, 1e-12))


@nb.njit(cache=True)
def _decide(sc: FloatArray, err: FloatArray, turn: FloatArray, hi: FloatArray, n: int) -> None:
    """Settle sensor n's status (see the module docstring)."""
    pairs = sc[n, M_PAIRS]
    if pairs < QUICK_PAIRS:
        return
    r = _ratios(err[n], turn[n])
    other = np.min(r[1:])
    pinned = np.linalg.eigvalsh(hi[n, :3, :3])[1] >= HARD_IRON_INFO  # two directions of b
    offset = hard_iron_share(hi[n])
    if (
        r[0] >= INCONSISTENT_RATIO
        or (other <= FITS_RATIO and other * DISTINCT <= r[0])
        or offset >= HARD_IRON_SHARE
    ):
        sc[n, M_STATUS] = INCONSISTENT
    elif pairs >= MIN_PAIRS and pinned and r[0] <= ALIGNED_RATIO and other >= DISTINCT * r[0]:
        sc[n, M_STATUS] = ALIGNED
    elif pairs >= MAX_PAIRS and r[0] > LATE_RATIO:
        sc[n, M_STATUS] = INCONSISTENT


@nb.njit(cache=True)
def _dropped(sc: FloatArray) -> bool:
    """Either sensor found inconsistent: both magnetometers are dropped."""
    return bool(sc[0, M_STATUS] == INCONSISTENT or sc[1, M_STATUS] == INCONSISTENT)


@nb.njit(cache=True)
def check_block(
    sc: FloatArray, dr: FloatArray, anchor: FloatArray, err: FloatArray, turn: FloatArray,
    raw: FloatArray, hi: FloatArray, cands: FloatArray, g1: FloatArray, g2: FloatArray, dt: FloatArray,
    m1: FloatArray, m2: FloatArray,
) -> int:  # fmt: skip
    """Run the check over rows (see :class:`MagFrameCheck`); blanks m1, m2 (N, 3) in place from the
    row on which a sensor is found inconsistent, and returns that row (−1: none in these rows)."""
    mb = np.empty(3)
    first = -1
    for k in range(dt.shape[0]):
        dropped = _dropped(sc)
        for n in range(2):
            if dropped or sc[n, M_STATUS] != UNDECIDED:
                continue
            g = g1[k] if n == 0 else g2[k]
            m = m1[k] if n == 0 else m2[k]
            if sc[n, M_ANCHORED] != 0.0:
                _rotate_by_rate(dr[n], g, dt[k])
                sc[n, M_SPAN] += dt[k]
            if not (math.isfinite(m[0]) and math.isfinite(m[1]) and math.isfinite(m[2])):
                continue
            norm = math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
            if norm <= 0.0:
                continue
            for i in range(3):
                mb[i] = m[i] / norm
            if g[0] * g[0] + g[1] * g[1] + g[2] * g[2] > ENDPOINT_RATE * ENDPOINT_RATE:
                continue
            renew = sc[n, M_ANCHORED] == 0.0 or sc[n, M_SPAN] > MAX_SPAN_S
            if not renew:
                tr = dr[n, 0, 0] + dr[n, 1, 1] + dr[n, 2, 2]
                turned = math.degrees(math.acos(min(1.0, max(-1.0, 0.5 * (tr - 1.0)))))
                if turned >= MIN_TURN_DEG:
                    _score_pair(dr[n], anchor[n], mb, cands, err[n], turn[n])
                    _add_offset_pair(dr[n], raw[n], m, hi[n])
                    sc[n, M_PAIRS] += 1.0
                    _decide(sc, err, turn, hi, n)
                    renew = True
            if renew:
                anchor[n, :] = mb
                raw[n, :] = m
                dr[n, :, :] = np.eye(3)
                sc[n, M_ANCHORED] = 1.0
                sc[n, M_SPAN] = 0.0
        if _dropped(sc):
            if first < 0 and not dropped:
                first = k
            m1[k, :] = math.nan
            m2[k, :] = math.nan
    return first
