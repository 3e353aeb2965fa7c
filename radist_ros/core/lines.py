"""
kappa1 from straight lines: edges straight in the world must be straight once corrected.

The line-based estimator of Ahmed & Farag (2005), compared in Ikokou & Smit's Table 1. It needs
no pose and no second image, only a scene with straight edges (roads, field edges, buildings):
on open fields it has nothing to work with, so it complements the trends, it does not replace
them. Steps:

1. :func:`line_segments`: OpenCV's line segment detector (LSD). Distortion bends a long line
   slowly, so it comes out as a run of short, nearly collinear segments.
2. :func:`link_segments`: segments that continue one another (small turn, offset and gap) are
   joined into chains; a chain shorter than ``min_chain_px`` is dropped.
3. :func:`edge_points`: along each segment the edge itself is found to sub-pixel (a segment is
   a straight fit to a bent edge: its own points would bias kappa1 low).
4. :func:`kappa1_from_chains`: the kappa1 that makes every chain straight. Each chain's points
   are corrected with kappa1 (paper convention, eq. 2: ``x_u = x_d (1 + kappa1 r_d^2)``,
   normalized), a line is fitted to them by total least squares, and their distances to it
   (px) are the residuals. This is the distance form of the straightness criterion; Ahmed &
   Farag's slope criterion is its differential form, with the same minimum. The fit is robust
   in two stages: a soft-L1 loss at ``robust_scale_px`` first, then a Cauchy loss at the
   robust sigma of those residuals (:data:`CAUCHY_SIGMAS`). The edge points scatter by about
   0.1 px, but where an edge meets a crossing road or a blob 0.3-3 px off: at a soft-L1
   scale of 0.3 px those pulled the chains straight (kappa1 8.6 % low on one of twenty
   rendered flights); the Cauchy loss gives them almost no say (at most 3.5 % off over the
   twenty, docs/benchmarks.md). The standard error is a jackknife over chains: the
   points of one chain are not independent, the chains are.
"""

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from .conventions import correct_points, norm_from_px

MIN_SEGMENT_PX = 20.0  # shorter LSD segments are texture, not lines
LINK_ANGLE_RAD = np.radians(4.0)  # largest turn between two segments of one chain
LINK_OFFSET_PX = 2.5  # largest offset of a segment's end from the other's line
LINK_GAP_PX = 40.0  # largest gap between the ends of two segments of one chain
POINT_SPACING_PX = 10.0  # chains are sampled along their segments this densely
EDGE_SEARCH_PX = 3.0  # how far across a segment its edge is looked for
# the second stage's Cauchy scale, in robust sigmas of the first stage's residuals (1.4826 MAD):
# the 95 %-efficiency 2.385 left one flight of twenty 6.2 % low; at 1 the worst is 3.5 %
CAUCHY_SIGMAS = 1.0
CAUCHY_FLOOR_PX = 0.01  # exact chains: their residuals' sigma is 0


@dataclass(frozen=True)
class LineEstimate:
    """kappa1 (paper convention) from the straightness of ``chains`` edge chains."""

    kappa1: float
    kappa1_std: float
    chains: int
    points: int
    rms_px: float  # RMS distance of the points from their chains' lines once corrected


def line_segments(gray: np.ndarray, min_length_px: float = MIN_SEGMENT_PX) -> np.ndarray:
    """Return the image's line segments (N, 4: x1 y1 x2 y2, px) at least ``min_length_px``."""
    found = cv2.createLineSegmentDetector().detect(gray)[0]
    if found is None:
        return np.zeros((0, 4))
    segments = found.reshape(-1, 4).astype(float)
    length = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
    return segments[length >= min_length_px]


def _continues(a: np.ndarray, b: np.ndarray) -> bool:
    """Tell whether segment ``b`` continues segment ``a`` (angle, offset and gap small)."""
    da, db = a[2:] - a[:2], b[2:] - b[:2]
    ua, ub = da / np.linalg.norm(da), db / np.linalg.norm(db)
    if abs(ua[0] * ub[1] - ua[1] * ub[0]) > np.sin(LINK_ANGLE_RAD):
        return False
    normal = np.array([-ua[1], ua[0]])
    if max(abs((b[:2] - a[:2]) @ normal), abs((b[2:] - a[:2]) @ normal)) > LINK_OFFSET_PX:
        return False
    gap = min(np.linalg.norm(p - q) for p in a.reshape(2, 2) for q in b.reshape(2, 2))
    return gap <= LINK_GAP_PX


def link_segments(segments: np.ndarray, min_chain_px: float) -> list[np.ndarray]:
    """
    Join segments that continue one another into chains (the segments of each, K x 4).

    Segments are linked to their neighbours (:func:`_continues`) and the linked groups taken
    as chains (union-find); a chain is kept when its segments add up to ``min_chain_px``.
    """
    n = len(segments)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if _continues(segments[i], segments[j]) and _continues(segments[j], segments[i]):
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    chains = []
    for members in groups.values():
        parts = segments[members]
        lengths = np.hypot(parts[:, 2] - parts[:, 0], parts[:, 3] - parts[:, 1])
        if lengths.sum() >= min_chain_px:
            chains.append(parts)
    return chains


def edge_points(gray: np.ndarray, chains: list[np.ndarray]) -> list[np.ndarray]:
    """
    Return, per chain of segments, the points (px) where its edge really runs, to sub-pixel.

    A segment is a straight fit to an edge that distortion bends, so points along it are
    straighter than the edge (sampling it would bias kappa1 low). Every
    :data:`POINT_SPACING_PX` along each segment the gradient across it is searched within
    :data:`EDGE_SEARCH_PX` for its peak (parabola through the three samples about it).
    """
    smooth = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.0)
    gradient = (cv2.Sobel(smooth, cv2.CV_32F, 1, 0), cv2.Sobel(smooth, cv2.CV_32F, 0, 1))
    return [_edge_points(gray.shape, gradient, segments) for segments in chains]


def _edge_points(shape: tuple[int, int], gradient: tuple[np.ndarray, np.ndarray],
                 segments: np.ndarray) -> np.ndarray:
    """Find the edge along ``segments`` in the image's ``gradient`` (x, y); see edge_points."""
    gx, gy = gradient
    offsets = np.arange(-EDGE_SEARCH_PX, EDGE_SEARCH_PX + 0.25, 0.5)
    out = []
    for seg in segments:
        length = float(np.hypot(*(seg[2:] - seg[:2])))
        direction = (seg[2:] - seg[:2]) / length
        normal = np.array([-direction[1], direction[0]])
        centres = np.linspace(seg[:2], seg[2:], max(int(length / POINT_SPACING_PX), 1) + 1)
        grid = centres[:, None, :] + offsets[None, :, None] * normal  # (n, m, 2)
        map_x, map_y = grid[..., 0].astype(np.float32), grid[..., 1].astype(np.float32)
        across = np.abs(cv2.remap(gx, map_x, map_y, cv2.INTER_LINEAR) * normal[0]
                        + cv2.remap(gy, map_x, map_y, cv2.INTER_LINEAR) * normal[1])
        peak = np.clip(np.argmax(across, axis=1), 1, len(offsets) - 2)
        rows = np.arange(len(peak))
        left, mid, right = (across[rows, peak + d] for d in (-1, 0, 1))
        curvature = left - 2 * mid + right
        bends = curvature < 0  # a peak, not a plateau
        vertex = np.where(bends, 0.5 * (left - right) / np.where(bends, curvature, -1.0), 0.0)
        t = offsets[peak] + 0.5 * np.clip(vertex, -1.0, 1.0)  # samples are 0.5 px apart
        inside = (np.abs(offsets[peak]) < EDGE_SEARCH_PX) & \
            np.all((grid[:, 0] >= 0) & (grid[:, -1] >= 0), axis=1) & \
            (grid[:, 0, 0] < shape[1]) & (grid[:, -1, 0] < shape[1]) & \
            (grid[:, 0, 1] < shape[0]) & (grid[:, -1, 1] < shape[0])
        out.append((centres + t[:, None] * normal)[inside])
    return np.concatenate(out) if out else np.zeros((0, 2))


def _straightness_px(kappa1: float, chains_norm: list[np.ndarray], focal_px: float
                     ) -> np.ndarray:
    """Return each point's distance (px) from its chain's line once corrected with kappa1."""
    out = []
    for chain in chains_norm:
        corrected = correct_points(chain, kappa1)
        centred = corrected - corrected.mean(axis=0)
        normal = np.linalg.svd(centred, full_matrices=False)[2][1]  # least-variance direction
        out.append(centred @ normal * focal_px)
    return np.concatenate(out)


def kappa1_from_chains(chains_px: list[np.ndarray], K: np.ndarray, robust_scale_px: float = 0.3,
                       kappa1_start: float = 0.0) -> LineEstimate:
    """
    Fit kappa1 that straightens every chain (px points), with a jackknife sigma over chains.

    Raises ValueError with fewer than three chains: the jackknife needs them, and one or two
    lines cannot tell distortion from a curved edge.
    """
    if len(chains_px) < 3:
        raise ValueError(f'{len(chains_px)} straight edge chains found, 3 needed')
    chains = [norm_from_px(c, K) for c in chains_px]
    f = float(K[0, 0])

    def solve(subset):
        def residuals(k):
            return _straightness_px(k[0], subset, f)

        first = least_squares(residuals, [kappa1_start], loss='soft_l1',
                              f_scale=robust_scale_px, x_scale=[0.01])
        sigma_px = 1.4826 * float(np.median(np.abs(first.fun)))
        return float(least_squares(residuals, first.x, loss='cauchy',
                                   f_scale=max(CAUCHY_SIGMAS * sigma_px, CAUCHY_FLOOR_PX),
                                   x_scale=[0.01]).x[0])

    kappa1 = solve(chains)
    leave_one_out = np.array([solve(chains[:i] + chains[i + 1:]) for i in range(len(chains))])
    n = len(chains)
    std = float(np.sqrt((n - 1) / n * np.sum((leave_one_out - leave_one_out.mean())**2)))
    residuals = _straightness_px(kappa1, chains, f)
    return LineEstimate(kappa1, std, n, len(residuals), float(np.sqrt(np.mean(residuals**2))))


def kappa1_from_lines(images: list[np.ndarray], K: np.ndarray, min_chain_px: float = 300.0
                      ) -> LineEstimate:
    """Estimate kappa1 from the straight edges of ``images`` (8-bit gray, one camera)."""
    chains = [points for gray in images
              for points in edge_points(gray, link_segments(line_segments(gray), min_chain_px))]
    return kappa1_from_chains([c for c in chains if len(c) >= 3], K)
