"""Feature matching on rendered images: deterministic whatever thread or RNG history."""

import threading

import cv2
import numpy as np
from conftest import SMALL

from radist_ros.core.features import FeatureMatcher, agree_with_neighbours, within_relief
from radist_ros.offline.simulate import Flight, FlightSpec


def test_matching_is_deterministic_across_threads_and_rng_state(small_flight):
    frames = [g for _, g in small_flight.images()][:3]
    matcher = FeatureMatcher()
    a, b = matcher.extract(frames[0]), matcher.extract(frames[2])
    first = matcher.match(a, b)
    assert first.ok and len(first.idx_left) > 100
    cv2.setRNGSeed(987)  # disturb the main thread's RNG
    np.random.default_rng(0).random(10)
    again = matcher.match(a, b)
    result = {}
    thread = threading.Thread(target=lambda: result.update(m=matcher.match(a, b)))
    thread.start()
    thread.join()
    for other in (again, result['m']):
        assert np.array_equal(first.idx_left, other.idx_left)
        assert np.array_equal(first.idx_right, other.idx_right)


def test_keypoints_are_in_full_resolution_pixels(small_flight):
    gray = next(iter(small_flight.images()))[1]
    feats = FeatureMatcher(scale=0.5).extract(gray)
    h, w = gray.shape
    assert feats.points_px[:, 0].max() > 0.8 * w and feats.points_px[:, 1].max() > 0.8 * h
    assert feats.points_px.min() > -1


def test_contrast_normalisation_finds_keypoints_in_faint_fields():
    """
    A field at a seventh of the contrast.

    CLAHE on the detection image finds several times the keypoints that the plain image gives
    (Seneca NIR: 51 -> 316 at the worst photo). At a fifth, the SIFT contrast threshold alone
    now fills half the budget, and the image is no longer faint.
    """
    faint = Flight(FlightSpec(corner_px=8.0, seed=5, texture_contrast=0.15, **SMALL))
    gray = next(faint.images())[1]
    plain = FeatureMatcher('sift', 800, contrast_clip=0.0).extract(gray)
    normalised = FeatureMatcher('sift', 800, contrast_clip=3.0).extract(gray)
    assert len(normalised.points_px) > 2 * len(plain.points_px)


def test_photos_are_detected_at_full_resolution_up_to_1600_px(small_flight):
    """
    The photo regime detects at full resolution (at most 1600 px wide) with its own budget.

    Photos seconds apart leave time for it, and the tie points at the corners carry kappa1;
    frames a second apart keep the detection scale with 3000 keypoints.
    """
    fast = FeatureMatcher('sift', 800)
    fast.use_photo_regime(16000, 640, interval_s=1.0)
    assert fast.scale == FeatureMatcher.DEFAULT_SCALE['sift'] and fast.max_features == 3000
    matcher = FeatureMatcher('sift', 800)
    matcher.use_photo_regime(16000, 640, interval_s=4.0)
    assert matcher.scale == 1.0 and matcher.max_features == 16000
    gray = next(iter(small_flight.images()))[1]
    video = FeatureMatcher('sift', 800).extract(gray)
    photo = matcher.extract(gray)
    assert len(photo.points_px) > 2 * len(video.points_px)
    matcher.use_photo_regime(16000, 4000, interval_s=4.0)
    assert matcher.scale == 0.4


def test_a_match_slid_along_its_epipolar_line_is_told_from_relief():
    """
    Two nadir views 100 m above a sloping field, 35 m apart (the shift: 350 px).

    Points raised by a fifth of the height (a tree line) are kept; matches slid 0.8 of the
    shift along the flight line (another field's corner) satisfy the fundamental matrix and
    are dropped; so are those slid back by the same amount.
    """
    rng = np.random.default_rng(7)
    focal_px, height_m, base_m = 1000.0, 100.0, 35.0
    east, north = rng.uniform(-20, 55, 500), rng.uniform(-45, 45, 500)
    up = 0.1 * east + rng.normal(0.0, 0.3, 500)
    up[:50] += 0.2 * height_m

    def view(camera_east_m):
        depth = height_m - up
        return np.column_stack([focal_px * (east - camera_east_m) / depth + 640.0,
                                focal_px * -north / depth + 480.0])

    left, right = view(0.0), view(base_m)
    right += rng.normal(0.0, 0.3, right.shape)
    slid = np.arange(450, 500)
    right[slid[:25], 0] += 0.8 * focal_px * base_m / height_m
    right[slid[25:], 0] -= 0.8 * focal_px * base_m / height_m
    keep = within_relief(left, right)
    assert keep[:450].all() and not keep[slid].any()


def test_a_match_slid_less_than_the_relief_bound_is_told_from_its_neighbours():
    """
    The same two views, a tree stand 20 m high in the field, and matches slid 60-120 px.

    The slid ones (a third of them with two twins at the same keypoint, as SIFT gives a corner
    several orientations) lie within the relief bound, and move unlike the matches around
    them: all dropped. The stand's crowns move like each other: kept, but at its edge, where
    ground and crowns are neighbours in the image. Ground the stand hides is not seen.
    """
    rng = np.random.default_rng(11)
    focal_px, height_m, base_m = 1000.0, 100.0, 35.0
    east, north = rng.uniform(-20, 55, 1200), rng.uniform(-45, 45, 1200)
    stand = (np.abs(east - 18.0) < 12.0) & (np.abs(north) < 15.0)
    up = 0.1 * east + 20.0 * stand

    def view(camera_east_m):
        depth = height_m - up
        return np.column_stack([focal_px * (east - camera_east_m) / depth + 640.0,
                                focal_px * -north / depth + 480.0])

    left, right = view(0.0), view(base_m)

    def under_the_stand(image_px, margin_px=0.0):
        low, high = image_px[stand].min(axis=0), image_px[stand].max(axis=0)
        return np.all((image_px > low - margin_px) & (image_px < high + margin_px), axis=1)

    seen = stand | ~(under_the_stand(left) | under_the_stand(right))
    near_edge = ~stand & (under_the_stand(left, 60.0) | under_the_stand(right, 60.0))
    crowns = stand & under_the_stand(left, -60.0) & under_the_stand(right, -60.0)
    views = (left, right, stand, near_edge, crowns)
    left, right, stand, near_edge, crowns = (a[seen] for a in views)
    right += rng.normal(0.0, 0.3, right.shape)
    n = len(left)
    slid = rng.choice(np.flatnonzero(~stand & ~near_edge), 40, replace=False)
    right[slid, 0] += rng.choice([-1.0, 1.0], 40) * rng.uniform(60.0, 120.0, 40)
    twins = np.repeat(slid[:14], 2)
    left, right = np.vstack([left, left[twins]]), np.vstack([right, right[twins]])
    false = np.zeros(len(left), bool)
    false[slid], false[n:] = True, True
    assert within_relief(left, right)[false].all()
    keep = agree_with_neighbours(left, right)
    assert not keep[false].any()
    assert keep[:n][crowns].all() and crowns.sum() > 30
    assert keep[:n][~stand & ~near_edge & ~false[:n]].all()


def test_matches_at_too_few_places_are_all_kept():
    """Twelve matches on three keypoints (SIFT twins): no place has three neighbours to judge."""
    left = np.repeat([[100.0, 100.0], [400.0, 300.0], [700.0, 500.0]], 4, axis=0)
    right = left + [350.0, 0.0] + np.random.default_rng(3).normal(0.0, 40.0, left.shape)
    assert agree_with_neighbours(left, right).all()
