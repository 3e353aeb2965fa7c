"""
Corners tracked from keyframe to keyframe (pyramidal Lucas-Kanade): the video-rate matcher.

At video rate consecutive keyframes differ by a shift of a third of the image, a little
rotation and, on a pitched fixed-wing camera, a perspective change, which is what KLT tracking
does well: at a third of the cost of SIFT, with the sub-pixel accuracy of an image-to-image fit
rather than of a detector's keypoint. A tracked corner keeps its index through the keyframes
that see it, so the 3-fold tie points of the scale transfer come with the tracks.

One keyframe:
1. where the last keyframe's points will be is predicted by the image motion of the pair
   before (a homography, scaled by the ratio of the time steps: keyframes come at a steady
   overlap) or, for a strip's first pair and whenever that prediction loses the tracks, by a
   homography of ORB matches at low resolution;
2. the points are tracked forwards and back from there; a point is kept when it comes back
   within :data:`FORWARD_BACKWARD_PX` and lands :data:`BORDER_PX` inside the image;
3. new corners (Shi-Tomasi, detected at ``scale``) fill the budget where no tracked point is;
4. :meth:`KltTracker.match` then applies the loose epipolar RANSAC the descriptor matcher uses.

A detected corner is where its track starts: its coordinates are exact by definition, so
detecting at half scale costs no accuracy; only the tracked positions carry error.
"""

import itertools
from dataclasses import dataclass

import cv2
import numpy as np

from .features import RNG_SEED, Features, Matches, epipolar_inliers

WINDOW_PX = 21           # LK window at each pyramid level
PYRAMID_LEVELS = 3       # levels above full resolution: +-80 px of error in the prediction
FORWARD_BACKWARD_PX = 0.5
# a point whose LK window leaves the image is tracked on half a patch, to tenths of a pixel
# instead of hundredths: neither detected nor kept this near the border (px)
BORDER_PX = WINDOW_PX // 2 + 1
# a prediction that keeps fewer of the points it puts inside the image has lost the motion
TRACKED_FRACTION = 0.5
QUALITY = 0.01           # Shi-Tomasi quality, relative to the strongest corner of the image
# ... unless the corners above that bar fill less than POOR_SHARE of the budget: on farmland
# one car or field corner sets the bar, a tilled field kept 50-220 tracks of 800 and the
# strips' kappa1 erred up to 21 % (simulated, terrain='fields': 21-25 % of the budget above
# the bar; the rich terrain 73 % on a small crop, all of it on a frame); such an image's
# corners are taken down to POOR_QUALITY (not every image's: on a shifted crop of the rich
# terrain they took the worst tracking error from 0.06 to 0.07 px)
POOR_SHARE = 0.5
POOR_QUALITY = 0.001
PREDICTION_SIDE_PX = 320  # the ORB prediction's image: its longer side
PREDICTION_FEATURES = 300
PREDICTION_RANSAC_PX = 3.0  # at the prediction's scale
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


@dataclass
class Corners(Features):
    """
    Tracked corners of one keyframe (no descriptors) and what the next keyframe needs.

    ``gray`` is the image tracked from; ``tracked_from`` the serial of the keyframe its first
    ``len(track_idx[0])`` points were tracked from, with the index pairs (there, here) in
    ``track_idx``; ``motion`` the homography (px) from that keyframe to this one. A serial,
    not a reference: keyframes holding each other would grow with the flight.
    """

    gray: np.ndarray | None = None
    serial: int = 0
    stamp_ns: int | None = None
    tracked_from: int = -1
    track_idx: tuple[np.ndarray, np.ndarray] | None = None
    motion: tuple[np.ndarray, int] | None = None  # (homography, time step ns)


class KltTracker:
    """Tracks the last keyframe's corners into the next one; one instance per pipeline."""

    DEFAULT_SCALE = 0.5

    def __init__(self, max_features: int = 800, scale: float = 0.0,
                 ransac_threshold_px: float = 6.0, min_matches: int = 30):
        scale = scale or self.DEFAULT_SCALE
        if not 0.1 <= scale <= 1.0:
            raise ValueError(f'feature scale must be 0 (default) or in [0.1, 1], got {scale}')
        self.max_features, self.scale = max_features, scale
        self.ransac_threshold_px, self.min_matches = ransac_threshold_px, min_matches
        self._serials = itertools.count(1)
        self._orb = cv2.ORB_create(PREDICTION_FEATURES, fastThreshold=10)
        self._orb_matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)

    def extract(self, gray: np.ndarray, previous: Corners | None = None,
                stamp_ns: int | None = None) -> Corners:
        """
        Corners of an 8-bit grayscale image taken at ``stamp_ns``.

        ``previous``'s tracked into it (when given), topped up with new ones to ``max_features``.
        """
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ValueError(f'expected a 2-D uint8 image, got {gray.dtype} {gray.shape}')
        corners = Corners(np.empty((0, 2)), None, gray, next(self._serials), stamp_ns)
        tracked = np.empty((0, 2))
        if previous is not None and previous.gray is not None and len(previous.points_px):
            idx_prev, tracked = self._track(previous, gray, stamp_ns)
            corners.tracked_from = previous.serial
            corners.track_idx = (idx_prev, np.arange(len(idx_prev)))
            corners.motion = _motion(previous, idx_prev, tracked, stamp_ns)
        new = self._detect(gray, tracked, self.max_features - len(tracked))
        corners.points_px = np.vstack([tracked, new])
        return corners

    def match(self, left: Corners, right: Corners) -> Matches:
        """Return the points of ``right`` tracked from ``left`` that pass the epipolar RANSAC."""
        empty = np.empty(0, dtype=int)
        if len(left.points_px) < self.min_matches or len(right.points_px) < self.min_matches:
            return Matches(empty, empty, 'textureless: too few keypoints')
        if right.tracked_from != left.serial or right.track_idx is None:
            return Matches(empty, empty, 'not tracked from this keyframe')
        idx_left, idx_right = right.track_idx
        if len(idx_left) < self.min_matches:
            return Matches(empty, empty, f'too few tracks: {len(idx_left)} < {self.min_matches}')
        cv2.setRNGSeed(RNG_SEED)
        return epipolar_inliers(left.points_px, right.points_px, idx_left, idx_right,
                                self.ransac_threshold_px, self.min_matches)

    def _track(self, previous: Corners, gray: np.ndarray,
               stamp_ns: int | None) -> tuple[np.ndarray, np.ndarray]:
        """
        Track ``previous``'s points into ``gray``: their indices and where they went.

        From the last pair's motion first, from the ORB homography if that loses them.
        """
        start = previous.points_px
        guess = _repeat_motion(previous, stamp_ns)
        if guess is not None:
            kept, ahead, inside = self._lk(previous.gray, gray, start, guess)
            if len(kept) >= TRACKED_FRACTION * inside:
                return kept, ahead
        homography = self._orb_homography(previous.gray, gray)
        if homography is None:
            return np.empty(0, int), np.empty((0, 2))
        kept, ahead, _ = self._lk(previous.gray, gray, start, _apply(homography, start))
        return kept, ahead

    def _lk(self, before: np.ndarray, after: np.ndarray, start_px: np.ndarray,
            guess_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """
        Forward-backward LK from ``guess_px``.

        The kept indices, their positions, and how many points the guess put inside the image.
        """
        inside = _inside(guess_px, after.shape)
        idx = np.flatnonzero(inside)
        start = start_px[idx].astype(np.float32)
        if not len(idx):
            return idx, np.empty((0, 2)), 0
        lk = {'winSize': (WINDOW_PX, WINDOW_PX), 'maxLevel': PYRAMID_LEVELS,
              'criteria': _CRITERIA, 'flags': cv2.OPTFLOW_USE_INITIAL_FLOW}
        ahead, found, _ = cv2.calcOpticalFlowPyrLK(before, after, start,
                                                   guess_px[idx].astype(np.float32), **lk)
        back, found_back, _ = cv2.calcOpticalFlowPyrLK(after, before, ahead, start.copy(), **lk)
        keep = found.ravel().astype(bool) & found_back.ravel().astype(bool) & \
            _inside(ahead, after.shape) & \
            (np.linalg.norm(back - start, axis=1) < FORWARD_BACKWARD_PX)
        return idx[keep], ahead[keep].astype(float), len(idx)

    def _orb_homography(self, before: np.ndarray, after: np.ndarray) -> np.ndarray | None:
        """
        Return the homography (px) of ORB matches between small copies of the images.

        The homography (full-resolution px) of ORB matches between small copies of the
        images, or None where they do not match.
        """
        s = min(1.0, PREDICTION_SIDE_PX / max(before.shape))
        found = []
        for gray in (before, after):
            small = cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
            found.append(self._orb.detectAndCompute(small, None))
        (kp_before, d_before), (kp_after, d_after) = found
        if d_before is None or d_after is None:
            return None
        pairs = self._orb_matcher.match(d_before, d_after)
        if len(pairs) < 8:
            return None
        src = np.float32([kp_before[m.queryIdx].pt for m in pairs])
        dst = np.float32([kp_after[m.trainIdx].pt for m in pairs])
        cv2.setRNGSeed(RNG_SEED)  # RANSAC draws from OpenCV's thread-local RNG
        homography, _ = cv2.findHomography(src, dst, cv2.RANSAC, PREDICTION_RANSAC_PX)
        if homography is None:
            return None
        scale = np.diag([s, s, 1.0])
        return np.linalg.inv(scale) @ homography @ scale

    def _detect(self, gray: np.ndarray, taken_px: np.ndarray, budget: int) -> np.ndarray:
        """
        Detect up to ``budget`` new corners, away from the points already taken.

        Up to ``budget`` new corners, spaced as ``max_features`` evenly spread would be,
        none near a point already taken (full-resolution pixels); on a poor image weaker
        ones too (:data:`POOR_SHARE`).
        """
        if budget <= 0:
            return np.empty((0, 2))
        s = self.scale
        small = gray if s == 1.0 else cv2.resize(gray, None, fx=s, fy=s,
                                                 interpolation=cv2.INTER_AREA)
        spacing = 0.5 * np.sqrt(small.size / self.max_features)
        margin = int(np.ceil(BORDER_PX * s))
        mask = np.zeros(small.shape, np.uint8)
        mask[margin:-margin, margin:-margin] = 255
        radius = int(np.ceil(spacing))
        for x, y in np.rint((taken_px + 0.5) * s - 0.5).astype(int).tolist():
            cv2.circle(mask, (x, y), radius, 0, -1)
        corners = cv2.goodFeaturesToTrack(small, budget, QUALITY, spacing, mask=mask)
        if corners is None or len(corners) < POOR_SHARE * budget:  # a poor image: all it has
            corners = cv2.goodFeaturesToTrack(small, budget, POOR_QUALITY, spacing, mask=mask)
        if corners is None:
            return np.empty((0, 2))
        # pixel-centre convention: a downscaled pixel centre p maps to (p + 0.5) / s - 0.5
        return (corners.reshape(-1, 2).astype(float) + 0.5) / s - 0.5


def _apply(homography: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(points_px.reshape(-1, 1, 2).astype(np.float64),
                                    homography).reshape(-1, 2)


def _motion(previous: Corners, idx_prev: np.ndarray, tracked_px: np.ndarray,
            stamp_ns: int | None) -> tuple[np.ndarray, int] | None:
    """
    Return the homography from ``previous`` to the tracked points and the time step.

    The homography from ``previous`` to the tracked points, and the time step (ns; 0 when
    a stamp is missing), for the next keyframe's prediction.
    """
    if len(idx_prev) < 8:
        return None
    cv2.setRNGSeed(RNG_SEED)
    homography, _ = cv2.findHomography(previous.points_px[idx_prev], tracked_px, cv2.RANSAC,
                                       2.0)
    if homography is None:
        return None
    step = stamp_ns - previous.stamp_ns if stamp_ns is not None and \
        previous.stamp_ns is not None else 0
    return homography, step


def _repeat_motion(previous: Corners, stamp_ns: int | None) -> np.ndarray | None:
    """
    Predict where ``previous``'s points go if the camera moves on as in the pair before.

    Where ``previous``'s points go if the camera moves on as in the pair before, the motion
    scaled by the ratio of the time steps (1 without stamps); None without a pair before.
    """
    if previous.motion is None:
        return None
    homography, step = previous.motion
    ratio = 1.0
    if step > 0 and stamp_ns is not None and previous.stamp_ns is not None:
        ratio = (stamp_ns - previous.stamp_ns) / step
    start = previous.points_px
    return start + ratio * (_apply(homography, start) - start)


def _inside(points_px: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Keep the points at least :data:`BORDER_PX` inside an image of ``shape`` (rows, columns)."""
    h, w = shape
    return (points_px[:, 0] >= BORDER_PX) & (points_px[:, 1] >= BORDER_PX) & \
        (points_px[:, 0] <= w - 1 - BORDER_PX) & (points_px[:, 1] <= h - 1 - BORDER_PX)
