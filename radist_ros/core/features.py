"""
Descriptor matching between keyframes (OpenCV SIFT, ORB or AKAZE).

Descriptor matching between keyframes (OpenCV SIFT, ORB or AKAZE), and what it shares with
the KLT tracker of :mod:`radist_ros.core.tracking`: the records and the epipolar filter.

Keypoints are detected on an optionally downscaled image (speed) and returned in full-resolution
pixels. Matching keeps Lowe's ratio test, then a *loose* fundamental-matrix RANSAC that only
removes gross outliers: a tight epipolar threshold would throw away the distorted corner points
that carry the kappa1 signal and bias it towards zero (docs/facts.md), and then drops what slid
along its epipolar line beyond any relief (:func:`within_relief`) or unlike the matches around
it (:func:`agree_with_neighbours`). Remaining mild outliers are handled by the robust loss of
the relative orientation.
"""

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .orientation import GROSS_ERROR_SIGMAS, mad_sigma

RNG_SEED = 12345
# A false match slid along its epipolar line satisfies the fundamental matrix: over farmland
# another field's corner 370-800 px along the flight line passed it (5-11 % of a photo pair's
# matches), and a 5 px strip came out at 2.5 px from the trends and 37 px from the adjustment
# (simulated, terrain='fields'; docs/benchmarks.md). Seen from above, a true point departs
# from the ground's homography by its relief parallax: its height above the ground's plane
# over the camera's, times the pair's shift. A match departing by more than this share of the
# shift (a point halfway up to the camera) is taken for a false one
RELIEF_SHARE = 0.5
# ... and one slid less than that still moves unlike the matches around it: the ground's
# relief changes little between neighbours. Over simulated farmland 0.2-7 % of a photo pair's
# matches after the relief bound were false by 10-300 px; against the rendered truth, the
# trends of a 10 px strip came out at 4.7 +- 2.1 px with them and 10.1 +- 0.3 without
# (docs/benchmarks.md). A match is compared with this many of its nearest matches ...
NEIGHBOURS = 8
# ... not nearer than this (px): SIFT puts several keypoints (orientations, scales) on one
# corner, and a false match of that corner comes with its twins, which would vouch for it
NEIGHBOUR_MIN_PX = 8.0
# ... and dropped when its transfer error departs from theirs by more than their spread
# (median + GROSS_ERROR_SIGMAS robust sigmas), and by more than this (px): the distortion's
# gradient between a corner match and its neighbours, all inwards of it, is not a false
# match. At 2 px the test dropped 7-10 % of the Seneca photos' corner matches and 3-5 % of
# their centre ones (strip A's corner moved 0.8 px); at 10 px 1.1-1.2 % and 0.2-0.8 % (0.3
# px), and over farmland it still took 314 of the 375 false by over 10 px (317 at 2 px)
NEIGHBOUR_TOLERANCE_PX = 10.0
# photos seconds apart are detected at full resolution up to this width (px): at 0.35 of a
# 1600 px NIR survey photo, SIFT kept 70-180 epipolar inliers per pair; at full resolution
# with 16000 keypoints, 1200-1700 (scripts/bench_real.py, docs/benchmarks.md)
PHOTO_DETECTION_WIDTH_PX = 1600
# ... when they are this far apart (s): full-resolution SIFT takes about 0.9 s per 1600 px
# photo on one core, too long for frames a second apart on a companion computer, which keep
# the detection scale with this budget
FULL_RESOLUTION_INTERVAL_S = 2.0
FAST_PHOTO_FEATURES = 3000
# SIFT keeps the strongest keypoints of its budget, so its contrast threshold only decides on
# faint images, which it leaves short of the budget: at OpenCV's 0.04 a simulated farmland
# photo (contrast 0.7, after CLAHE) gave 1100-1400 keypoints of 16000 and its pairs 95-216
# matches; at this threshold 6000-9800 and 270-720, and its strip was detected
# (docs/benchmarks.md)
SIFT_CONTRAST_THRESHOLD = 0.02
# an image giving fewer keypoints than this fraction of the budget is faint: CLAHE, again
FAINT_FRACTION = 0.5


@dataclass
class Features:
    """
    Keypoints of one image.

    ``points_px`` (N, 2) full-resolution pixels and descriptors (None for tracked corners,
    :class:`~radist_ros.core.tracking.Corners`).
    """

    points_px: np.ndarray
    descriptors: np.ndarray | None


@dataclass
class Matches:
    """Index pairs into two :class:`Features`; ``reason`` says why a match failed, if it did."""

    idx_left: np.ndarray
    idx_right: np.ndarray
    reason: str = ''

    @property
    def ok(self) -> bool:
        return not self.reason


class FeatureMatcher:
    """Detects, describes and matches keypoints; one instance per pipeline (not thread-safe)."""

    # detection scale when none is given: SIFT doubles its input internally, so 0.35 keeps
    # sub-pixel accuracy at a third of the cost; ORB keypoints are integer pixels of their
    # pyramid level and lose accuracy (kappa1 biased low) when downscaled; AKAZE refines its
    # keypoints to sub-pixel in its nonlinear scale space
    DEFAULT_SCALE = {'sift': 0.35, 'orb': 1.0, 'akaze': 0.5}

    def __init__(self, method: str = 'sift', max_features: int = 800, scale: float = 0.0,
                 ratio: float = 0.8, ransac_threshold_px: float = 6.0, min_matches: int = 30,
                 contrast_clip: float = 0.0):
        if method not in self.DEFAULT_SCALE:
            raise ValueError(f'feature method must be one of {tuple(self.DEFAULT_SCALE)}, '
                             f'got {method!r}')
        scale = scale or self.DEFAULT_SCALE[method]
        if not 0.1 <= scale <= 1.0:
            raise ValueError(f'feature scale must be 0 (default) or in [0.1, 1], got {scale}')
        self.method, self.scale, self.ratio = method, scale, ratio
        self.max_features = max_features
        self.normalise_always = False  # contrast-normalise every image, not only faint ones
        self.ransac_threshold_px, self.min_matches = ransac_threshold_px, min_matches
        # CLAHE on a faint detection image: low-contrast fields (NIR crops, early season) give
        # a few hundred keypoints without it, most in the brightest patches
        self._clahe = cv2.createCLAHE(clipLimit=contrast_clip, tileGridSize=(8, 8)) \
            if contrast_clip > 0 else None
        if method == 'sift':
            self._detector = cv2.SIFT_create(nfeatures=max_features,
                                             contrastThreshold=SIFT_CONTRAST_THRESHOLD)
            self._matcher = cv2.FlannBasedMatcher({'algorithm': 1, 'trees': 4}, {'checks': 32})
        elif method == 'orb':
            self._detector = cv2.ORB_create(nfeatures=max_features, fastThreshold=10)
            self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        else:  # AKAZE has no keypoint budget: a low threshold, then the strongest are kept
            self._detector = cv2.AKAZE_create(threshold=1e-4)
            self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)

    def use_photo_regime(self, max_features: int, width_px: int, interval_s: float) -> None:
        """
        Describe photos taken seconds apart.

        Photos ``interval_s`` apart or more (:data:`FULL_RESOLUTION_INTERVAL_S`) get
        ``max_features`` keypoints, detected at full resolution (images ``width_px`` wide;
        wider ones at :data:`PHOTO_DETECTION_WIDTH_PX`); closer ones keep the detection scale
        with :data:`FAST_PHOTO_FEATURES`. Every image is contrast-normalised (survey fields are
        faint in places), not only faint ones.
        """
        self.normalise_always = True
        if interval_s >= FULL_RESOLUTION_INTERVAL_S:
            self.max_features = max_features
            self.scale = min(1.0, PHOTO_DETECTION_WIDTH_PX / width_px)
        else:
            self.max_features = FAST_PHOTO_FEATURES
        if self.method == 'sift':
            self._detector.setNFeatures(max_features)
        elif self.method == 'orb':
            self._detector.setMaxFeatures(max_features)

    def extract(self, gray: np.ndarray) -> Features:
        """Detect and describe keypoints of an 8-bit grayscale image."""
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ValueError(f'expected a 2-D uint8 image, got {gray.dtype} {gray.shape}')
        small = gray if self.scale == 1.0 else cv2.resize(
            gray, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_AREA)
        if self._clahe is not None and self.normalise_always:
            small = self._clahe.apply(small)
        keypoints, descriptors = self._detector.detectAndCompute(small, None)
        if self._clahe is not None and not self.normalise_always and \
                len(keypoints) < FAINT_FRACTION * self.max_features:
            # a faint image (NIR fields): detect again after contrast normalisation; images
            # that already fill the budget are left as they are
            keypoints, descriptors = self._detector.detectAndCompute(self._clahe.apply(small),
                                                                     None)
        if not keypoints:
            return Features(np.empty((0, 2)), None)
        if self.method == 'akaze' and len(keypoints) > self.max_features:  # the strongest
            keep = np.argsort([-kp.response for kp in keypoints])[:self.max_features]
            keypoints, descriptors = [keypoints[i] for i in keep], descriptors[keep]
        pts = np.array([kp.pt for kp in keypoints], dtype=float)
        # pixel-centre convention: a downscaled pixel centre p maps to (p + 0.5) / s - 0.5
        points_px = (pts + 0.5) / self.scale - 0.5
        return Features(points_px, descriptors)

    def match(self, left: Features, right: Features) -> Matches:
        """
        Ratio-test matches kept by a loose epipolar RANSAC, the relief bound and their neighbours.

        The relief bound (:func:`within_relief`) and the neighbours' test
        (:func:`agree_with_neighbours`) are the descriptor matcher's own: it compares a
        keypoint with every keypoint of the other image, and takes another field's corner along
        the flight line; the KLT tracker searches around a prediction, within its pyramid's
        reach.
        """
        empty = np.empty(0, dtype=int)
        n_min = self.min_matches
        if left.descriptors is None or right.descriptors is None or \
                len(left.points_px) < n_min or len(right.points_px) < n_min:
            return Matches(empty, empty, 'textureless: too few keypoints')
        # FLANN's randomised kd-trees and RANSAC draw from OpenCV's thread-local RNG: seed it so
        # a pair matches the same in the node's worker thread as in a replay
        cv2.setRNGSeed(RNG_SEED)
        knn = self._matcher.knnMatch(left.descriptors, right.descriptors, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < self.ratio * m[1].distance]
        if len(good) < n_min:
            return Matches(empty, empty, f'too few matches: {len(good)} < {n_min}')
        idx_left = np.array([m.queryIdx for m in good])
        idx_right = np.array([m.trainIdx for m in good])
        # one keypoint of the right image may be claimed twice: keep the first claim
        _, first = np.unique(idx_right, return_index=True)
        idx_left, idx_right = idx_left[np.sort(first)], idx_right[np.sort(first)]
        matches = epipolar_inliers(left.points_px, right.points_px, idx_left, idx_right,
                                   self.ransac_threshold_px, n_min)
        if not matches.ok:
            return matches
        left_px, right_px = left.points_px[matches.idx_left], right.points_px[matches.idx_right]
        keep = within_relief(left_px, right_px)
        if keep.sum() < n_min:
            return Matches(empty, empty, f'too few matches within the relief bound: '
                                         f'{keep.sum()} < {n_min}')
        kept = np.flatnonzero(keep)
        kept = kept[agree_with_neighbours(left_px[kept], right_px[kept])]
        if len(kept) < n_min:
            return Matches(empty, empty, f'too few matches agreeing with their neighbours: '
                                         f'{len(kept)} < {n_min}')
        return Matches(matches.idx_left[kept], matches.idx_right[kept])


def epipolar_inliers(left_px: np.ndarray, right_px: np.ndarray, idx_left: np.ndarray,
                     idx_right: np.ndarray, threshold_px: float, min_matches: int) -> Matches:
    """
    Keep the matches that survive a loose fundamental-matrix RANSAC (``threshold_px``).

    Gross outliers go, distorted corners stay. RANSAC draws from OpenCV's thread-local RNG: the
    caller seeds it.
    """
    empty = np.empty(0, dtype=int)
    _, mask = cv2.findFundamentalMat(left_px[idx_left], right_px[idx_right], cv2.FM_RANSAC,
                                     threshold_px, 0.999, maxIters=2000)
    if mask is None:
        return Matches(empty, empty, 'epipolar geometry failed')
    keep = mask.ravel().astype(bool)
    if keep.sum() < min_matches:
        return Matches(empty, empty, f'too few epipolar inliers: {keep.sum()} < {min_matches}')
    return Matches(idx_left[keep], idx_right[keep])


def _ground_transfer(left_px: np.ndarray, right_px: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """
    Fit the matches' least-median homography; return its transfer errors (N, 2 px) and matrix.

    The ground's plane when most of the matches are on it; None when there are too few
    matches (under 8) or no homography is found.
    """
    if len(left_px) < 8:
        return None
    homography, _ = cv2.findHomography(left_px, right_px, cv2.LMEDS)
    if homography is None:
        return None
    moved = cv2.perspectiveTransform(left_px.reshape(-1, 1, 2).astype(np.float64), homography)
    return right_px - moved.reshape(-1, 2), homography


def within_relief(left_px: np.ndarray, right_px: np.ndarray) -> np.ndarray:
    """
    Tell which matches lie within the relief parallax of the ground's homography (bool mask).

    The homography is the least-median fit of all the matches (the ground's plane when most of
    them are on it); the shift is what it does to their centroid (px). A match is kept when
    its transfer error is within :data:`RELIEF_SHARE` of the shift, or within the errors' own
    spread (median + :data:`~radist_ros.core.orientation.GROSS_ERROR_SIGMAS` robust sigmas:
    rugged ground). All are kept when no homography is found.
    """
    transfer = _ground_transfer(left_px, right_px)
    if transfer is None:
        return np.ones(len(left_px), bool)
    error_px, homography = np.linalg.norm(transfer[0], axis=1), transfer[1]
    centroid = left_px.mean(axis=0).reshape(1, 1, 2).astype(np.float64)
    shift_px = np.linalg.norm(cv2.perspectiveTransform(centroid, homography) - centroid)
    bound_px = max(RELIEF_SHARE * shift_px,
                   float(np.median(error_px)) + GROSS_ERROR_SIGMAS * mad_sigma(error_px))
    return error_px <= bound_px


def agree_with_neighbours(left_px: np.ndarray, right_px: np.ndarray) -> np.ndarray:
    """
    Tell which matches move like the matches around them (bool mask).

    Each match's transfer error from the ground's homography (:func:`_ground_transfer`, a
    vector: relief parallax, distortion, noise) is compared with the median of its
    :data:`NEIGHBOURS` nearest places of matches in the left image (twins at one keypoint
    count once), none nearer than :data:`NEIGHBOUR_MIN_PX` (nor itself); the ground's relief
    changes little between neighbours, a false match's error is its own. A match departing by
    more than the departures' spread (median +
    :data:`~radist_ros.core.orientation.GROSS_ERROR_SIGMAS` robust sigmas) and by more than
    :data:`NEIGHBOUR_TOLERANCE_PX` is dropped; one with fewer than three such neighbours, and
    all when no homography is found, are kept.
    """
    keep = np.ones(len(left_px), bool)
    transfer = _ground_transfer(left_px, right_px)
    if transfer is None:
        return keep
    error_px = transfer[0]
    # twins (one keypoint, several orientations) are one neighbour: the first of each place
    _, first = np.unique(np.round(left_px, 1), axis=0, return_index=True)
    distance_px, near = cKDTree(left_px[first]).query(left_px,
                                                      k=min(len(first), 4 * NEIGHBOURS))
    usable = distance_px > NEIGHBOUR_MIN_PX
    usable &= np.cumsum(usable, axis=1) <= NEIGHBOURS
    around = np.where(usable[..., None], error_px[first][near], np.nan)
    judged = usable.sum(axis=1) >= 3
    departure_px = np.linalg.norm(error_px[judged] - np.nanmedian(around[judged], axis=1),
                                  axis=1)
    if len(departure_px) == 0:
        return keep
    bound_px = max(NEIGHBOUR_TOLERANCE_PX, float(np.median(departure_px))
                   + GROSS_ERROR_SIGMAS * mad_sigma(departure_px))
    keep[judged] = departure_px <= bound_px
    return keep
