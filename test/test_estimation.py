"""kappa1 from trends: the paper's Table II, synthetic windows, attitude decision, hysteresis."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from radist_ros.cli import main
from radist_ros.conventions import phi_omega_kappa_from_rotation
from radist_ros.estimation import (
    Hysteresis, PairObservation, TrendFit, combine_trends, decide_attitude_reference,
    fit_kappa1_bz, fit_kappa1_phi, trends_agree)

TABLE1 = Path(__file__).parent / 'data' / 'duan_table1.csv'
# Duan et al. 2017, Table II: kappa1 from (b_z)_n and from (phi)_n, n = 2..9
TABLE2 = [(5.9700e-5, 7.9818e-5), (1.8475e-5, 6.5771e-5), (1.9189e-5, 7.1478e-5),
          (3.7331e-5, 6.7929e-5), (3.7228e-5, 6.3782e-5), (4.1564e-5, 6.5436e-5),
          (4.0325e-5, 6.0846e-5), (4.0581e-5, 6.1853e-5)]


def test_from_orientation_reproduces_table2(capsys):
    assert main(['from-orientation', str(TABLE1), '--focal', '1', '--baseline', '100',
                 '--json']) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r['n'] for r in rows] == list(range(2, 10))
    for row, (bz, phi) in zip(rows, TABLE2, strict=True):
        # 4 significant digits agree (the table prints 5, rounded half up)
        assert f'{row["kappa1_bz"]:.3e}' == f'{bz:.3e}'
        assert f'{row["kappa1_phi"]:.3e}' == f'{phi:.3e}'
        assert row['kappa1_bz'] == pytest.approx(bz, rel=1e-4)
        assert row['kappa1_phi'] == pytest.approx(phi, rel=1e-4)
    # the paper finds distortion in this strip; our trend test agrees once enough pairs exist
    assert rows[-1]['detected'] is True
    assert rows[0]['detected'] is False  # one pair is no trend


def test_from_orientation_bad_table_is_one_line(tmp_path, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('image,bx,by\n1,0,0\n')
    assert main(['from-orientation', str(bad), '--focal', '1', '--baseline', '1']) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'header must be' in err


def synthetic_pairs(kappa1, n, b=0.3, noise_rad=0.0, seed=0, kappa_c=0.0, pose_noise=None):
    rng = np.random.default_rng(seed)
    pairs = []
    for _ in range(n):
        true_rot = rng.normal(0, noise_rad)
        phi = true_rot - 2 * b * (kappa1 - kappa_c)
        pose = None if pose_noise is None else true_rot + rng.normal(0, pose_noise)
        pairs.append(PairObservation(1, b, phi, 1e-5, -b * b * (kappa1 - kappa_c)
                                     + 2 * b * true_rot * 0, 1e-5, 0.0, 0.0, kappa_c,
                                     pose, 0.0 if pose is not None else None,
                                     0.0 if pose is not None else None))
    return pairs


def test_phi_fit_exact_and_with_prior_correction():
    for kappa_c in (0.0, 0.02):
        fit = fit_kappa1_phi(synthetic_pairs(0.025, 8, kappa_c=kappa_c), 1e-6, False)
        assert fit.kappa1 == pytest.approx(0.025, rel=1e-9)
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
    # (here 0.06 rad): uncorrected it is off by its square, corrected with kappa_c exact
    assert fit_kappa1_bz(pairs).kappa1 == pytest.approx(kappa1, rel=2e-3)
    corrected = [PairObservation(1, b, 0.0, 1e-5, 0.0, 1e-5, 0, 0, kappa_c=kappa1)] * 6
    assert fit_kappa1_bz(corrected).kappa1 == pytest.approx(kappa1, rel=1e-12)


def level_strip_pairs(kappa1, n, wander_rad, seed, b=0.3):
    """Exact relative orientations of a level strip whose cameras wander, plus the distortion
    signature of eq. (9) (phi' = -2 b kappa1, b_z = -b^2 kappa1), in pair units (height 1)."""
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
    assert bz.kappa1 == pytest.approx(0.02, rel=0.01)
    assert bz.std < phi.std / 100
    # the tilt of the first camera is fitted, not mistaken for distortion
    assert fit_kappa1_bz(level_strip_pairs(0.0, 12, np.radians(1.0), seed)).kappa1 == \
        pytest.approx(0.0, abs=2e-4)


def test_bz_fit_needs_a_degree_of_freedom():
    two_pairs = level_strip_pairs(0.02, 2, 0.0, 0)   # kappa1 and the tilt: fitted exactly
    assert not np.isfinite(fit_kappa1_bz(two_pairs).kappa1)
    assert np.isfinite(fit_kappa1_bz(level_strip_pairs(0.02, 3, 0.0, 0)).kappa1)
    two_strips = level_strip_pairs(0.02, 5, 0.0, 0) + [
        PairObservation(2, p.b, p.phi_rad, p.phi_std_rad, p.bz, p.bz_std, p.omega_rad,
                        p.kappa_rad) for p in level_strip_pairs(0.02, 4, 0.0, 1)]
    fit = fit_kappa1_bz(two_strips)
    assert fit.kappa1 == pytest.approx(0.02, rel=2e-3) and fit.dof == 9 - 1 - 2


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
    assert fit.kappa1 == pytest.approx(0.02, rel=0.05)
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
