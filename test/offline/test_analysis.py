"""The report's tie-point residuals against radius (``radist_ros/offline/analysis.py``)."""

from dataclasses import replace

import numpy as np
from conftest import TOL, project_pair, random_ground

from radist_ros.core.conventions import distort_points
from radist_ros.core.records import PairData
from radist_ros.core.refinement import orient_pair
from radist_ros.offline.analysis import RESIDUAL_BANDS, residual_profile

TRUTH = np.array([0.004, -0.006, 0.01, -0.008, 0.02])  # by, bz, phi, omega, kappa
FOCAL_PX = 1100.0
KAPPA1 = 0.05  # paper convention: about 14 px at the corner of the points' 0.66 radius


def _pairs(kappa1_applied):
    pairs = []
    for seed in range(3):
        bx = 0.3
        left, right = project_pair(random_ground(np.random.default_rng(seed), 400, bx), bx,
                                   TRUTH)
        pair = PairData(1, 2 * seed, 2 * seed + 1, distort_points(left, KAPPA1),
                        distort_points(right, KAPPA1), np.arange(400), np.arange(400), None)
        orient_pair(pair, kappa1_applied, FOCAL_PX, 1.0)
        pairs.append(pair)
    return pairs


def test_exact_points_corrected_with_the_true_lens_leave_no_residual_and_uncorrected_grow():
    corner_px = 0.7 * FOCAL_PX
    profile = residual_profile(_pairs(0.0), _pairs(KAPPA1), FOCAL_PX, corner_px)
    assert profile.radii_px.shape == (RESIDUAL_BANDS,)
    assert profile.radii_px[0] == corner_px / RESIDUAL_BANDS / 2
    used = profile.points > 0
    assert profile.points.sum() == 3 * 400 and used.sum() >= RESIDUAL_BANDS - 2
    assert np.all(profile.after_px[used] < TOL['orientation_exact'])
    before = profile.before_px[used]
    assert np.all(before > 100 * TOL['orientation_exact'])  # the lens shows as residual
    assert before[-1] > 2 * before[:3].min()  # growing towards the corner


def test_the_pairs_given_are_not_changed():
    pairs = _pairs(0.0)
    copies = [replace(p) for p in pairs]
    residual_profile(pairs, pairs, FOCAL_PX, 0.7 * FOCAL_PX)
    assert all(p.ro == c.ro and p.kappa1_applied == c.kappa1_applied
               for p, c in zip(pairs, copies, strict=True))
