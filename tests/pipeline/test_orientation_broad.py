"""Regression of both orientation filters on recorded BROAD data (excerpt in tests/data/broad, CC-BY-4.0)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from pipeline.orientation import FILTER_NAMES, make_orientation_filter
from pipeline.orientation.metrics import orientation_errors

REPO = Path(__file__).resolve().parents[2]
EXCERPT = REPO / "tests" / "data" / "broad" / "07_undisturbed_fast_rotation_B_16s-46s_every2nd.csv.gz"

#: measured on the excerpt at commit time (AQUA 9D 0.97, 6D 0.91 / 0.82 incl.; VQF 9D 1.00, 6D 0.91 / 0.82);
#: the bounds leave ~25 % room for harmless numerical changes and catch real regressions
BOUNDS_TOTAL_9D = {"aqua": 1.25, "vqf": 1.25}
BOUNDS_INCL_6D = {"aqua": 1.05, "vqf": 1.05}


def load(path: Path) -> dict[str, np.ndarray]:
    d = np.loadtxt(path, delimiter=",", skiprows=1)
    t = d[:, 0]
    rate = 1.0 / np.median(np.diff(t))
    return {
        "rate": np.array(rate),
        "dt": np.diff(t, prepend=t[0] - 1.0 / rate),
        "gyr": d[:, 1:4],
        "acc": d[:, 4:7],
        "mag": d[:, 7:10],
        "q": d[:, 10:14],
        "valid": d[:, 14] > 0.5,
    }


@pytest.fixture(scope="module")
def excerpt() -> dict[str, np.ndarray]:
    return load(EXCERPT)


def test_excerpt_shape(excerpt: dict[str, np.ndarray]) -> None:
    assert excerpt["gyr"].shape == (4286, 3)
    assert np.isclose(float(excerpt["rate"]), 285.714 / 2, rtol=1e-3)
    assert 2500 < int(excerpt["valid"].sum()) < 3200


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_broad_excerpt_9d(name: str, excerpt: dict[str, np.ndarray]) -> None:
    f = make_orientation_filter(name, rate_hz=float(excerpt["rate"]))
    q = f.update_batch(excerpt["gyr"], excerpt["acc"], excerpt["mag"], excerpt["dt"])
    e = orientation_errors(q, excerpt["q"], excerpt["valid"])
    assert e.total_deg < BOUNDS_TOTAL_9D[name], e
    # magnetic north of the IMU and the optical frame agree to a few degrees
    assert abs(e.heading_offset_deg) < 5.0, e


@pytest.mark.parametrize("name", FILTER_NAMES)
def test_broad_excerpt_6d(name: str, excerpt: dict[str, np.ndarray]) -> None:
    f = make_orientation_filter(name, rate_hz=float(excerpt["rate"]))
    q = f.update_batch(excerpt["gyr"], excerpt["acc"], None, excerpt["dt"])
    e = orientation_errors(q, excerpt["q"], excerpt["valid"])
    assert e.inclination_deg < BOUNDS_INCL_6D[name], e
    assert e.total_deg < BOUNDS_TOTAL_9D[name], e


def shared_broad() -> Path:
    env = os.environ.get("KNEE_SHARED_DATA")
    return (Path(env) if env else REPO.parent / "shared" / "data") / "broad"


@pytest.mark.slow
@pytest.mark.shared_data
def test_full_broad_9d_means() -> None:
    """All 8 trials: both filters must beat the README's ahrs-AQUA (5.45°) and stay near VQF (1.40°)."""
    files = sorted(shared_broad().glob("*.csv.gz"))
    if len(files) < 8:
        pytest.skip(f"BROAD trials absent under {shared_broad()} (set KNEE_SHARED_DATA)")
    means = {}
    for name in FILTER_NAMES:
        errs = []
        for path in files:
            d = load(path)
            f = make_orientation_filter(name, rate_hz=float(d["rate"]))
            q = f.update_batch(d["gyr"], d["acc"], d["mag"], d["dt"])
            errs.append(orientation_errors(q, d["q"], d["valid"]).total_deg)
        means[name] = float(np.mean(errs))
    # measured: AQUA 1.25, VQF 1.40 (the vqf package reproduces the README's VQF column)
    assert abs(means["vqf"] - 1.40) < 0.05, means
    assert means["aqua"] < 1.5, means
