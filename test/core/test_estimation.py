"""
kappa1 from trends: synthetic windows, the b_z parabola, the attitude and altitude decisions.

Also the detection test and its hysteresis.
"""


import numpy as np
import pytest
from conftest import TOL
from scipy.spatial.transform import Rotation

from radist_ros.core.conventions import phi_omega_kappa_from_rotation
from radist_ros.core.estimation import (
    Hysteresis,
    PairObservation,
    TrendFit,
    combine_trends,
    decide_altitude_reference,
    decide_attitude_reference,
    detection_test,
    fit_kappa1_bz,
    fit_kappa1_phi,
    trends_agree,
)


def synthetic_pairs(kappa1, n, b=0.3, noise_rad=0.0, seed=0, kappa1_applied=0.0, pose_noise=None):
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(n):
        true_rot = rng.normal(0, noise_rad)
        phi = true_rot - 2 * b * (kappa1 - kappa1_applied)
        pose = None if pose_noise is None else true_rot + rng.normal(0, pose_noise)
        pairs.append(PairObservation(1, b, phi, 1e-5, -b * b * (kappa1 - kappa1_applied)
                                     + 2 * b * true_rot * 0, 1e-5, 0.0, 0.0, kappa1_applied,
                                     pose, 0.0 if pose is not None else None,
                                     0.0 if pose is not None else None))
    return pairs


def test_phi_fit_exact_and_with_prior_correction():
    for kappa1_applied in (0.0, 0.02):
        fit = fit_kappa1_phi(synthetic_pairs(0.025, 8, kappa1_applied=kappa1_applied), 1e-6, False)
        assert fit.kappa1 == pytest.approx(0.025, rel=TOL['geometry'])
        assert fit.r2 == pytest.approx(1.0)


def test_phi_fit_error_is_covered_by_its_std():
    # 200 seeded windows with 0.5 deg of attitude wander: the std must cover the error
    z = []
    for seed in range(200):
        pairs = synthetic_pairs(0.02, 10, noise_rad=np.radians(0.5), seed=seed)
        fit = fit_kappa1_phi(pairs, np.radians(0.2), False)
        z.append((fit.kappa1 - 0.02) / fit.std)
    assert 0.7 < np.std(z) < 1.3


def test_bz_fit_recovers_the_parabola():
    # chained b_z of a strip with distortion only: e_j = b_zj + b_j Phi_(j-1)
    b, kappa1 = 0.3, 0.02
    pairs = [PairObservation(1, b, -2 * b * kappa1, 1e-5, -b * b * kappa1, 1e-5, 0, 0)
             for _ in range(6)]
    # the rotations are chained exactly, the model is first order in the accumulated angle
    # (here 0.06 rad): uncorrected it is off by its square, corrected with kappa1_applied exact
    assert fit_kappa1_bz(pairs).kappa1 == pytest.approx(kappa1, rel=TOL['bz_first_order_rel'])
    corrected = [PairObservation(1, b, 0.0, 1e-5, 0.0, 1e-5, 0, 0, kappa1_applied=kappa1)] * 6
    assert fit_kappa1_bz(corrected).kappa1 == pytest.approx(kappa1, rel=TOL['bag_round_trip'])


def level_strip_pairs(kappa1, n, wander_rad, seed, b=0.3):
    """
    Make the exact relative orientations of a level strip with the distortion of eq. (9).

    Exact relative orientations of a level strip whose cameras wander, plus the distortion
    signature of eq. (9) (phi' = -2 b kappa1, b_z = -b^2 kappa1), in pair units (height 1).
    """
    rng = np.random.default_rng(seed)
    cams = [Rotation.from_rotvec(rng.normal(0, wander_rad, 3)).as_matrix() for _ in range(n + 1)]
    pairs = []
    for j in range(n):
        base = cams[j].T @ np.array([b, 0.0, 0.0])      # C_j^T (X_(j+1) - X_j)
        phi, omega, kappa = phi_omega_kappa_from_rotation(cams[j].T @ cams[j + 1])
        bx = base[0]
        pairs.append(PairObservation(
            1, bx, phi - 2 * bx * kappa1, 1e-5, base[2] - bx**2 * kappa1, 1e-5, omega, kappa,
            by=base[1]))
    return pairs


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_bz_fit_is_free_of_real_attitude_wander(seed):
    # 1 deg of wander per camera: the phi trend is lost in it, the chained b_z is not
    pairs = level_strip_pairs(0.02, 12, np.radians(1.0), seed)
    bz = fit_kappa1_bz(pairs)
    phi = fit_kappa1_phi(pairs, np.radians(1.0), False)
    assert bz.kappa1 == pytest.approx(0.02, rel=TOL['bz_wander_rel'])
    assert bz.std < phi.std / 100
    # the tilt of the first camera is fitted, not mistaken for distortion
    assert fit_kappa1_bz(level_strip_pairs(0.0, 12, np.radians(1.0), seed)).kappa1 == \
        pytest.approx(0.0, abs=TOL['bz_tilt_kappa1'])


def test_bz_fit_needs_a_degree_of_freedom():
    two_pairs = level_strip_pairs(0.02, 2, 0.0, 0)   # kappa1 and the tilt: fitted exactly
    assert not np.isfinite(fit_kappa1_bz(two_pairs).kappa1)
    assert np.isfinite(fit_kappa1_bz(level_strip_pairs(0.02, 3, 0.0, 0)).kappa1)
    two_strips = level_strip_pairs(0.02, 5, 0.0, 0) + [
        PairObservation(2, p.b, p.phi_rad, p.phi_std_rad, p.bz, p.bz_std, p.omega_rad,
                        p.kappa_rad) for p in level_strip_pairs(0.02, 4, 0.0, 1)]
    fit = fit_kappa1_bz(two_strips)
    assert fit.kappa1 == pytest.approx(0.02, rel=TOL['bz_first_order_rel'])
    assert fit.dof == 9 - 1 - 2


def test_combination_weights_by_variance_and_inflates_on_disagreement():
    phi, bz = TrendFit(0.03, 0.01, 1.0, 0.2, 9), TrendFit(0.02, 0.001, 1.0, 0.9, 8)
    best = combine_trends(phi, bz)
    assert best.kappa1 == pytest.approx((0.03 / 1e-4 + 0.02 / 1e-6) / (1e4 + 1e6))
    assert best.std == pytest.approx((1e4 + 1e6) ** -0.5)   # 1 sigma apart: no inflation
    assert best.dof == 8 and 0.89 < best.r2 < 0.9
    far = combine_trends(TrendFit(0.05, 0.001, 1.0, 0.9, 9), bz)   # 21 sigma apart
    assert far.std == pytest.approx(np.sqrt(far.chi2_reduced / 2e6))
    nan_bz = TrendFit(float('nan'), float('inf'), float('nan'), 0.0, 0)
    assert combine_trends(phi, nan_bz) == phi


def test_trends_agree_unless_both_are_significant_and_opposite():
    strong = TrendFit(0.02, 0.001, 1, 1, 9)
    assert trends_agree(strong, TrendFit(0.01, 0.001, 1, 1, 9))
    assert trends_agree(strong, TrendFit(-0.001, 0.001, 1, 1, 9))      # b_z within 1 sigma
    assert not trends_agree(strong, TrendFit(-0.01, 0.001, 1, 1, 9))
    table_bz = TrendFit(-0.001, float('nan'), float('nan'), float('nan'), 9)
    assert not trends_agree(strong, table_bz)                          # signs only


def test_attitude_reference_decision():
    good = synthetic_pairs(0.02, 8, noise_rad=np.radians(1), pose_noise=np.radians(0.05))
    used = decide_attitude_reference(good, 0.05, 0.2, 3.0)
    assert used.used, used.reason
    fit = fit_kappa1_phi(good, np.radians(0.07), True)
    assert fit.kappa1 == pytest.approx(0.02, rel=TOL['eq9_rel'])
    bad = [PairObservation(1, 0.3, 0.0, 1e-5, 0.0, 1e-5, 0.0, 0.0, 0.0, 0.0,
                           np.radians(3.0) * (-1) ** i, 0.0) for i in range(8)]
    dropped = decide_attitude_reference(bad, 0.05, 0.2, 3.0)
    assert not dropped.used and 'disagrees' in dropped.reason
    assert not decide_attitude_reference(good, 1.0, 0.2, 3.0).used  # not worth it
    assert not decide_attitude_reference(synthetic_pairs(0.02, 3), 0.05, 0.2, 3.0).used


def test_hysteresis_does_not_flicker():
    h = Hysteresis(on_count=2, off_count=3)
    assert [h.update(x) for x in [True, False, True, True, False, True, False, False, False]] \
        == [False, False, False, True, True, True, True, True, False]


def hunting_strip(kappa1, n, swing_m, drift_m=0.0, seed=0, height_m=80.0, base_m=24.0):
    """
    Make a level strip whose true altitude swings by ``swing_m`` (an altitude hold hunting).

    The pairs' b_z carry the true height gains (in pair units, height of the left camera 1)
    with the distortion of eq. (9); the pose altitude is the true one plus a drift growing to
    ``drift_m`` over the strip (a consumer GPS), and the image base ``b`` the true base / height
    with 0.3 % noise (the image scale's).
    """
    rng = np.random.default_rng(seed)
    z = height_m + swing_m * np.sin(np.pi * np.arange(n + 1) / n)  # a hump over the strip
    pose_z = z + drift_m * np.arange(n + 1) / n
    pairs = []
    for j in range(n):
        b = base_m / z[j] * (1 + rng.normal(0, 0.003))
        gain = (z[j + 1] - z[j]) / z[j]
        pairs.append(PairObservation(1, b, -2 * b * kappa1, 1e-5, gain - b * b * kappa1, 1e-5,
                                     0.0, 0.0, pose_heights_m=(pose_z[j], pose_z[j + 1]),
                                     pose_base_m=base_m))
    return pairs


def test_the_pose_altitude_takes_a_hunting_altitude_out_of_the_bz_fit():
    # 2 m of swing at 80 m bends b_z as much as a 2-3 px corner: level flight reads it as
    # distortion, the pose altitude (exact here, stated to 5 cm) subtracts it
    pairs = hunting_strip(0.02, 10, swing_m=2.0)
    level = fit_kappa1_bz(pairs)
    with_altitude = fit_kappa1_bz(pairs, altitude_sigma_m=0.05)
    assert abs(level.kappa1 - 0.02) > 0.2 * 0.02
    assert with_altitude.kappa1 == pytest.approx(0.02, rel=TOL['bz_first_order_rel'] * 5)


def test_the_altitude_reference_is_used_only_when_it_agrees_and_is_needed():
    hunting = hunting_strip(0.02, 10, swing_m=2.0)
    used = decide_altitude_reference(hunting, 0.05, 3.0)
    assert used.used and 'agrees with the image scale' in used.reason
    # a GPS stated to 1 m cannot tell 2 m of swing from its own noise
    gps = decide_altitude_reference(hunting, 1.0, 3.0)
    assert not gps.used and gps.reason.endswith('level flight kept')
    # level flight needs no reference: it is the more precise one
    assert not decide_altitude_reference(hunting_strip(0.02, 10, 0.0), 0.05, 3.0).used
    # a GPS altitude climbing 30 m that the image scale does not see is dropped, with the reason
    drifting = decide_altitude_reference(hunting_strip(0.02, 10, 2.0, drift_m=30.0), 0.05, 3.0)
    assert not drifting.used and 'disagrees with the image scale' in drifting.reason
    assert drifting.rms_m > 5.0
    no_pose = hunting[:-1] + [PairObservation(1, 0.3, 0.0, 1e-5, 0.0, 1e-5, 0.0, 0.0)]
    assert decide_altitude_reference(no_pose, 0.05, 3.0).reason == \
        'no pose altitude for every pair'
    assert not decide_altitude_reference(hunting, 0.05, 3.0, enabled=False).used


def test_a_failed_detection_says_what_it_rested_on():
    phi = TrendFit(0.0001, 0.001, 1.0, 0.1, 5)
    no_bz = TrendFit(float('nan'), float('inf'), float('nan'), 0.0, 0)
    test = detection_test(phi, phi, no_bz, 0.1, 0.01, 0.5, 2.5, 3, 6,
                          ('straight flight', 'level flight'))
    assert not test.passed
    assert test.failed[-1] == 'tested phi_trend (straight flight), bz_trend left out (no estimate)'
    bz = TrendFit(0.0001, 0.001, 1.0, 0.1, 5)
    test = detection_test(phi, phi, bz, 0.1, 0.01, 0.5, 2.5, 3, 6,
                          ('pose attitude', 'pose altitude'))
    assert test.failed[-1] == 'tested phi_trend (pose attitude), bz_trend (pose altitude)'


def test_an_unusable_bz_fit_never_vetoes_the_detection():
    """
    Two pairs per strip leave the b_z fit no degree of freedom (NaN).

    It cannot contradict a clear phi trend, so the test passes on phi alone.
    """
    phi = TrendFit(0.03, 0.001, 1.0, 0.9, 5)
    no_bz = TrendFit(float('nan'), float('inf'), float('nan'), 0.0, 0)
    assert trends_agree(phi, no_bz) and trends_agree(no_bz, phi)
    test = detection_test(phi, phi, no_bz, 12.0, 0.01, 0.5, 2.5, 3, 6)
    assert test.passed and test.bz_agrees and test.failed == []
