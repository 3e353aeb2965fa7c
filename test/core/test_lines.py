"""kappa1 from straight lines: closed form on exact chains, and roads rendered by the simulator."""

import numpy as np
import pytest

from radist_ros.core.conventions import camera_matrix, distort_points
from radist_ros.core.lines import kappa1_from_chains, kappa1_from_lines
from radist_ros.offline.simulate import Flight, FlightSpec

K = camera_matrix(1100.0, 1100.0, 639.5, 479.5)


def exact_chains(kappa1, n_lines=6, seed=0):
    """Points along straight world lines across the image, imaged through kappa1 (px)."""
    rng = np.random.default_rng(seed)
    chains = []
    for _ in range(n_lines):
        centre = rng.uniform(-0.3, 0.3, 2)
        angle = rng.uniform(0, np.pi)
        t = np.linspace(-0.5, 0.5, 80)[:, None]
        ideal = centre + t * np.array([np.cos(angle), np.sin(angle)])
        chains.append(distort_points(ideal, kappa1) * K[0, 0] + K[:2, 2])
    return chains


def test_exact_straight_lines_give_kappa1_back():
    est = kappa1_from_chains(exact_chains(0.035), K)
    assert est.kappa1 == pytest.approx(0.035, rel=1e-6)
    assert est.rms_px < 1e-6 and est.chains == 6 and est.points == 6 * 80


def test_two_lines_are_too_few():
    with pytest.raises(ValueError, match='2 straight edge chains found, 3 needed'):
        kappa1_from_chains(exact_chains(0.035, 2), K)


@pytest.mark.slow
def test_roads_in_rendered_images_give_kappa1_within_5_percent():
    """
    Eight straight roads over flat ground, three images per flight, five seeded flights.

    Each within 5 % of a 15 px truth (measured: within 3.5 % on twenty flights,
    docs/benchmarks.md, lines; seed 2 was 8.6 % low with a soft-L1 loss alone, its edge points
    near road crossings pulling its chains straight), and a lens without distortion is found
    within two of its sigmas of none, a sigma under a pixel at the corner (-0.97 +- 0.88 px;
    +0.08 +- 0.80 px with a soft-L1 loss alone: half a pixel, the bound before, was less than
    that sigma).
    """
    for seed in range(1, 6):
        spec = FlightSpec(corner_px=15.0, frames=5, roads=8, relief_m=0.0, seed=seed)
        flight = Flight(spec)
        images = [gray for _, gray in flight.images()][::2]
        error = kappa1_from_lines(images, spec.K).kappa1 / flight.kappa1 - 1.0
        assert abs(error) <= 0.05, (seed, error)
    spec = FlightSpec(corner_px=0.0, frames=3, roads=8, relief_m=0.0, seed=1)
    zero = kappa1_from_lines([gray for _, gray in Flight(spec).images()], spec.K)
    to_corner_px = (np.hypot(639.5, 479.5) / 1100.0)**3 * 1100.0
    assert zero.kappa1_std * to_corner_px < 1.0  # a 15 px lens stands out by 15 sigma
    assert abs(zero.kappa1) < 2.0 * zero.kappa1_std
