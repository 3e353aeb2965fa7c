"""
The self-calibrating adjustment against strips of known truth.

Exact geometry (vertical and tilted), noisy points with and without the priors that break the
critical configuration, and the track selection and which strips of a long flight are adjusted.
"""

from dataclasses import replace

import numpy as np
import pytest
from conftest import TOL

from radist_ros.core import adjustment, window
from radist_ros.core.adjustment import (
    LEVEL_FLIGHT_FLOOR_REL,
    MODELS,
    ModelFit,
    _BlockJacobian,
    _gram,
    _Problem,
    _similarity,
    _transposed_times,
    adjust_window,
    coefficients_for_focal,
    compare_models,
    tied_models,
)
from radist_ros.core.chaining import scale_transfer
from radist_ros.core.conventions import (
    camera_matrix,
    distort_points,
    phi_omega_kappa_from_rotation,
    rotation_from_phi_omega_kappa,
)
from radist_ros.core.lens_models import Division, Hyperbolic, Kappa
from radist_ros.core.params import make_params
from radist_ros.core.records import Camera, PairData, SideMatch
from radist_ros.core.refinement import orient_pair
from radist_ros.core.window import adjustment_pairs, estimate_window, refine_window

FOCAL_PX = 1000.0
KAPPA1 = 0.03  # about 15 px at the corner of a 1280x960 image at f = 1000 px


def strip_pairs(pitch_rad=0.0, noise_px=0.0, cameras=6, base=0.35, seed=0, lens=None,
                pitch_wander_rad=0.0, assumed_focal_px=FOCAL_PX, height_wander=0.0):
    """
    Orient the pairs of a straight, level strip seen through a kappa1 lens.

    Oriented pairs of a straight, level strip at height 1 over gently rough ground, seen
    through a kappa1 lens (paper convention), or ``lens`` (a
    :mod:`~radist_ros.core.lens_models` model); every camera pitched by ``pitch_rad``, plus a
    random pitch of ``pitch_wander_rad`` (1 sigma) of its own (a fixed wing's attitude), and
    raised by a random ``height_wander`` (1 sigma, of the height) of its own. The keypoints
    are normalized with ``assumed_focal_px`` (the truth is :data:`FOCAL_PX`).
    """
    rng = np.random.default_rng(seed)
    n = 6000
    ground = np.column_stack([rng.uniform(-0.8, base * (cameras - 1) + 0.8, n),
                              rng.uniform(-0.7, 0.7, n), rng.uniform(-1.05, -0.95, n)])
    pitches = pitch_rad + pitch_wander_rad * rng.standard_normal(cameras)
    heights = height_wander * rng.standard_normal(cameras) if height_wander else \
        np.zeros(cameras)
    frames = []
    for j in range(cameras):
        rotation = rotation_from_phi_omega_kappa(pitches[j], 0.0, 0.0)
        local = (ground - [j * base, 0.0, heights[j]]) @ rotation  # R^T (X - C)
        ideal = local[:, :2] / -local[:, 2:3]
        seen = (np.abs(ideal[:, 0]) < 0.58) & (np.abs(ideal[:, 1]) < 0.44)
        distorted = lens.distort(ideal[seen]) if lens else distort_points(ideal[seen], KAPPA1)
        distorted += rng.normal(0.0, noise_px / FOCAL_PX, distorted.shape)
        frames.append(dict(zip(np.flatnonzero(seen), distorted * FOCAL_PX / assumed_focal_px)))
    pairs = []
    for k in range(cameras - 1):
        ids = np.array(sorted(set(frames[k]) & set(frames[k + 1])))
        pair = PairData(1, k, k + 1, np.array([frames[k][i] for i in ids]),
                        np.array([frames[k + 1][i] for i in ids]), ids, ids, None,
                        index_in_strip=k + 1)
        orient_pair(pair, 0.0, assumed_focal_px, 1.0)
        if pairs:
            pair.scale = pairs[-1].scale * scale_transfer(pairs[-1], pair)
        pairs.append(pair)
    return pairs


def block_pairs(strips=3, cameras=5, base=0.35, spacing=0.5, assumed_focal_px=FOCAL_PX,
                kappa1=KAPPA1, noise_px=0.0, tilt_rad=0.0, seed=0):
    """
    Orient the pairs of a lawnmower block, with its side matches, through a kappa1 lens.

    Parallel level strips at height 1, ``spacing`` apart (43 % side overlap at 0.5), flown
    back and forth (every other strip turned 180 deg about the vertical, as a lawnmower
    flies it) over ground with 0.3 of relief (trees on a beach at 40 m). Every keyframe of
    a later strip is matched with the two nearest of the strip before it (ground point ids
    are the keypoints). The points are normalized with ``assumed_focal_px`` (the truth is
    :data:`FOCAL_PX`), as a wrong focal from EXIF would give them.
    """
    rng = np.random.default_rng(seed)
    n = 12000
    length = base * (cameras - 1)
    ground = np.column_stack([rng.uniform(-0.8, length + 0.8, n),
                              rng.uniform(-0.7, spacing * (strips - 1) + 0.7, n),
                              rng.uniform(-1.15, -0.85, n)])
    turned = np.diag([-1.0, -1.0, 1.0])
    seen_by, stamps, positions, tilts = [], [], [], []
    for s in range(strips):
        xs = np.arange(cameras) * base
        for k in range(cameras):
            tilts.append(rotation_from_phi_omega_kappa(*(tilt_rad * rng.standard_normal(2)),
                                                       0.0))
            rotation = (turned if s % 2 else np.eye(3)) @ tilts[-1]
            centre = np.array([xs[::-1][k] if s % 2 else xs[k], s * spacing, 0.0])
            local = (ground - centre) @ rotation  # R^T (X - C)
            ideal = local[:, :2] / -local[:, 2:3]
            seen = (np.abs(ideal[:, 0]) < 0.58) & (np.abs(ideal[:, 1]) < 0.44)
            px = distort_points(ideal[seen], kappa1) * FOCAL_PX
            px += rng.normal(0.0, noise_px, px.shape)
            seen_by.append(dict(zip(np.flatnonzero(seen), px / assumed_focal_px)))
            stamps.append(100 * s + k)
            positions.append(centre)

    def shared(a, b):
        ids = np.array(sorted(set(seen_by[a]) & set(seen_by[b])))
        return ids, np.array([seen_by[a][i] for i in ids]), np.array([seen_by[b][i] for i in ids])

    pairs = []
    for s in range(strips):
        for k in range(cameras - 1):
            a, b = s * cameras + k, s * cameras + k + 1
            ids, left, right = shared(a, b)
            pair = PairData(s + 1, stamps[a], stamps[b], left, right, ids, ids,
                            phi_omega_kappa_from_rotation(tilts[a].T @ tilts[b]),
                            index_in_strip=k + 1)
            orient_pair(pair, 0.0, assumed_focal_px, 1.0)
            if k:
                pair.scale = pairs[-1].scale * scale_transfer(pairs[-1], pair)
            side = []
            for own in ([a, b] if k == 0 else [b]) if s else []:
                before = range((s - 1) * cameras, s * cameras)
                for other in sorted(before, key=lambda o: np.linalg.norm(
                        positions[o] - positions[own]))[:2]:
                    ids, mine, theirs = shared(own, other)
                    side.append(SideMatch(stamps[own], stamps[other], ids, ids, mine, theirs))
            pair.side = tuple(side)
            pairs.append(pair)
    return pairs


@pytest.mark.parametrize('model', sorted(MODELS))
def test_coefficients_for_another_focal_keep_the_profile_in_pixels(model):
    """A block's coefficients at its adjusted focal, given at CameraInfo's: the same pixels."""
    cls, n = MODELS[model]
    coefficients = (0.03, -0.01)[:n]
    radius_px = np.linspace(1.0, 800.0, 50)
    adjusted_px, camera_px = 1103.0, 936.0
    given = coefficients_for_focal(coefficients, adjusted_px, camera_px)
    before = cls(*coefficients).scale((radius_px / adjusted_px)**2)[0] * radius_px
    after = cls(*given).scale((radius_px / camera_px)**2)[0] * radius_px
    assert np.allclose(after, before, rtol=0.0, atol=1e-9)


def test_a_similarity_is_recovered_through_outliers():
    """Umeyama's closed form with trimming: scale, rotation and shift of 200 points, 10 % off."""
    rng = np.random.default_rng(2)
    src = rng.normal(size=(200, 3))
    rot = rotation_from_phi_omega_kappa(0.3, -0.2, 2.5)
    dst = 1.7 * src @ rot.T + [1.0, -2.0, 0.5]
    dst[:20] += rng.normal(0.0, 3.0, (20, 3))
    scale, found, shift, inlier = _similarity(src, dst)
    assert scale == pytest.approx(1.7, rel=1e-9) and np.allclose(found, rot, atol=1e-9)
    assert np.allclose(shift, [1.0, -2.0, 0.5], atol=1e-9) and inlier[20:].all()
    assert inlier[:20].sum() <= 2  # the odd outlier that landed near its place may stay


def test_side_matches_join_parallel_strips_into_one_block():
    """
    Three strips flown back and forth, tied by side matches, are one frame and one gauge.

    The chained poses of the later strips (a distortion-free lens: exact ones), brought into
    the first strip's frame by the points they share, lie where the truth puts them (scale:
    the first pair's base); only the first strip keeps a fixed camera and the scale gauge.
    """
    pairs = block_pairs(kappa1=0.0)
    problem = _Problem(pairs, FOCAL_PX, 1e-3, False, 0.01, 'kappa1', 1500)
    assert problem.root == [0, 0, 0] and problem.joined_strips == 3
    assert np.sum(problem.camera_column < 0) == 1
    assert list(problem.prior_group).count('gauge') == 1
    truth = np.array([[x, s * 0.5, 0.0] for s in range(3)
                      for x in (np.arange(5) * 0.35)[::(-1 if s % 2 else 1)]])
    scale = problem.C0[1, 0] / 0.35
    assert np.abs(problem.C0 / scale - truth).max() < 1e-6
    assert np.allclose(problem.R0[5:10], np.diag([-1.0, -1.0, 1.0]), atol=1e-6)
    chain_of = np.repeat([0, 1, 2], 5)
    across = [len(set(chain_of[problem.cams[problem.track == t]])) > 1
              for t in range(problem.n_tracks)]
    assert np.mean(across) > 0.1  # tracks cross the strips


@pytest.mark.slow
def test_a_block_gives_the_focal_and_the_corner_that_its_strips_alone_cannot():
    """
    The block adjusts its focal: given 10 % short, it finds the truth, and the corner.

    Exact points of three strips over relief, every photo tilted by its own 1.5 deg (1 sigma,
    the pose topic publishing it), normalized with a focal 10 % short. The block (side
    matches) adjusts the focal and gives it and the corner; the same strips without their
    side matches keep the given focal, and their corner is off. (Exactly nadir photos leave
    the focal free, a stretch of the scene along the vertical; the corner in pixels then
    holds whatever the focal.)
    """
    focal = 0.9 * FOCAL_PX
    radius = CORNER_NORM * FOCAL_PX / focal  # the image corner in the assumed focal
    corner_px = KAPPA1 * CORNER_NORM**3 * FOCAL_PX  # paper model: (1 + k r^2) r - r

    def adjusted(side: bool):
        pairs = block_pairs(assumed_focal_px=focal, tilt_rad=np.radians(1.5))
        for pair in pairs:
            pair.side = pair.side if side else ()
        return adjust_window(pairs, focal, 0.0, np.radians(0.1), True, 0.01,
                             model='kappa1+kappa2')

    block = adjusted(side=True)
    assert block.converged and block.joined_strips == 3
    assert block.focal_px == pytest.approx(FOCAL_PX, rel=TOL['adjustment_exact_rel'])
    assert block.corner_px(radius, focal)[0] == pytest.approx(
        corner_px, rel=TOL['adjustment_exact_rel'])
    alone = adjusted(side=False)
    assert alone.joined_strips == 0 and alone.focal_px == focal
    assert abs(alone.corner_px(radius, focal)[0] - corner_px) > 0.05 * corner_px


@pytest.mark.parametrize('pitch_deg', [0.0, 12.0])
def test_an_exact_strip_gives_kappa1_vertical_or_tilted(pitch_deg):
    """No vertical-pair approximation: a strip pitched 12 deg is as exact as a vertical one."""
    pairs = strip_pairs(np.radians(pitch_deg))
    result = adjust_window(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01)
    assert result.converged and result.cameras == 6 and result.tracks > 1000
    assert result.kappa1 == pytest.approx(KAPPA1, rel=TOL['adjustment_exact_rel'])
    assert result.rms_px < 0.01
    assert result.phi_prior_rms < 1.0 and result.height_prior_rms < 1.0


def test_a_fixed_focal_that_is_wrong_moves_the_corner_within_its_considered_sigma():
    """
    A fixed wing's strip, exact points normalized with a focal 2 % long.

    Pitched 12 deg, and 3 deg of its own per photo.

    One strip hardly determines its focal, so the adjustment keeps it fixed and considers its
    sigma: the corner is off by far more than the data's sigma, within the considered one;
    and the focal sensitivity predicts the corner at the true focal. (With one pitch for
    every photo a wrong focal costs nothing: the scene stretches in depth instead.)
    """
    corner_px = KAPPA1 * CORNER_NORM**3 * FOCAL_PX  # r_ideal - r_dist, the truth

    def corner(focal, sigma_rel=0.0, moved=0.0):
        pairs = strip_pairs(np.radians(12.0), pitch_wander_rad=np.radians(3.0),
                            assumed_focal_px=focal)
        result = adjust_window(pairs, focal, 0.0, np.radians(5.0), False, 0.01)
        if moved:  # the linearized solution at focal * exp(moved), in its own normalization
            coefficients = np.add(result.coefficients, moved * result.focal_sensitivity)
            result = replace(result, coefficients=tuple(coefficients),
                             focal_px=focal * np.exp(moved))
        return result.corner_px(CORNER_NORM * FOCAL_PX / focal, focal, sigma_rel)

    wrong, data_std = corner(1.02 * FOCAL_PX)
    error = abs(wrong - corner_px)
    assert error > 5 * data_std
    assert error < TOL['sigma_cover'] * corner(1.02 * FOCAL_PX, 0.02)[1]
    predicted = corner(1.02 * FOCAL_PX, moved=np.log(1.0 / 1.02))[0]
    assert abs(predicted - corner_px) < 0.1 * error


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


@pytest.mark.parametrize('focal_sigma_rel', [0.0, 0.05])
def test_the_block_jacobian_is_the_dense_one(monkeypatch, focal_sigma_rel):
    """
    Assembled in blocks (a flight's), the Jacobian gives the dense one's products and rows.

    The threshold lowered so that a 10-camera strip is assembled in blocks; with the focal
    free its column and prior row are in it. ``J^T J``, ``J^T v``, both with the rows
    scaled, and the priors' rows.
    """
    pairs = strip_pairs(noise_px=0.3, cameras=10)
    problem = _Problem(pairs, FOCAL_PX, 1e-3, False, 1e-3, 'kappa1+kappa2', 1500,
                       focal_sigma_rel)
    rng = np.random.default_rng(2)
    x = problem.initial(KAPPA1) + 3e-2 * rng.standard_normal(problem.n_params)
    dense, f_dense = problem.linearize(x)
    monkeypatch.setattr(adjustment, 'BLOCK_ENTRIES', 0)
    blocks, f_blocks = problem.linearize(x, in_blocks=True)
    assert isinstance(blocks, _BlockJacobian) and np.array_equal(f_blocks, f_dense)
    v, scale = rng.standard_normal(len(f_dense)), rng.uniform(0.5, 2.0, len(f_dense))
    assert np.allclose(_gram(blocks), dense.T @ dense, rtol=1e-12, atol=1e-9)
    assert np.allclose(_transposed_times(blocks, v), dense.T @ v, rtol=1e-12, atol=1e-9)
    scaled = blocks.rows_scaled(scale)
    assert np.allclose(_gram(scaled), (dense * scale[:, None]).T @ (dense * scale[:, None]),
                       rtol=1e-12, atol=1e-9)
    n_rep = 2 * len(problem.obs)
    priors = np.arange(len(f_dense) - n_rep)
    assert np.array_equal(blocks.prior_rows(priors), dense[n_rep:])


CORNER_NORM = float(np.hypot(0.58, 0.44))  # the strip's image corner
PROFILE_PX = 0.3  # the refinement issue's bound on a chosen profile's error over the image


def _profile_px(fit):
    """Return the fitted correction ``r_ideal - r_dist`` (px) from the centre to the corner."""
    r = np.linspace(0.0, CORNER_NORM, 50)
    return (MODELS[fit.model][0](*fit.coefficients).scale(r**2)[0] - 1.0) * r * FOCAL_PX


def test_models_within_two_of_the_smallest_bic_are_tied_the_chosen_first():
    fits = [ModelFit(name, (0.0,), 0.1, bic, bic, 1.0) for name, bic in
            (('kappa1', 900.0), ('kappa1+kappa2', 10.5), ('hyperbolic', 9.0), ('division', 11.1))]
    assert tied_models(fits) == ['hyperbolic', 'kappa1+kappa2']
    assert tied_models(fits[:1]) == ['kappa1']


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
    The matching model wins, and its profile is within 0.3 px of the truth over the image.

    On these 8-camera strips with 0.3 px of noise the chosen profile's sigma at the corner is
    0.07 px with the level flight as the richest model's images show it (0.7 px at the stated
    1 %, and the profiles 0.26-0.36 px off).
    """
    pairs = strip_pairs(noise_px=0.3, cameras=8, lens=lens)
    fits, best = compare_models(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01,
                                CORNER_NORM)
    assert [f.model for f in fits] == ['kappa1', 'kappa1+kappa2', 'hyperbolic', 'division']
    assert best in chosen
    by_name = {f.model: f for f in fits}
    r = np.linspace(0.0, CORNER_NORM, 50)
    truth = (lens.scale(r**2)[0] - 1.0) * r * FOCAL_PX
    assert np.max(np.abs(_profile_px(by_name[best]) - truth)) < PROFILE_PX
    assert by_name['kappa1+kappa2'].chi2 <= by_name['kappa1'].chi2 + 1e-6  # nested: no worse
    if best != 'kappa1':
        assert by_name['kappa1'].bic - by_name[best].bic > 100  # the one-term model fails


def test_the_comparison_takes_the_level_flight_from_the_richest_model():
    """
    A moustache lens, 0.05 px of noise: the two-term profiles within 0.1 px of the truth.

    The paper model cannot follow this lens, and its camera heights bend to make up for it:
    taken from them, the level flight's sigma grew from the stated 1 % to 4 % of the height,
    and the two-term profiles, freed to trade kappa1 for height, came out 0.39-0.42 px off at
    a sigma of 0.28 px. The two-term model's heights show the flight level (0.01 %): 0.01-0.07
    px off.
    """
    lens = Kappa(0.06, -0.06)
    pairs = strip_pairs(noise_px=0.05, cameras=8, lens=lens)
    fits, best = compare_models(pairs, FOCAL_PX, 0.0, np.radians(0.2), False, 0.01,
                                CORNER_NORM)
    assert best != 'kappa1'
    r = np.linspace(0.0, CORNER_NORM, 50)
    truth = (lens.scale(r**2)[0] - 1.0) * r * FOCAL_PX
    for fit in fits[1:]:
        assert np.max(np.abs(_profile_px(fit) - truth)) < 0.1, fit.model


def _refine(pairs):
    """Return the replay's refinement of ``pairs`` with the default parameters."""
    camera = Camera(1161, 881, camera_matrix(FOCAL_PX, FOCAL_PX, 580.0, 440.0))
    params = make_params()
    linear = estimate_window(pairs, camera, params, 0)
    return refine_window(pairs, camera, params, linear.estimate, linear.attitude)


@pytest.mark.parametrize('wander', [0.0, 0.03])
def test_the_level_flight_sigma_is_what_the_images_show(wander):
    """
    A level strip, and one whose camera heights wander 3 % of the height (0.3 px of noise).

    The stated 1 % is re-estimated from the images (Helmert's variance component): on the
    level strip it shrinks (to the floor, 0.01 %) and the corner's sigma with it, to a third
    or less of the stated prior's; on the wandering strip it grows to the wander (within a
    factor of two: eight heights estimate it). The truth within 2 sigma either way.
    """
    pairs = strip_pairs(np.radians(5.0), noise_px=0.3, cameras=8, seed=2, height_wander=wander)
    refined = _refine(pairs)
    truth = KAPPA1 * CORNER_NORM**3 * FOCAL_PX
    assert abs(refined.corner_distortion_px - truth) < TOL['sigma_cover'] * \
        refined.corner_distortion_std_px
    assert refined.reason.startswith('priors hold') and 'level flight as the images show' in \
        refined.reason
    stated = adjust_window(pairs, FOCAL_PX, KAPPA1, np.radians(0.2), False, 0.01)
    stated_sigma_px = stated.corner_px(CORNER_NORM, FOCAL_PX)[1]
    if wander:
        assert wander / 2 < refined.height_sigma_rel < 2 * wander
        assert refined.corner_distortion_std_px > stated_sigma_px
    else:
        assert refined.height_sigma_rel == LEVEL_FLIGHT_FLOOR_REL
        assert refined.corner_distortion_std_px < stated_sigma_px / 3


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
    # the focal is exact here: the sigma from the data alone, without the focal's part
    data_std = np.sqrt(refined.corner_distortion_std_px**2 - refined.corner_focal_std_px**2)
    assert abs(refined.corner_distortion_px - truth) < TOL['sigma_cover'] * data_std
    stated = adjust_window(pairs, FOCAL_PX, KAPPA1, np.radians(0.2), False, 0.01)
    assert stated.phi_prior_rms > 3.0
    assert abs(stated.corner_px(CORNER_NORM, FOCAL_PX)[0] - truth) > \
        TOL['sigma_cover'] * data_std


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


def test_the_normal_form_keeps_the_cost_the_gradient_and_the_gauss_newton_matrix():
    """
    The normal form's n + 1 rows hold the problem's cost, gradient, J^T J and column norms.

    Away from the solution (as the Jacobian test above), with unequal and zero weights.
    """
    from radist_ros.core.adjustment import _NormalForm

    problem = _Problem(strip_pairs(noise_px=0.3, cameras=8), FOCAL_PX, 1e-3, False, 1e-3,
                       'kappa1+kappa2', 1500)
    rng = np.random.default_rng(2)
    x = problem.initial(KAPPA1) + 1e-2 * rng.standard_normal(problem.n_params)
    problem.weight = rng.uniform(0.5, 2.0, len(problem.obs))
    problem.weight[::5] = 0.0
    form = _NormalForm(problem)
    f, jac = problem.residuals(x), problem.jacobian(x)
    small, small_jac = form.residuals(x), form.jacobian(x)
    assert small.shape == (len(x) + 1,) and small_jac.shape == (len(x) + 1, len(x))
    assert small @ small == pytest.approx(f @ f, rel=1e-12)
    gradient = jac.T @ f
    assert np.abs(small_jac.T @ small - gradient).max() <= 1e-9 * np.abs(gradient).max()
    normal = jac.T @ jac
    assert np.abs(small_jac.T @ small_jac - normal).max() <= 1e-9 * np.abs(normal).max()


def test_levenberg_marquardt_on_the_normal_form_takes_the_full_problems_steps():
    """MINPACK from one start on the full problem and on its normal form: the same path."""
    from scipy.optimize import least_squares

    from radist_ros.core.adjustment import _NormalForm

    problem = _Problem(strip_pairs(noise_px=0.3, cameras=8), FOCAL_PX, 1e-3, False, 1e-3,
                       'kappa1', 1500)
    x0 = problem.initial(0.0)
    full = least_squares(problem.residuals, x0, jac=problem.jacobian, method='lm',
                         x_scale='jac', ftol=1e-10)
    form = _NormalForm(problem)
    small = least_squares(form.residuals, x0, jac=form.jacobian, method='lm', x_scale='jac',
                          ftol=1e-10)
    assert small.nfev == full.nfev and small.njev == full.njev
    assert small.cost == pytest.approx(full.cost, rel=1e-10)
    assert small.x[0] == pytest.approx(full.x[0], rel=1e-7)
    assert abs(full.x[0] - KAPPA1) < 0.01 * KAPPA1  # from zero to the lens: a real path


def _strip_with_gross_errors() -> _Problem:
    """Build a noisy strip's problem with 5 % of its matches 8 px off (inside the start's trim)."""
    pairs = strip_pairs(noise_px=0.3, cameras=8)
    rng = np.random.default_rng(1)
    for pair in pairs:
        bad = rng.random(len(pair.right)) < 0.05
        pair.right = pair.right.copy()
        pair.right[bad] += rng.normal(0.0, 8.0 / FOCAL_PX, (bad.sum(), 2))
    return _Problem(pairs, FOCAL_PX, 1e-3, False, 1e-3, 'kappa1', 1500)


def _full_robust_solve(problem, x0):
    """Solve robustly as scipy does on the full problem (the reference)."""
    from scipy.optimize import least_squares

    from radist_ros.core.adjustment import FTOL, ROBUST_EVALUATIONS

    return least_squares(problem.residuals, x0, jac=problem.jacobian, method='trf',
                         tr_solver='exact', loss='soft_l1', f_scale=1.0, x_scale='jac',
                         ftol=FTOL, max_nfev=ROBUST_EVALUATIONS)


def test_the_robust_normal_form_takes_the_full_problems_steps(monkeypatch):
    """
    The soft-L1 trust region (scipy's) on the full problem and on the shifted normal form.

    From kappa1 = 0 with gross errors in, where the loss's quadratic model predicts more
    decrease than the cost (the shift is needed): the same evaluations, the same stop by
    ``ftol`` before the evaluation limit, the same solution, the full Jacobian never formed.
    """
    from radist_ros.core.adjustment import ROBUST_EVALUATIONS, _robust_solve, _RobustNormalForm

    problem = _strip_with_gross_errors()
    x0 = problem.initial(0.0)
    full = _full_robust_solve(problem, x0)
    assert full.status == 2 and full.nfev < ROBUST_EVALUATIONS  # stopped by ftol
    form = _RobustNormalForm(problem, 1.0, 1e-5)
    form.residuals(x0)
    assert form.shift > 0.5 * np.sum(form._costs(problem.residuals(x0))[0])

    def no_full_jacobian(x):
        raise AssertionError('fell back to the full problem')

    monkeypatch.setattr(problem, 'jacobian', no_full_jacobian)
    small = _robust_solve(problem, x0, 1.0)
    assert small.nfev == full.nfev and small.njev == full.njev
    assert np.abs(small.x - full.x).max() <= 1e-7 * np.abs(full.x).max()
    assert abs(full.x[0] - KAPPA1) < 0.01 * KAPPA1  # from zero to the lens: a real path


def test_the_robust_solve_falls_back_to_the_full_problem_when_the_shift_falls_short(
        monkeypatch):
    """A step whose model the shifted cost cannot hold: scipy on the full problem, exactly."""
    from radist_ros.core import adjustment

    problem = _strip_with_gross_errors()
    x0 = problem.initial(0.0)
    full = _full_robust_solve(problem, x0)
    compressed = adjustment._compressed_rows

    def refused(normal, gradient, cost_x2, strict):  # every step of the shifted cost
        if strict:
            raise adjustment._NotCompressible
        return compressed(normal, gradient, cost_x2, strict)

    monkeypatch.setattr(adjustment, '_compressed_rows', refused)
    fallen_back = adjustment._robust_solve(problem, x0, 1.0)
    assert fallen_back.status == full.status and fallen_back.nfev == full.nfev
    assert np.array_equal(fallen_back.x, full.x)
