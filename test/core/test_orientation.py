"""Relative orientation against exact synthetic geometry and the paper's closed forms."""

import cv2
import numpy as np
import pytest
from conftest import TOL, project_pair, random_ground

from radist_ros.core.conventions import (
    camera_matrix,
    correct_points,
    distort_points,
    rotation_about_z,
    rotation_from_phi_omega_kappa,
)
from radist_ros.core.orientation import (
    align_points,
    baseline_angle_rad,
    coplanarity_jacobian_px,
    coplanarity_residuals_px,
    essential_start,
    six_point_orientation,
    solve_relative_orientation,
    triangulate_depths,
)
from radist_ros.core.params import make_params
from radist_ros.core.pipeline import Pipeline
from radist_ros.core.records import Camera
from radist_ros.core.refinement import image_scale_baseline


def test_recovers_parameters_exactly_without_distortion():
    rng = np.random.default_rng(0)
    bx = 0.3
    truth = np.array([0.004, -0.006, 0.01, -0.008, 0.02])
    left, right = project_pair(random_ground(rng, 300, bx), bx, truth)
    ro = solve_relative_orientation(left, right, bx, focal_px=1100.0)
    assert np.allclose(ro.params, truth, atol=TOL['orientation_exact'])
    assert ro.residual_rms_px < 1e-6
    lam, mu = triangulate_depths(left, right, ro)
    assert np.all(lam > 0.9) and np.all(mu > 0.9)


def test_the_coplanarity_jacobian_is_the_central_difference():
    """The closed-form derivatives agree with central differences, far from vertical too."""
    from scipy.optimize._numdiff import approx_derivative

    rng = np.random.default_rng(3)
    bx = 0.3
    left, right = project_pair(random_ground(rng, 100, bx), bx,
                               np.array([0.02, -0.03, 0.05, -0.04, 0.1]))
    for params in ([0.0, 0.0, 0.0, 0.0, 0.0], [0.05, -0.04, 0.2, -0.25, 0.6]):
        args = (bx, left, right, 1100.0)
        closed = coplanarity_jacobian_px(np.array(params), *args)
        central = approx_derivative(coplanarity_residuals_px, np.array(params), method='3-point',
                                    args=args)
        assert np.abs(closed - central).max() <= TOL['closed_jacobian_rel'] * \
            np.abs(central).max()


def test_gross_false_matches_are_dropped_and_solved_without():
    """
    Soft-L1 alone leaves a bounded pull.

    Two false matches hundreds of pixels off moved phi by tenths of a degree on simulated 45 deg
    strips. The re-solve without them is exact.
    """
    rng = np.random.default_rng(1)
    bx = 0.3
    truth = np.array([0.004, -0.006, 0.01, -0.008, 0.02])
    left, right = project_pair(random_ground(rng, 300, bx), bx, truth)
    right[[10, 200]] += [[0.3, -0.45], [-0.2, 0.3]]   # 330-500 px of vertical parallax
    soft_only = solve_relative_orientation(left, right, bx, focal_px=1100.0,
                                           inlier_threshold_px=1e6)
    ro = solve_relative_orientation(left, right, bx, focal_px=1100.0)
    assert abs(soft_only.phi_rad - truth[2]) > 1e-4
    assert np.allclose(ro.params, truth, atol=TOL['orientation_exact'])
    assert ro.inliers == 298 and ro.residual_rms_px < 1e-6


def six_standard_points(b, d):
    return np.array([[0, 0], [b, 0], [0, d], [b, d], [0, -d], [b, -d]], float)


def test_eq6_is_exact_for_the_linear_model_eq5():
    b, d = 0.3, 0.35
    by, bz, phi, omega, kappa = 1e-3, -2e-3, 3e-3, -1e-3, 2e-3
    q = []
    for x, y in six_standard_points(b, d):
        xr, yr = x - b, y
        q.append(by + yr * bz + xr * yr * phi + (1 + yr**2) * omega + xr * kappa)
    sol = six_point_orientation(np.array(q), b, d)
    assert [sol[k] for k in ('by', 'bz', 'phi_rad', 'omega_rad', 'kappa_rad')] == \
        pytest.approx([by, bz, phi, omega, kappa], abs=TOL['linear_exact'])


def test_eq6_and_least_squares_agree_on_six_standard_points():
    b, d = 0.3, 0.35
    truth = np.array([5e-4, -1e-3, 1.5e-3, -8e-4, 1e-3])
    R = rotation_from_phi_omega_kappa(*truth[2:])
    left = six_standard_points(b, d)
    # ground points under the left image at depth 1, seen from the right camera
    ground = np.hstack([left, -np.ones((6, 1))])
    local = (ground - np.array([b, *truth[:2]])) @ R
    right = local[:, :2] / -local[:, 2:3]
    ro = solve_relative_orientation(left, right, b)
    q = left[:, 1] - right[:, 1]
    six = six_point_orientation(q, b, d)
    assert np.allclose(ro.params, truth, atol=TOL['geometry'])  # exact, 6 points, 5 unknowns
    linear = np.array([six[k] for k in ('by', 'bz', 'phi_rad', 'omega_rad', 'kappa_rad')])
    assert np.allclose(linear, truth, atol=TOL['eq6_first_order'])  # O(param^2) error


def test_eq9_distortion_shows_in_phi_and_bz():
    """Duan eq. (9): phi' = -2 b kappa1, b_z = -b^2 kappa1 (2-5 % shortfall, docs/facts.md)."""
    rng = np.random.default_rng(2)
    bx = 0.3
    kappa1 = 0.03
    left, right = project_pair(random_ground(rng, 600, bx), bx, np.zeros(5))
    left_d, right_d = distort_points(left, kappa1), distort_points(right, kappa1)
    b = float(np.median(left_d[:, 0] - right_d[:, 0]))
    ro = solve_relative_orientation(left_d, right_d, b, focal_px=1100.0, robust_scale_px=50)
    assert ro.phi_rad == pytest.approx(-2 * b * kappa1, rel=TOL['eq9_rel'])
    assert ro.bz == pytest.approx(-b**2 * kappa1, rel=TOL['eq9_rel'])
    # correcting with the truth removes the effect
    corr = solve_relative_orientation(correct_points(left_d, kappa1),
                                      correct_points(right_d, kappa1), bx, focal_px=1100.0)
    assert abs(corr.phi_rad) < 1e-9 and abs(corr.bz) < 1e-9


def test_baseline_alignment():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.5, 0.5, (50, 2))
    angle = np.radians(135.0)
    shifted = pts - 0.2 * np.array([np.cos(angle), np.sin(angle)])
    assert baseline_angle_rad(pts, shifted) == pytest.approx(angle)
    parallax = align_points(pts, angle) - align_points(shifted, angle)
    assert np.allclose(parallax, [0.2, 0.0])


def test_too_few_points_is_an_error():
    with pytest.raises(ValueError, match='at least 6'):
        solve_relative_orientation(np.zeros((5, 2)), np.zeros((5, 2)), 0.3)


def _rotated_pair(seed=3, noise_px=0.2, focal_px=1100.0):
    """Return a fixed wing's pair: 15 deg of phi, -8 of omega, 10 of kappa, a crabbed base."""
    rng = np.random.default_rng(seed)
    bx = 0.35
    truth = np.array([0.06, 0.04, np.radians(15.0), np.radians(-8.0), np.radians(10.0)])
    left, right = project_pair(random_ground(rng, 800, bx), bx, truth)
    left = left + rng.normal(0.0, noise_px / focal_px, left.shape)
    right = right + rng.normal(0.0, noise_px / focal_px, right.shape)
    return left, right, bx, truth


def test_the_essential_start_reads_a_strongly_rotated_pair():
    """
    Start a 15 deg pair from the essential matrix; the orientation from it is exact.

    The start is within a degree and a hundredth of the base; the orientation from it reaches
    the truth to the noise.
    """
    left, right, bx, truth = _rotated_pair()
    start = essential_start(left, right, bx, 1100.0)
    assert np.allclose(start[:2], truth[:2], atol=0.01)
    assert np.allclose(start[2:], truth[2:], atol=np.radians(1.0))
    ro = solve_relative_orientation(left, right, bx, 1100.0, initial=start)
    assert np.allclose(ro.params, truth, atol=TOL['orientation_noisy'])
    assert ro.residual_rms_px < 0.35  # the noise of two images: 0.2 px x sqrt(2)


def test_a_rotated_pair_gets_its_base_direction_from_its_orientation():
    """
    The median parallax mistakes a 15 deg rotation for a base; the pipeline does not.

    The pair's base lies at 100 deg in the image. The median parallax reads it tens of degrees
    off (Seneca strip B: 78-120 deg and once -106 deg where the essential matrix read 92-103);
    the pipeline's direction, corrected by the pair's solved base, is within half a degree.
    """
    left, right, bx, truth = _rotated_pair()
    angle = np.radians(100.0)
    left, right = align_points(left, -angle), align_points(right, -angle)  # base at 100 deg
    crab = np.arctan2(truth[0], bx)
    median_error = abs(baseline_angle_rad(left, right) - (angle + crab))
    camera = Camera(1280, 960, camera_matrix(1100.0, 1100.0, 639.5, 479.5))
    pipeline = Pipeline(make_params(), camera)
    assert median_error > np.radians(5.0)
    assert abs(pipeline._baseline_angle(left, right, solve=True)[0] - (angle + crab)) < \
        np.radians(0.5)


def test_a_pair_whose_pitch_outruns_its_base_is_oriented_forwards():
    """
    A short base and a 15 deg pitch backwards: the points move against the flight.

    Seneca strip B, photos 53803 and 53807: the camera's pitch shifted the points more than
    the base, so the median parallax pointed backwards and, along the essential matrix's base,
    the median x-parallax was negative; the fit kept was the mirror solution, every point
    behind the cameras, and the photo was lost (``no_parallax``). With the rotation taken out
    of the parallax the base comes out forwards, in direction and length, and the pair is
    oriented.
    """
    rng = np.random.default_rng(11)
    bx = 0.15
    truth = np.array([0.01, 0.0, np.radians(-15.0), np.radians(3.0), np.radians(12.0)])
    left, right = project_pair(random_ground(rng, 600, bx), bx, truth)
    left = left + rng.normal(0.0, 0.2 / 1100.0, left.shape)
    right = right + rng.normal(0.0, 0.2 / 1100.0, right.shape)
    angle = np.radians(100.0)
    left, right = align_points(left, -angle), align_points(right, -angle)  # base at 100 deg
    assert abs(np.angle(np.exp(1j * (baseline_angle_rad(left, right) - angle)))) > \
        np.radians(90.0)  # the median parallax points backwards
    camera = Camera(1280, 960, camera_matrix(1100.0, 1100.0, 639.5, 479.5))
    pipeline = Pipeline(make_params(), camera)
    measured, rotation = pipeline._baseline_angle(left, right, solve=True)
    crab = np.arctan2(truth[0], bx)
    assert abs(measured - (angle + crab)) < np.radians(0.5)
    turn = rotation_about_z(angle)
    true_rotation = turn @ rotation_from_phi_omega_kappa(*truth[2:]) @ turn.T
    assert np.degrees(np.linalg.norm(cv2.Rodrigues(rotation.T @ true_rotation)[0])) < 0.5
    aligned_left, aligned_right = align_points(left, measured), align_points(right, measured)
    back = rotation_about_z(measured)
    assert image_scale_baseline(aligned_left, aligned_right,
                                back.T @ rotation @ back) == pytest.approx(bx, rel=0.02)
