"""KLT tracking on rendered images, against image motions known in closed form."""

import cv2
import numpy as np
import pytest
from conftest import SMALL, TOL

from radist_ros.core.tracking import KltTracker
from radist_ros.offline.simulate import Flight, FlightSpec

# the crop of the 640x480 frame both images of a test show: whatever moved into it came from
# inside the frame (no border is invented by the warp)
ROWS, COLS = slice(100, 350), slice(130, 500)


@pytest.fixture(scope='module')
def frame(small_flight):
    return next(iter(small_flight.images()))[1]


def moved(gray, matrix_2x3):
    """``gray`` moved by the affine map (x' = A x + t in crop pixels), and the crop of both."""
    offset = np.array([COLS.start, ROWS.start])
    full = matrix_2x3.copy()
    full[:, 2] += offset - matrix_2x3[:, :2] @ offset
    warped = cv2.warpAffine(gray, full, gray.shape[::-1], flags=cv2.INTER_LANCZOS4)
    return gray[ROWS, COLS].copy(), warped[ROWS, COLS].copy()


def assert_tracked(error_px, median_px=TOL['klt_median_px'], max_px=TOL['klt_max_px']):
    distance = np.linalg.norm(error_px, axis=1)
    assert np.median(distance) < median_px and distance.max() < max_px


@pytest.mark.parametrize('shift_px', [(3.3, -1.7), (-120.4, 95.25), (-121.0, 95.0)])
def test_a_shifted_image_is_tracked_to_the_shift(frame, shift_px):
    """
    Track a shift far beyond the LK pyramid's reach to start + shift.

    A shift far beyond the LK pyramid's reach (a third of the image) is predicted by phase
    correlation; every kept point lands on start + shift.
    """
    before, after = moved(frame, np.array([[1.0, 0, shift_px[0]], [0, 1, shift_px[1]]]))
    tracker = KltTracker(max_features=400)
    first = tracker.extract(before)
    second = tracker.extract(after, first)
    idx_first, idx_second = second.track_idx
    assert len(idx_first) > 0.2 * len(first.points_px)
    assert_tracked(second.points_px[idx_second] - first.points_px[idx_first] - shift_px)


def test_a_rotated_image_is_tracked_to_the_rotation(frame):
    """
    1 deg about the optical axis.

    The translating LK window loses about 0.05 px per degree of roll between two keyframes (photos,
    which swing more, are matched by SIFT).
    """
    rotation = cv2.getRotationMatrix2D((185.0, 125.0), 1.0, 1.0)  # about the centre
    before, after = moved(frame, rotation)
    tracker = KltTracker(max_features=400)
    first = tracker.extract(before)
    second = tracker.extract(after, first)
    idx_first, idx_second = second.track_idx
    assert len(idx_first) > 0.5 * len(first.points_px)
    expected = first.points_px[idx_first] @ rotation[:, :2].T + rotation[:, 2]
    rotated = TOL['klt_rotated_px']
    assert_tracked(second.points_px[idx_second] - expected, rotated, 3 * rotated)


def test_tracks_keep_their_index_through_three_keyframes(small_flight):
    """
    The 3-fold tie points of the scale transfer.

    Points of keyframe 2 tracked from 1 and on into 3, and new corners fill the budget where the
    tracks left.
    """
    frames = [g for _, g in small_flight.images()]
    tracker = KltTracker(max_features=500)
    a = tracker.extract(frames[0])
    b = tracker.extract(frames[2], a)
    c = tracker.extract(frames[4], b)
    ab, bc = tracker.match(a, b), tracker.match(b, c)
    assert ab.ok and bc.ok
    assert len(np.intersect1d(ab.idx_right, bc.idx_left)) > 50
    assert len(b.points_px) > len(b.track_idx[0])  # topped up with new corners
    assert len(b.points_px) <= 500


def test_keyframes_not_tracked_from_each_other_do_not_match(small_flight):
    frames = [g for _, g in small_flight.images()]
    tracker = KltTracker()
    a, c = tracker.extract(frames[0]), tracker.extract(frames[4])
    result = tracker.match(a, c)
    assert not result.ok and 'not tracked' in result.reason


def test_a_textureless_frame_gives_no_corners():
    tracker = KltTracker()
    flat = np.full((480, 640), 128, np.uint8)
    first = tracker.extract(flat)
    assert len(first.points_px) == 0
    result = tracker.match(first, tracker.extract(flat, first))
    assert result.reason.startswith('textureless')


def test_a_pitched_strip_is_tracked_and_the_pair_before_predicts_the_next(monkeypatch):
    """
    Nose 12 deg up.

    The image motion varies by 70 px across the frame, which a single shift does not predict. The
    strip's first pair is predicted by an ORB homography; after it, the motion of the pair before
    (scaled by the time steps) predicts the next.
    """
    spec = FlightSpec(corner_px=8.0, seed=3, pitch_deg=12.0, **SMALL)
    frames = list(Flight(spec).images())
    tracker = KltTracker(max_features=800)
    orb_calls = []
    predict = tracker._orb_homography
    monkeypatch.setattr(tracker, '_orb_homography', lambda *a: orb_calls.append(1) or predict(*a))
    previous = tracker.extract(frames[0][1], None, frames[0][0])
    for k in (2, 4, 7, 9):  # uneven steps, as the look-back picks keyframes
        stamp, gray = frames[k]
        corners = tracker.extract(gray, previous, stamp)
        assert tracker.match(previous, corners).ok
        assert len(corners.track_idx[0]) > 0.4 * len(previous.points_px)
        previous = corners
    assert len(orb_calls) == 1
