"""
The self-calibrating adjustment against strips of known truth.

Exact geometry (vertical and tilted), noisy points with and without the priors that break the
critical configuration, and the track selection and which strips of a long flight are adjusted.
"""

import numpy as np
import pytest
from conftest import TOL

from radist_ros.core import window
from radist_ros.core.adjustment import (
    MODELS,
    _Problem,
    adjust_window,
    compare_models,
)
from radist_ros.core.chaining import scale_transfer
from radist_ros.core.conventions import (
    camera_matrix,
    distort_points,
    rotation_from_phi_omega_kappa,
)
from radist_ros.core.lens_models import Division, Hyperbolic, Kappa
from radist_ros.core.params import make_params
from radist_ros.core.records import Camera, PairData
from radist_ros.core.refinement import orient_pair
from radist_ros.core.window import adjustment_pairs, estimate_window, refine_window

FOCAL_PX = 1000.0
KAPPA1 = 0.03  # about 15 px at the corner of a 1280x960 image at f = 1000 px


def strip_pairs(pitch_rad=0.0, noise_px=0.0, cameras=6, base=0.35, seed=0, lens=None,
                pitch_wander_rad=0.0):
    """
    Orient the pairs of a straight, level strip seen through a kappa1 lens.

    Oriented pairs of a straight, level strip at height 1 over gently rough ground, seen
    through a kappa1 lens (paper convention), or ``lens`` (a
    :mod:`~radist_ros.core.lens_models` model); every camera pitched by ``pitch_rad``, plus a
    random pitch of ``pitch_wander_rad`` (1 sigma) of its own (a fixed wing's attitude).
    """
    rng = np.random.default_rng(seed)
    n = 6000
    ground = np.column_stack([rng.uniform(-0.8, base * (cameras - 1) + 0.8, n),
                              rng.uniform(-0.7, 0.7, n), rng.uniform(-1.05, -0.95, n)])
    pitches = pitch_rad + pitch_wander_rad * rng.standard_normal(cameras)
    frames = []
    for j in range(cameras):
        rotation = rotation_from_phi_omega_kappa(pitches[j], 0.0, 0.0)
        local = (ground - [j * base, 0.0, 0.0]) @ rotation  # R^T (X - C)
        ideal = local[:, :2] / -local[:, 2:3]
        seen = (np.abs(ideal[:, 0]) < 0.58) & (np.abs(ideal[:, 1]) < 0.44)
        distorted = lens.distort(ideal[seen]) if lens else distort_points(ideal[seen], KAPPA1)
        distorted += rng.normal(0.0, noise_px / FOCAL_PX, distorted.shape)
        frames.append(dict(zip(np.flatnonzero(seen), distorted)))
    pairs = []
    for k in range(cameras - 1):
        ids = np.array(sorted(set(frames[k]) & set(frames[k + 1])))
        pair = PairData(1, k, k + 1, np.array([frames[k][i] for i in ids]),
                        np.array([frames[k + 1][i] for i in ids]), ids, ids, None,
                        index_in_strip=k + 1)
        orient_pair(pair, 0.0, FOCAL_PX, 1.0)
        if pairs:
            pair.scale = pairs[-1].scale * scale_transfer(pairs[-1], pair)
        pairs.append(pair)
    return pairs


@pytest.mark.parametrize('pitch_deg', [0.0, 12.0])
def test_an_exact_strip_gives_kappa1_vertical_or_tilted(pitch_deg):
    """No vertical-pair approximation: a strip pitched 12 deg is as exact as a vertical one."""
    pairs = strip_pairs(np.radians(pitch_deg))
    result = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01)
    assert result.converged and result.cameras == 6 and result.tracks > 1000
    assert result.kappa1 == pytest.approx(KAPPA1, rel=TOL['adjustment_exact_rel'])
    assert result.rms_px < 0.01
    assert result.phi_prior_rms < 1.0 and result.height_prior_rms < 1.0


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_noisy_points_give_kappa1_within_its_sigma(seed):
    """
    Straight nadir strip, 0.3 px of noise: kappa1 within 2 sigma and the noise measured.

    Residuals left in the corrected frame would shrink with kappa1 and pull it low (about -20 %,
    2.4 sigma, on these strips).
    """
    pairs = strip_pairs(noise_px=0.3, seed=seed)
    result = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01)
    assert abs(result.kappa1 - KAPPA1) < TOL['sigma_cover'] * result.kappa1_std
    assert result.sigma_px == pytest.approx(0.3, rel=TOL['noise_std_rel'])


def test_tracks_merged_through_false_matches_are_trimmed_and_kappa1_holds():
    """
    One match in fifty of every pair is linked to the wrong keypoint of its right image.

    Tracks are then merged across ground points (their rays meet nowhere: errors of hundreds to
    thousands of px at the start, as on real strips). kappa1 stays within 2 sigma, and the
    solve keeps the observations of the untouched tracks.
    """
    pairs = strip_pairs(noise_px=0.3, seed=4)
    rng = np.random.default_rng(4)
    for pair in pairs:
        chosen = rng.choice(len(pair.right), len(pair.right) // 50, replace=False)
        pair.idx_right[chosen] = pair.idx_right[rng.permutation(chosen)]
    result = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01)
    assert result.converged and abs(result.kappa1 - KAPPA1) < TOL['sigma_cover'] * \
        result.kappa1_std
    assert np.mean(result.weight == 0) < 0.1


def test_the_priors_carry_part_of_kappa1_on_a_nadir_strip():
    """
    The same strip with the straight and level flight priors loosened a hundredfold.

    Kappa1's sigma grows by half at least (parallel nadir images are a weak configuration for
    self-calibration; the three-fold tie points and the relief still hold kappa1 here).
    """
    pairs = strip_pairs(noise_px=0.3, seed=1)
    tight = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01)
    loose = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(20.0), False, 1.0)
    assert loose.kappa1_std > 1.5 * tight.kappa1_std
    assert abs(loose.kappa1 - KAPPA1) < 3.0 * loose.kappa1_std


def _first_cameras(problem):
    """Return each track's first keyframe and its length."""
    first = np.full(problem.n_tracks, problem.n_cameras)
    np.minimum.at(first, problem.track, problem.cams)
    return first, np.bincount(problem.track)


def test_track_selection_gives_every_keyframe_its_share_longest_first():
    """
    Capped below the three-fold points, every keyframe a track can start at keeps an equal share.

    The longest tracks of each keyframe first. Taking the window's longest tracks first kept
    the first keyframes' alone (tracks are numbered along the strip) and left the last ones
    almost no observation.
    """
    pairs = strip_pairs()
    full = _Problem(pairs, FOCAL_PX, 1e-3, False, 0.01, 'kappa1', max_tracks=10**6)
    cap = 1000
    capped = _Problem(pairs, FOCAL_PX, 1e-3, False, 0.01, 'kappa1', max_tracks=cap)
    full_first, full_length = _first_cameras(full)
    assert np.sum(full_length > 2) > cap
    first, length = _first_cameras(capped)
    starts = np.bincount(first, minlength=capped.n_cameras)[:-1]  # the last starts none
    assert capped.n_tracks == cap and starts.max() - starts.min() <= 1
    for camera in range(capped.n_cameras - 1):
        shortest_kept = length[first == camera].min()
        assert np.sort(full_length[full_first == camera])[::-1][starts[camera] - 1] == \
            shortest_kept
    assert capped.track.max() == capped.n_tracks - 1 and len(capped.obs) == len(capped.cams)
    assert np.all(np.diff(capped.track) >= 0)  # still sorted: the Jacobian's pairs rely on it


def test_too_few_tie_points_give_no_result():
    pairs = strip_pairs(cameras=2)
    pairs[0].left, pairs[0].right = pairs[0].left[:20], pairs[0].right[:20]
    pairs[0].idx_left, pairs[0].idx_right = pairs[0].idx_left[:20], pairs[0].idx_right[:20]
    assert adjust_window(pairs, FOCAL_PX, 0.0, 1e-3, False, 0.01) is None


def test_a_long_flight_is_adjusted_over_its_longest_strips():
    """
    Whole strips, the longest first, within the keyframe budget.

    A strip longer than the budget gives its newest pairs.
    """
    pairs = [PairData(strip, k, k + 1, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1),
                      np.zeros(1), None)
             for strip, count in ((1, 3), (2, 10), (3, 30), (4, 5)) for k in range(count)]
    chosen = adjustment_pairs(pairs, max_keyframes=40)
    assert [p.strip_id for p in chosen] == [3] * 30 + [4] * 5  # 31 + 6 keyframes, then 4 > 40
    long = [p for p in pairs if p.strip_id == 3]
    assert adjustment_pairs(long, max_keyframes=20) == long[-19:]


@pytest.mark.parametrize('model,focal_sigma_rel',
                         [('kappa1', 0.0), ('kappa1+kappa2', 0.02), ('division', 0.0)])
def test_the_closed_form_jacobian_is_the_central_difference(model, focal_sigma_rel):
    """
    The closed-form Jacobian agrees with scipy's central differences.

    On a 10-camera strip, away from the solution (every unknown perturbed by 0.03 rad or model
    units: far enough that the rotations' right Jacobians differ from I - [v]x / 2), with
    unequal and zero (trimmed) weights and the pose-phi prior on, for one- and
    two-coefficient models and with the focal free.
    """
    from scipy.optimize._numdiff import approx_derivative

    pairs = strip_pairs(noise_px=0.3, cameras=10)
    for pair, angle in zip(pairs, np.linspace(-0.01, 0.01, len(pairs))):
        pair.pose_angles = (angle, 0.0, 0.0)
    problem = _Problem(pairs, FOCAL_PX, 1e-3, True, 1e-3, model, 1500, focal_sigma_rel)
    rng = np.random.default_rng(1)
    x = problem.initial(KAPPA1) + 3e-2 * rng.standard_normal(problem.n_params)
    problem.weight = rng.uniform(0.5, 2.0, len(problem.obs))
    problem.weight[::7] = 0.0
    central = approx_derivative(problem.residuals, x, method='3-point')
    closed = problem.jacobian(x)
    assert np.abs(closed - central).max() <= TOL['closed_jacobian_rel'] * np.abs(central).max()


CORNER_NORM = float(np.hypot(0.58, 0.44))  # the strip's image corner


def _profile_px(fit):
    """Return the fitted correction ``r_ideal - r_dist`` (px) from the centre to the corner."""
    r = np.linspace(0.0, CORNER_NORM, 50)
    return (MODELS[fit.model][0](*fit.coefficients).scale(r**2)[0] - 1.0) * r * FOCAL_PX


@pytest.mark.slow
@pytest.mark.parametrize('lens,chosen', [
    (Kappa(KAPPA1), {'kappa1'}),  # the extra terms do not pay their ln N
    (Kappa(0.06, -0.06), {'kappa1+kappa2', 'hyperbolic', 'division'}),  # moustache
    # the other truths: the two-term models stay 0.02-0.04 px apart over such a lens, so any
    # of them may win (docs/benchmarks.md, models), but not the one-term model
    (Hyperbolic(0.06, -0.06), {'kappa1+kappa2', 'hyperbolic', 'division'}),
    (Division(-0.06, 0.06), {'kappa1+kappa2', 'hyperbolic', 'division'}),
])
def test_the_model_comparison_frees_a_second_term_only_when_the_lens_needs_it(lens, chosen):
    """
    The matching model wins, and its profile is within 2 of its sigmas of the truth.

    2 sigma, not a fixed 0.3 px: on these 8-camera strips with 0.3 px of noise the corner's
    sigma is 0.7 px (kappa1: 11.13 +- 0.68 px against 11.58; moustache: 10.63 +- 0.70
    against 10.88), so a 0.3 px bound would test the draw, not the estimator.
    """
    pairs = strip_pairs(noise_px=0.3, cameras=8, lens=lens)
    fits, best = compare_models(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01,
                                CORNER_NORM)
    assert [f.model for f in fits] == ['kappa1', 'kappa1+kappa2', 'hyperbolic', 'division']
    assert best in chosen
    by_name = {f.model: f for f in fits}
    r = np.linspace(0.0, CORNER_NORM, 50)
    truth = (lens.scale(r**2)[0] - 1.0) * r * FOCAL_PX
    base = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01)
    own = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01, model=best,
                        weight=base.weight, start=base)
    corner_sigma_px = own.corner_px(CORNER_NORM, FOCAL_PX)[1]
    assert np.max(np.abs(_profile_px(by_name[best]) - truth)) < TOL['sigma_cover'] * \
        corner_sigma_px
    assert by_name['kappa1+kappa2'].chi2 <= by_name['kappa1'].chi2 + 1e-6  # nested: no worse
    if best != 'kappa1':
        assert by_name['kappa1'].bic - by_name[best].bic > 100  # the one-term model fails


def _refine(pairs):
    """Return the replay's refinement of ``pairs`` with the default parameters."""
    camera = Camera(1161, 881, camera_matrix(FOCAL_PX, FOCAL_PX, 580.0, 440.0))
    params = make_params()
    linear = estimate_window(pairs, camera, params, 0)
    return refine_window(pairs, camera, params, linear.estimate, linear.attitude)


@pytest.mark.slow
def test_a_contradicted_straight_flight_prior_is_widened_to_what_the_images_show(monkeypatch):
    """
    A fixed wing whose pitch wanders 3 deg from photo to photo (0.3 px of noise).

    The straight-flight prior (0.2 deg) is contradicted: its sigma is rescaled by its RMS, the
    corner comes out within 2 sigma of the truth and the reason says what was widened. Kept at
    0.2 deg, the prior pulls the corner off by more than that. Every re-solve (the widened
    priors, the phi test) is on the first solve's observations and sigmas.
    """
    pairs = strip_pairs(np.radians(8.0), noise_px=0.3, cameras=8, seed=4,
                        pitch_wander_rad=np.radians(3.0))
    solves = []

    def recorded(*args, **kwargs):
        solves.append((kwargs['weight'], adjust_window(*args, **kwargs)))
        return solves[-1][1]

    monkeypatch.setattr(window, 'adjust_window', recorded)
    refined = _refine(pairs)
    assert solves[0][0] is None and len(solves) >= 3  # robust first, widened, phi test
    assert all(weight is solves[0][1].weight for weight, _ in solves[1:])
    truth = KAPPA1 * CORNER_NORM**3 * FOCAL_PX
    assert refined.trusted and refined.reason.startswith('phi reference widened')
    assert refined.phi_sigma_deg > 1.0
    assert abs(refined.corner_distortion_px - truth) < TOL['sigma_cover'] * \
        refined.corner_distortion_std_px
    stated = adjust_window(pairs, FOCAL_PX, KAPPA1, np.radians(0.2), False, 0.01)
    assert stated.phi_prior_rms > 3.0
    assert abs(stated.corner_px(CORNER_NORM, FOCAL_PX)[0] - truth) > \
        TOL['sigma_cover'] * refined.corner_distortion_std_px


@pytest.mark.slow
@pytest.mark.parametrize('lens,model', [(Kappa(KAPPA1), 'kappa1'),
                                        (Kappa(0.06, -0.06), 'kappa1+kappa2')])
def test_the_refinement_frees_kappa2_only_when_the_lens_needs_it(lens, model):
    """``refine_model: auto``: kappa1, or kappa1+kappa2 by BIC; the corner from that model."""
    refined = _refine(strip_pairs(noise_px=0.3, cameras=8, lens=lens))
    truth = (lens.scale(np.array(CORNER_NORM**2))[0] - 1.0) * CORNER_NORM * FOCAL_PX
    assert refined.model == model and refined.method.startswith(f'refined/{model}/')
    assert len(refined.coefficients) == MODELS[model][1]
    assert abs(refined.corner_distortion_px - truth) < TOL['sigma_cover'] * \
        refined.corner_distortion_std_px
