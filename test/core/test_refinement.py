"""Re-correcting the points with the estimate and re-orienting the stale pairs."""

import numpy as np
import pytest
from conftest import TOL, project_pair, random_ground

from radist_ros.core.conventions import (
    correct_points,
    distort_points,
    rotation_from_phi_omega_kappa,
)
from radist_ros.core.records import PairData
from radist_ros.core.refinement import image_scale_baseline, is_stale, orient_pair, refine

TRUTH = np.array([0.004, -0.006, 0.01, -0.008, 0.02])  # by, bz, phi, omega, kappa


def exact(ro, bx=0.3) -> bool:
    """
    Tell whether the orientation is the true one.

    Angles, and the base up to the model scale (b_x is the median x-parallax, not the true 0.3).
    """
    scaled = np.concatenate([ro.params[:2] * bx / ro.bx, ro.params[2:]])
    return bool(np.allclose(scaled, TRUTH, atol=TOL['orientation_exact']))


def distorted_pair(kappa1, seed=0, bx=0.3):
    """Make an exact pair whose points went through a lens of ``kappa1`` (paper convention)."""
    left, right = project_pair(random_ground(np.random.default_rng(seed), 400, bx), bx, TRUTH)
    return PairData(1, 0, 1, distort_points(left, kappa1), distort_points(right, kappa1),
                    np.arange(400), np.arange(400), None)


def test_orient_pair_with_the_true_correction_is_exact():
    pair = distorted_pair(0.03)
    orient_pair(pair, 0.0, 1100.0, 1.0)
    as_imaged = pair.ro.params
    orient_pair(pair, 0.03, 1100.0, 1.0)
    assert pair.kappa1_applied == 0.03
    assert exact(pair.ro)
    assert not np.allclose(as_imaged[2:], TRUTH[2:], atol=TOL['distortion_shows_rad'])
    assert pair.depth_left.shape == (400,) and np.all(pair.depth_left > 0)


def test_image_scale_baseline_is_the_median_x_parallax():
    left = np.array([[0.5, 0.0], [0.4, 0.1], [0.1, -0.2]])
    right = left - np.array([[0.30, 0.0], [0.31, 0.0], [0.29, 0.0]])
    assert image_scale_baseline(left, right) == pytest.approx(0.30)


def test_image_scale_baseline_takes_the_rotation_out():
    """
    The rotation taken out of the parallax, a pitched pair's base is its length again.

    A 15 deg pitch moves the points backwards by more than a short base: the median x-parallax
    is negative; with the right camera's rotation taken out it is the base over the height.
    """
    bx = 0.15
    truth = np.array([0.01, 0.0, np.radians(-15.0), np.radians(3.0), np.radians(12.0)])
    left, right = project_pair(random_ground(np.random.default_rng(0), 400, bx), bx, truth)
    assert image_scale_baseline(left, right) < 0.0
    rotation = rotation_from_phi_omega_kappa(*truth[2:])
    assert image_scale_baseline(left, right, rotation) == pytest.approx(bx, rel=0.01)


def test_a_re_orientation_keeps_the_pairs_gauge():
    """
    Re-oriented with a new correction, a pair keeps its ``bx`` (the scale it was chained in).

    The corrected points' median parallax differs from the first one, but the pair's
    transferred scale was measured in the first gauge: re-measuring it moved the Brighton Beach
    block's corner by 1.2 px.
    """
    pair = distorted_pair(0.03)
    orient_pair(pair, 0.0, 1100.0, 1.0)
    gauge = pair.ro.bx
    orient_pair(pair, 0.03, 1100.0, 1.0)
    assert pair.ro.bx == gauge
    assert image_scale_baseline(correct_points(pair.left, 0.03),
                                correct_points(pair.right, 0.03)) != pytest.approx(gauge, abs=1e-4)
    assert exact(pair.ro)


def test_a_pair_is_stale_beyond_the_tolerance_or_the_floor():
    pair = distorted_pair(0.0)
    pair.kappa1_applied = 0.0100
    assert not is_stale(pair, 0.0105, tolerance=0.1, kappa_floor=1e-4)   # 5 % of 0.0105
    assert is_stale(pair, 0.0115, tolerance=0.1, kappa_floor=1e-4)       # 13 %
    pair.kappa1_applied = 0.0
    assert not is_stale(pair, 5e-6, tolerance=0.1, kappa_floor=1e-4)     # noise below floor


def test_refine_reorients_stale_pairs_until_the_estimate_holds():
    pairs = [distorted_pair(0.03, seed) for seed in range(3)]
    for pair in pairs:
        orient_pair(pair, 0.0, 1100.0, 1.0)
    calls = []

    class Fixed:
        kappa1 = 0.03

    def estimate(window):
        calls.append([p.kappa1_applied for p in window])
        return Fixed()

    result, rounds = refine(pairs, estimate, 1100.0, 1.0, 0.1, 1e-4, max_iterations=4)
    assert rounds == 1 and result.kappa1 == 0.03
    assert calls == [[0.0] * 3, [0.03] * 3]
    assert all(exact(p.ro) for p in pairs)
    _, rounds = refine(pairs, estimate, 1100.0, 1.0, 0.1, 1e-4, max_iterations=0)
    assert rounds == 0
