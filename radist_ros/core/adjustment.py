"""
Self-calibrating adjustment of a window: poses, tie points and kappa1 together.

The linear trends (:mod:`radist_ros.core.estimation`) read kappa1 off phi and b_z with Duan's
vertical-pair formulas. This adjustment states the same two references as priors of a bundle
adjustment instead, so no vertical-pair approximation is left and tilted frames (fixed-wing
strips pitched 5-15 deg) are exact:

- **reprojection**: every keypoint of every keyframe of a track (tie points of two or more
  keyframes, linked through the keypoint indices of consecutive pairs and the pipeline's skip
  matches), in the aligned photogrammetric frame (normalized, y up, camera looking along -z).
  The observation is corrected with the paper's model, ``x_ideal = x_dist (1 + kappa1
  r_dist^2)`` (:data:`radist_ros.core.conventions.CONVENTIONS`), and the error is carried
  back to the distorted image (px, ``focal_px``); gross errors are trimmed and the rest
  weighted by their robust sigma;
- **phi reference**: the relative phi of consecutive keyframes equals the pose topic's (when the
  attitude check accepted it) or zero (straight flight), with ``phi_sigma_rad`` per pair - the
  phi trend's reference;
- **level flight**: camera heights lie on a straight line along the strip (level flight or a
  steady climb; the line's two coefficients are free, so the first camera's tilt is a
  nuisance as in the b_z trend), with ``height_sigma_rel`` of the height - the b_z trend's.

Without these priors a straight nadir strip is a critical configuration (kappa1 trades for a
dome, docs/facts.md). The gauge: each strip's first keyframe is fixed (identity, origin) and
its second keyframe's along-track position is held by a soft prior (the model scale).

Parallel strips of a survey that the pipeline matched across (side matches,
:class:`~radist_ros.core.records.SideMatch`) are one **block**: their tracks join across
the strips, every strip after the first is brought into the first one's frame (a similarity
on the points they share) and its first keyframe freed, so one gauge holds the block; the
focal is adjusted too (:data:`BLOCK_FOCAL_SIGMA_REL`). The side overlap sees the same ground
at other image radii from other strips, which a single strip cannot.

Solved with scipy's ``least_squares`` on the poses and kappa1 alone (variable projection):
each evaluation places every tie point where its rays meet best (a closed form), so the
unknowns are six per keyframe, not three more per point; its Jacobian is in closed form
through the intersection (:meth:`_Problem.linearize`). The full problem with the points as
unknowns (trust-region reflective, sparse finite-difference Jacobian) did not converge in
3000 evaluations on a six-keyframe strip; this one converges in seconds
(docs/benchmarks.md); GTSAM with the points as unknowns was as accurate with the same tie
points and no faster (docs/benchmarks.md, solvers). Tracks far off at the start are trimmed
(:data:`START_GROSS_ERROR_PX`); a first robust solve (soft-L1) finds the other gross errors, then
Levenberg-Marquardt on the trimmed, weighted observations, reweighted by the same loss
(iteratively reweighted least squares, :data:`ROBUST_SIGMAS`), every solve on the problem's
normal form (:class:`_NormalForm`, :class:`_RobustNormalForm`: the same steps from ``J^T J``,
not a QR or an SVD of the tall Jacobian); kappa1's standard deviation
comes from the Jacobian at the solution, scaled by the reduced chi-square when above one. A
fixed focal's uncertainty is carried into the corner's sigma by the solution's sensitivity to
it (:meth:`AdjustmentResult.corner_px`).
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

from .chaining import StripState
from .conventions import phi_of_rotations
from .lens_models import Division, Hyperbolic, Kappa
from .orientation import GROSS_ERROR_SIGMAS
from .records import PairData

MIN_TRACKS = 30
# points two chains must share through side matches to be adjusted in one frame
MIN_SIDE_POINTS = 20
# A block of strips tied by side matches is adjusted with its focal (this prior sigma about
# CameraInfo's) and up to this many tie points. On Brighton Beach's three strips (DJI
# Phantom 3, focal 936 px from the EXIF and a sensor-width table) the block gives 1103 px
# (COLMAP's block 1123) and a corner of -17.5 +- 0.7 px against COLMAP's -17.7; with the
# focal fixed, -13.3 +- 0.9; with 1500 or 4000 tie points, -11.9 +- 1.3 and -9.0 +- 0.8, far
# outside their sigmas (scripts/bench_block.py, docs/benchmarks.md: the sigma does not
# cover the choice of tie points). A single strip keeps both as they were: its focal is not
# determined (Seneca C: 1130 px and +14.9 px against +19.4)
BLOCK_FOCAL_SIGMA_REL = 0.3
MAX_BLOCK_TRACKS = 15000
MAX_TRACKS = 1500
# a relative cost change of 1e-5 moves kappa1 by less than 1e-3 of itself (simulated strip)
FTOL = 1e-5
# the robust first solve only has to get near enough to tell the gross errors: a limit on
# its evaluations keeps it to seconds
ROBUST_EVALUATIONS = 30
MAX_EVALUATIONS = 100  # per unknown
# a normal form's B^T B may be this negative (relative to its largest eigenvalue: the rounding
# of J^T J - g g^T / c^2) and still be clipped to semi-definite (_RobustNormalForm)
INDEFINITE_TOLERANCE = 1e-9
# no observation within this many robust scales (px) is trimmed, whatever sigma says; on
# Brighton's block it lets in a few errors of 5-12 sigma that move the corner by pixels
# (docs/benchmarks.md, eleventh session)
TRIM_FLOOR_SCALES = 3.0
BLOCK_ENTRIES = 4_000_000  # a Jacobian with more entries is assembled in blocks (32 MB dense)
TRIM_ROUNDS = 2  # solve, trim gross errors and reweight, twice; then the final solve
# the first least-squares solve's errors also set weights of a soft-L1 loss at this many sigmas
# for the final solve (one step of iteratively reweighted least squares): errors between 3
# sigma and the trim count less. On the 9-keyframe windows of the realistic block the corner
# error went from 3.9 to 3.1 % (median; worst 12.3 to 10.2 %) at the same time per window
# (docs/benchmarks.md, twelfth session)
ROBUST_SIGMAS = 3.0
# a track with an observation this far off at the start (the chained pairs) is trimmed before
# the robust solve: on simulated tilted strips and the real ones 90 % of the observations start
# within 1 px and 1-2 % beyond 20 px, most beyond 100 px (tracks merged through a false
# match). Left in, the soft-L1 solve spent its evaluations on them without converging (not in
# 200 either): two simulated 14-photo strips took 7-8 s each against 2-2.5 s. The whole track
# goes: trimming only its far observations kept the rest of a merged track, and a 0 px strip
# came out at 2.7 +- 0.3 px (0.2 +- 0.5 px with the tracks dropped)
START_GROSS_ERROR_PX = 20.0
# ... and in a block (side matches, all its tie points) so is a track whose point, where its
# rays meet at the start, lies behind a camera that sees it (depth below this, model units:
# heights are about 1): a false match, whose rays meet with zero residual however the poses
# move. On Brighton Beach's three-strip block 106 such tracks of 12759 (most also beyond
# 20 px) moved the corner from -17.5 to -8.4 px (reference -17.7). Not on a single strip at
# its 1500 tie points: there it trimmed one two-view track of the real panel (Seneca B),
# which moved that corner by half its sigma, 18.4 to 18.1 +- 0.6 px against the reference's
# 19.4, and nothing on the simulated blocks (docs/benchmarks.md)
MIN_DEPTH = 1e-3
# the scale gauge (second keyframe's along-track position), model units: kappa1 does not
# depend on the scale, so a soft gauge is enough and keeps the problem well conditioned
SCALE_GAUGE_SIGMA = 1e-3
RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))
# a prior's variance factor is estimated from its residuals only when they keep at least this
# many degrees of freedom (its redundancy; below, the prior alone decides its residuals)
MIN_VARIANCE_REDUNDANCY = 1.0
# the level-flight sigma as the images show it ends its estimate within this relative change,
# and goes no lower than this fraction of the height (1 cm at 100 m: no flight is levelled
# better; a simulated one is exactly level, and its estimate would shrink without end)
LEVEL_FLIGHT_TOLERANCE = 0.1
LEVEL_FLIGHT_FLOOR_REL = 1e-4
LEVEL_FLIGHT_ROUNDS = 4  # the model comparison's re-solves for it
BIC_TIE = 2.0  # models nearer than this in BIC are tied (compare_models)
CAMERA_PARAMS = 6  # rotation vector (rad) and centre (model units)
FD_STEP = float(np.sqrt(np.finfo(float).eps))  # relative forward-difference step (scipy's)
FOCAL_STEP = 1e-5  # ln(focal), central differences of the residuals (a focal sensitivity)
# the correction models the adjustment fits (radial, ideal from distorted: they map each
# observation in closed form), with the number of coefficients each frees
MODELS = {'kappa1': (Kappa, 1), 'kappa1+kappa2': (Kappa, 2), 'hyperbolic': (Hyperbolic, 2),
          'division': (Division, 2)}


@dataclass(frozen=True)
class AdjustmentResult:
    """
    kappa1 (paper convention, on top of the points as imaged) with its standard deviation.

    ``model`` names the correction fitted (:data:`MODELS`); ``coefficients`` are its own, the
    first of which is ``kappa1`` for the kappa models (for the others, their first term). The
    default is the paper's model, ``x_ideal = x_dist (1 + kappa1 r^2)``. ``chi2`` is the
    weighted sum of squares (observations and priors) of the final solve, which
    :func:`compare_models` compares.

    ``rms_px`` is the reprojection RMS of the inliers; ``chi2_red`` the reduced chi-square
    with the observation sigma ``sigma_px`` (robust, from the first solve); ``phi_prior_rms``
    and ``height_prior_rms`` the priors' RMS residuals in their own sigmas (about 1 when the
    flight was as straight and level as assumed).
    """

    kappa1: float
    kappa1_std: float
    model: str
    coefficients: tuple[float, ...]
    chi2: float
    cameras: int
    tracks: int
    observations: int
    rms_px: float
    sigma_px: float
    chi2_red: float
    phi_prior_rms: float
    height_prior_rms: float
    converged: bool
    weight: np.ndarray  # per observation: 1 / sigma_px x the robust factor, 0 trimmed
    # of the coefficients and, when it was adjusted, ln(focal), scaled as kappa1_std is
    covariance: np.ndarray
    focal_px: float  # as adjusted (the given one when fixed)
    # d coefficients / d ln(focal) of the solution with the focal fixed (empty when adjusted)
    focal_sensitivity: np.ndarray
    x: np.ndarray  # the solution, laid out as :class:`_Problem` has it (a later solve's start)
    joined_strips: int = 0  # strips adjusted as blocks through side matches (0: none)
    # the level-flight prior's variance factor as the images show it (Helmert's estimate: its
    # residuals' sum of squares in sigmas over their redundancy); NaN with too little redundancy
    height_variance_factor: float = float('nan')

    def level_flight_sigma(self, sigma_rel: float) -> float:
        """
        Return the level-flight sigma (fraction of the height) this solve's images show.

        Helmert's variance-component estimate: ``sigma_rel``, the sigma this solve had, scaled
        by the square root of :attr:`height_variance_factor`, no lower than
        :data:`LEVEL_FLIGHT_FLOOR_REL`; ``sigma_rel`` itself when the prior has too little
        redundancy to be estimated. The stated 1 % is an allowance, not a measurement: on
        simulated flights levelled to 0.01 % the corner came out within 0.7 % / 2.7 % (median
        / 90th) with it, as its sigma said, and within 0.04 % / 0.12 % at the sigma the images
        show (docs/benchmarks.md).
        """
        if not np.isfinite(self.height_variance_factor):
            return sigma_rel
        return max(sigma_rel * float(np.sqrt(self.height_variance_factor)),
                   LEVEL_FLIGHT_FLOOR_REL)

    @property
    def bic(self) -> float:
        """Bayesian information criterion, ``chi2 + k ln N`` (N observation coordinates)."""
        return self.chi2 + len(self.coefficients) * float(np.log(max(2 * self.observations, 2)))

    def corner_px(self, radius_norm: float, focal_px: float, focal_sigma_rel: float = 0.0
                  ) -> tuple[float, float]:
        """
        Return the correction at ``radius_norm`` and its sigma (px).

        The correction ``r_ideal - r_dist`` (px, + = barrel) at the distorted radius
        ``radius_norm`` and its standard deviation from the coefficients' covariance (the
        coefficients of a two-term model correlate strongly: their corner is far better
        determined than either). With the focal fixed, ``focal_sigma_rel`` (its relative
        sigma) is *considered*: the coefficients as they would move with the focal
        (:attr:`focal_sensitivity`) and the pixels per normalized unit, in the sigma, not in
        the value (a consider covariance; one strip hardly determines its focal).
        """
        model, n = MODELS[self.model][0], len(self.coefficients)
        covariance = self.covariance
        if focal_sigma_rel > 0 and len(self.focal_sensitivity):
            moves = np.append(self.focal_sensitivity, 1.0)
            covariance = np.pad(covariance, (0, 1)) + focal_sigma_rel**2 * np.outer(moves, moves)
        radius_px = radius_norm * focal_px  # the corner in pixels, whatever the focal

        def corner(values):
            focal = self.focal_px * (np.exp(values[n]) if len(values) > n else 1.0)
            factor, _ = model(*values[:n]).scale(np.array((radius_px / focal)**2))
            return float((factor - 1.0) * radius_px)

        values = np.concatenate([self.coefficients, np.zeros(len(covariance) - n)])
        value = corner(values)
        gradient = np.array([(corner(values + step) - value) / step[i]
                             for i, step in enumerate(np.eye(len(values)) * 1e-7)])
        return value, float(np.sqrt(max(gradient @ covariance @ gradient, 0.0)))


def coefficients_for_focal(coefficients: tuple[float, ...], focal_px: float,
                           new_focal_px: float) -> tuple[float, ...]:
    """
    Re-express a model's coefficients for coordinates normalized by ``new_focal_px``.

    Every model of :data:`MODELS` depends on the radius through ``r^2`` alone, its
    coefficient i (from 1) multiplying ``r^(2i)``, so scaling coefficient i by
    ``(new_focal_px / focal_px)^(2i)`` keeps the profile in pixels.
    """
    ratio = new_focal_px / focal_px
    return tuple(float(c) * ratio**(2 * i) for i, c in enumerate(coefficients, start=1))


@dataclass
class _Chain:
    """Consecutive pairs of one strip: keyframe stamps, initial poses, the priors' inputs."""

    stamps: list[int]
    rotations: list[np.ndarray]
    centres: list[np.ndarray]
    pose_phi: list[float | None]  # per pair: the pose topic's relative phi (rad)


def _chains(pairs: list[PairData]) -> list[tuple[_Chain, list[PairData]]]:
    """
    Split the window into runs of consecutive pairs of one strip.

    Split the window into runs of consecutive pairs of one strip, chained from their first
    keyframe (:class:`~radist_ros.core.chaining.StripState`).
    """
    runs: list[list[PairData]] = []
    for pair in pairs:
        if runs and runs[-1][-1].strip_id == pair.strip_id and \
                runs[-1][-1].stamp_right_ns == pair.stamp_left_ns:
            runs[-1].append(pair)
        else:
            runs.append([pair])
    chains = []
    for run in runs:
        state = StripState.start()
        chain = _Chain([run[0].stamp_left_ns], [state.rotation], [state.centre], [])
        for pair in run:
            state.advance(pair)
            chain.stamps.append(pair.stamp_right_ns)
            chain.rotations.append(state.rotation)
            chain.centres.append(state.centre)
            chain.pose_phi.append(pair.pose_angles[0] if pair.pose_angles else None)
        chains.append((chain, run))
    return chains


def _edges(run: list[PairData], first_camera: int) -> list[tuple]:
    """
    Return the matches of a run as edges: (camera a, camera b, keypoints a, b, xy a, b).

    The matches of consecutive pairs and the skip matches of a pair (the keyframe before its
    left one with its right one, :class:`~radist_ros.core.records.PairData`).
    """
    edges = []
    for k, pair in enumerate(run):
        cam = first_camera + k
        edges.append((cam, cam + 1, pair.idx_left, pair.idx_right, pair.left, pair.right))
        if k > 0 and pair.skip_idx_left is not None:
            edges.append((cam - 1, cam + 1, pair.skip_idx_left, pair.skip_idx_right,
                          pair.skip_left, pair.skip_right))
    return edges


def _tracks(edges: list[tuple]):
    """
    Tie points of a window's matches (:func:`_edges`): camera, track, xy, keypoint per observation.

    A node is a keypoint of a keyframe (keypoint indices are unique per keyframe); edges are
    matches. A track is a connected component (scipy's ``connected_components``); one that
    holds two keypoints of the same keyframe is a false match somewhere and is left out.
    """
    if not edges or not sum(len(e[2]) for e in edges):
        return np.empty(0, int), np.empty(0, int), np.empty((0, 2)), np.empty(0, int)
    end_cam = np.concatenate([np.repeat([[a, b]], len(ia), axis=0)
                              for a, b, ia, _, _, _ in edges]).ravel()
    end_keypoint = np.concatenate([np.column_stack([ia, ib]).astype(np.int64)
                                   for _, _, ia, ib, _, _ in edges]).ravel()
    ends_xy = np.concatenate([np.stack([xa, xb], axis=1) for _, _, _, _, xa, xb in edges])
    # a node is a (keyframe, keypoint), numbered in the order it first appears
    key = end_cam * (int(end_keypoint.max()) + 1) + end_keypoint
    _, first, node = np.unique(key, return_index=True, return_inverse=True)
    by_appearance = np.argsort(first)
    number = np.empty_like(by_appearance)
    number[by_appearance] = np.arange(len(first))
    edge_nodes = number[node].reshape(-1, 2)
    cams = end_cam[first[by_appearance]]
    keypoints = end_keypoint[first[by_appearance]]
    xy = ends_xy.reshape(-1, 2)[first[by_appearance]]
    n = len(xy)
    graph = coo_matrix((np.ones(len(edge_nodes)), (edge_nodes[:, 0], edge_nodes[:, 1])),
                       shape=(n, n))
    _, label = connected_components(graph, directed=False)
    # a component seeing one keyframe twice: drop it
    n_keyframes = int(cams.max()) + 1
    per_camera = np.unique(label * n_keyframes + cams) // n_keyframes
    size = np.bincount(label)
    distinct = np.bincount(per_camera, minlength=len(size))
    good = (distinct == size) & (size >= 2)
    keep = good[label]
    _, track = np.unique(label[keep], return_inverse=True)
    order = np.lexsort((cams[keep], track))
    return cams[keep][order], track[order], xy[keep][order], keypoints[keep][order]


def _intersect_rays(rotations: np.ndarray, centres: np.ndarray, cams: np.ndarray,
                    track: np.ndarray, ideal: np.ndarray, n_tracks: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Each track's point nearest (least squares) to the rays of all its observations.

    ``ideal`` are the observations after the distortion correction, in the photogrammetric
    frame (ray ``(x, y, -1)``); the point minimises the squared distances to the rays, a
    closed form of two or more views: ``X = (sum A_i)^-1 sum A_i C_i``, ``A_i = I - d_i d_i^T``.
    Returns the points, the unit rays ``d_i`` (model frame) and each track's ``sum A_i``.
    """
    rays = np.einsum('nij,nj->ni', rotations[cams],
                     np.column_stack([ideal, -np.ones(len(ideal))]))
    rays /= np.linalg.norm(rays, axis=1)[:, None]
    projector = (np.eye(3) - rays[:, :, None] * rays[:, None, :]).reshape(-1, 9)
    weighted = np.einsum('nij,nj->ni', projector.reshape(-1, 3, 3), centres[cams])
    # per-track sums (bincount is far faster than np.add.at)
    normal = np.stack([np.bincount(track, projector[:, k], n_tracks) for k in range(9)], 1)
    rhs = np.stack([np.bincount(track, weighted[:, k], n_tracks) for k in range(3)], 1)
    return np.linalg.solve(normal.reshape(-1, 3, 3), rhs[:, :, None])[:, :, 0], \
        rays, normal.reshape(-1, 3, 3)


def _side_edges(pairs: list[PairData], chains: list, first_cam: np.ndarray) -> list[tuple]:
    """Return the side matches of the window's keyframes as edges (:func:`_edges`)."""
    camera_of = {stamp: int(first) + j for (chain, _), first in zip(chains, first_cam)
                 for j, stamp in enumerate(chain.stamps)}
    edges = []
    for pair in pairs:
        for m in pair.side:
            a, b = camera_of.get(m.own_stamp_ns), camera_of.get(m.other_stamp_ns)
            if a is not None and b is not None and a != b:
                edges.append((a, b, m.idx_own, m.idx_other, m.own, m.other))
    return edges


def _similarity(src: np.ndarray, dst: np.ndarray, rounds: int = 3
                ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """
    Return ``(s, R, t, inlier)`` with ``dst ~ s R src + t`` (Umeyama's closed form, trimmed).

    Each round fits the inliers (scipy's ``align_vectors`` for the rotation) and keeps the
    points within three times their median distance.
    """
    keep = np.ones(len(src), bool)
    for _ in range(rounds):
        mean_src, mean_dst = src[keep].mean(axis=0), dst[keep].mean(axis=0)
        rotation = Rotation.align_vectors(dst[keep] - mean_dst, src[keep] - mean_src)[0]
        rot = rotation.as_matrix()
        turned = (src[keep] - mean_src) @ rot.T
        scale = float(np.sum(turned * (dst[keep] - mean_dst)) / np.sum(turned * turned))
        shift = mean_dst - scale * rot @ mean_src
        error = np.linalg.norm(dst - (scale * src @ rot.T + shift), axis=1)
        keep = error <= 3.0 * np.median(error[keep])
    return scale, rot, shift, keep


@dataclass(frozen=True)
class TiePoints:
    """
    A window's tie points and the poses its pairs chain to: what every solve of it shares.

    Built by :func:`tie_points` from the pairs alone; a window solved more than once (other
    priors, other models: :func:`radist_ros.core.window.refine_window` solves five to seven
    times) builds them once: each build took a fifth of a 9-keyframe window's solve time
    (docs/benchmarks.md, nineteenth session). No solve changes them.
    """

    chains: list[tuple[_Chain, list[PairData]]]  # runs of consecutive pairs (:func:`_chains`)
    first_cam: np.ndarray  # per chain, the index of its first camera
    R0: np.ndarray  # per camera, the starting rotation (photo frame -> model frame)
    C0: np.ndarray  # per camera, the starting centre (model units)
    root: list[int]  # per chain, the chain whose frame and gauge it is in (itself when alone)
    cams: np.ndarray  # per observation, its camera; sorted by track, then camera
    track: np.ndarray  # per observation, its track (0 .. n_tracks - 1)
    obs: np.ndarray  # per observation, the keypoint as imaged (normalized by CameraInfo's focal)
    n_tracks: int

    @property
    def n_cameras(self) -> int:
        return len(self.R0)

    @property
    def joined_strips(self) -> int:
        """Return how many strips side matches joined into blocks (0: none)."""
        return sum(self.root.count(c) for c in set(self.root) if self.root.count(c) > 1)


def tie_points(pairs: list[PairData], max_tracks: int = MAX_TRACKS) -> TiePoints:
    """
    Chain the window's strips, join those side matches tie, and link its tracks.

    At most ``max_tracks`` tracks (:func:`_keep_tracks`); a block keeps up to
    :data:`MAX_BLOCK_TRACKS`.
    """
    chains = _chains(pairs)
    sizes = [len(chain.stamps) for chain, _ in chains]
    first_cam = np.cumsum([0] + sizes)[:-1]
    R0 = np.array([r for chain, _ in chains for r in chain.rotations])
    C0 = np.array([c for chain, _ in chains for c in chain.centres])
    edges = [e for (_, run), first in zip(chains, first_cam) for e in _edges(run, first)]
    # parallel strips tied by side matches share one frame: the first one's
    root = list(range(len(chains)))
    chain_of = np.repeat(np.arange(len(sizes)), sizes)
    side = _side_edges(pairs, chains, first_cam)
    if side:
        _join_chains(R0, C0, root, edges, side, chain_of)
        edges += [e for e in side if root[chain_of[e[0]]] == root[chain_of[e[1]]]]
    if len(set(root)) < len(root):  # a block
        max_tracks = max(max_tracks, MAX_BLOCK_TRACKS)
    cams, track, obs, _ = _tracks(edges)
    n_tracks = int(track.max()) + 1 if len(track) else 0
    if n_tracks > max_tracks:
        keep = _keep_tracks(cams, track, n_tracks, len(R0), max_tracks)
        new_id = np.full(n_tracks, -1)
        new_id[keep] = np.arange(len(keep))
        mask = new_id[track] >= 0
        cams, obs, track, n_tracks = cams[mask], obs[mask], new_id[track[mask]], len(keep)
    return TiePoints(chains, first_cam, R0, C0, root, cams, track, obs, n_tracks)


def _join_chains(R0: np.ndarray, C0: np.ndarray, root: list[int], edges: list[tuple],
                 side: list[tuple], chain_of: np.ndarray) -> None:
    """
    Bring the chains that side matches tie into the frame of the earlier chain they tie to.

    Every chain is chained in its own frame (its first keyframe at the origin, its own
    scale). The points of a chain's own tracks, intersected at the chained poses, meet
    those of an earlier chain through the side matches; a similarity (scale, rotation,
    shift: :func:`_similarity`) on at least :data:`MIN_SIDE_POINTS` of them maps the one
    frame onto the other, and the chain's starting poses ``R0``, ``C0`` go with it (in
    place). ``root`` then says, per chain, whose frame (and gauge) it is in.
    """
    cams, track, xy, keypoint = _tracks(edges)
    if not len(track):
        return
    points = _intersect_rays(R0, C0, cams, track, xy, int(track.max()) + 1)[0]
    track_of = dict(zip(zip(cams.tolist(), keypoint.tolist()), track.tolist()))
    shared: dict[tuple[int, int], list[tuple[int, int]]] = {}  # (earlier, later) chain
    for a, b, idx_a, idx_b, _, _ in side:
        if chain_of[a] > chain_of[b]:
            a, b, idx_a, idx_b = b, a, idx_b, idx_a
        found = shared.setdefault((chain_of[a], chain_of[b]), [])
        for ka, kb in zip(idx_a.tolist(), idx_b.tolist()):
            ta, tb = track_of.get((a, ka)), track_of.get((b, kb))
            if ta is not None and tb is not None:
                found.append((ta, tb))
    to_root = {}  # chain -> (scale, rotation, shift) of its frame into its root's
    for (earlier, later), found in sorted(shared.items(), key=lambda s: (s[0][1], -len(s[1]))):
        if later in to_root or len(found) < MIN_SIDE_POINTS:
            continue
        scale_e, rot_e, shift_e = to_root.get(earlier, (1.0, np.eye(3), np.zeros(3)))
        ta, tb = np.array(found).T
        dst = scale_e * points[ta] @ rot_e.T + shift_e
        scale, rot, shift, inlier = _similarity(points[tb], dst)
        if inlier.sum() < MIN_SIDE_POINTS:
            continue
        to_root[later] = (scale, rot, shift)
        root[later] = root[earlier]
        cameras = chain_of == later
        R0[cameras] = rot @ R0[cameras]
        C0[cameras] = scale * C0[cameras] @ rot.T + shift


def _keep_tracks(cams: np.ndarray, track: np.ndarray, n_tracks: int, n_cameras: int,
                 max_tracks: int) -> np.ndarray:
    """
    Return the ids (sorted) of ``max_tracks`` tracks, an equal share starting at every keyframe.

    Keep at most ``max_tracks`` tracks: the solve time grows with the points while kappa1's
    precision saturates (on the simulated strips, 1000 to 1500 of them). Taken in turns
    over the keyframes a track starts at, the longest first at each (they tie three
    keyframes together), so every keyframe keeps its share. Taking the longest tracks of
    the whole window first left the last keyframe of a 14-photo strip one observation:
    a camera the images no longer held, which the robust solve sent spinning and
    Levenberg-Marquardt then chased for 800 iterations (40 s).
    """
    length = np.bincount(track, minlength=n_tracks)
    first = np.full(n_tracks, n_cameras)
    np.minimum.at(first, track, cams)
    by_camera = np.lexsort((-length, first))  # per first keyframe, the longest first
    starts = np.searchsorted(first[by_camera], first[by_camera], side='left')
    turn = np.empty(n_tracks, int)
    turn[by_camera] = np.arange(n_tracks) - starts  # a track's place at its first keyframe
    return np.sort(np.lexsort((first, -length, turn))[:max_tracks])


class _Problem:
    """
    Unknowns and residuals of one window.

    The layout of the parameter vector is ``[model coefficients, (focal: ln(f / focal_px)),
    per chain: (camera 0 or 1..n: rotvec, centre), (line a, c)]``; a chain's camera 0 is fixed
    (the gauge) unless side matches put the chain in an earlier one's frame (a block,
    :func:`_join_chains`), and the focal is an unknown only with a ``focal_sigma_rel`` prior or
    in a block (:data:`BLOCK_FOCAL_SIGMA_REL`). The tie points are not unknowns: every
    evaluation places them (:func:`_intersect_rays`). ``pairs`` may be their
    :class:`TiePoints` already built (then ``max_tracks`` is theirs).
    """

    def __init__(self, pairs: list[PairData] | TiePoints, focal_px: float,
                 phi_sigma_rad: float, use_pose_phi: bool, height_sigma_rel: float, model: str,
                 max_tracks: int, focal_sigma_rel: float = 0.0):
        ties = pairs if isinstance(pairs, TiePoints) else tie_points(pairs, max_tracks)
        self.focal_px, self.phi_sigma, self.height_sigma = focal_px, phi_sigma_rad, \
            height_sigma_rel
        self.use_pose_phi = use_pose_phi
        self.model = model
        self.model_class, self.n_dist = MODELS[model]
        self.chains, self.first_cam, self.R0, self.C0 = ties.chains, ties.first_cam, ties.R0, \
            ties.C0
        self.root, self.joined_strips, self.n_cameras = ties.root, ties.joined_strips, \
            ties.n_cameras
        self.cams, self.track, self.obs, self.n_tracks = ties.cams, ties.track, ties.obs, \
            ties.n_tracks
        sizes = [len(chain.stamps) for chain, _ in self.chains]
        if self.joined_strips:  # a block: the tilts between its photos hold the focal
            focal_sigma_rel = max(focal_sigma_rel, BLOCK_FOCAL_SIGMA_REL)
        self.focal_sigma = focal_sigma_rel
        self.n_intrinsic = self.n_dist + (1 if focal_sigma_rel > 0 else 0)
        self.cam_offset, self.line_offset = [], []  # per chain: camera j at offset + 6 j
        index = self.n_intrinsic
        self.camera_column = np.full(self.n_cameras, -1)  # -1: a block's first camera, fixed
        for c, (first, n) in enumerate(zip(self.first_cam, sizes)):
            j0 = 1 if self.root[c] == c else 0  # the camera that holds the block's gauge
            self.cam_offset.append(index - CAMERA_PARAMS * j0)
            j = np.arange(j0, n)
            self.camera_column[first + j] = self.cam_offset[-1] + CAMERA_PARAMS * j
            index += CAMERA_PARAMS * (n - j0)
            self.line_offset.append(index)
            index += 2
        self.n_params = index
        self.weight = np.ones(len(self.obs))  # 1 / sigma_px, 0 for trimmed observations
        # which prior each prior residual belongs to, in the order residuals() appends them
        self.prior_group = np.concatenate([
            ['phi'] * (n - 1) + ['height'] * n + (['gauge'] if self.root[c] == c else [])
            for c, n in enumerate(sizes)] + [['focal'] * (self.n_intrinsic - self.n_dist)])
        self._blocks = self._camera_blocks()
        self._groups: _TrackGroups | None = None  # built at the first block Jacobian
        # the last evaluation (x, weights, residuals, intermediates): least_squares asks for the
        # Jacobian at the point it just evaluated
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray, _Evaluation] | None = None

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Differentiate :meth:`residuals` at ``x`` (see :meth:`linearize`)."""
        return self.linearize(x)[0]

    def linearize(self, x: np.ndarray, in_blocks: bool = False
                  ) -> tuple['np.ndarray | _BlockJacobian', np.ndarray]:
        """
        Return the Jacobian of :meth:`residuals` at ``x`` and the residuals themselves.

        The camera columns in closed form, through the tie points' intersection (each point
        moves with every ray of its track, ``dX = N^-1 sum (dA_i (C_i - X) + A_i dC_i)``) and
        the rotations' right Jacobians; the few intrinsic columns (coefficients, focal) move
        every residual and are forward differences. Three to four times faster than the
        grouped forward differences of every column it replaced (a 6- and a 40-keyframe
        window: 17 against 51 ms, 26 against 95 ms), and agrees with central differences
        (test/core/test_adjustment.py). With ``in_blocks``, a Jacobian of more than
        :data:`BLOCK_ENTRIES` entries comes as a :class:`_BlockJacobian`: a row depends on
        the cameras of its track only, and a 10-strip flight's adjustment (its 40 keyframes,
        229 unknowns, 59600 rows, 8 % of the entries nonzero) took two thirds of its replay
        with the dense one, filled and multiplied at every step.
        """
        last = self._last
        if last is not None and last[1] is self.weight and np.array_equal(last[0], x):
            f0, ev = last[2], last[3]
        else:
            f0, ev = self._evaluate(x)
        n_rows, n_rep = len(f0), 2 * len(self.obs)
        intrinsic = np.empty((n_rows, self.n_intrinsic))
        for col in range(self.n_intrinsic):
            step = FD_STEP * max(1.0, abs(x[col]))
            moved = x.copy()
            moved[col] += step
            intrinsic[:, col] = (self._evaluate(moved)[0] - f0) / step
        blocks = self._reprojection_blocks(ev).reshape(-1)
        prior = np.zeros((n_rows - n_rep, len(x)))
        self._prior_jacobian(x, ev, prior)  # not its intrinsic columns: those are above
        prior[:, :self.n_intrinsic] = intrinsic[n_rep:]
        if in_blocks and n_rows * len(x) > BLOCK_ENTRIES:
            if self._groups is None:
                self._groups = _TrackGroups(self)
            return _BlockJacobian(self._groups, self._groups.fill(intrinsic[:n_rep], blocks),
                                  prior), f0
        jac = np.zeros((n_rows, len(x)))
        jac[:n_rep, :self.n_intrinsic] = intrinsic[:n_rep]
        jac.reshape(-1)[self._blocks[3]] = blocks  # a view: C-ordered zeros
        jac[n_rep:] = prior
        return jac, f0

    def focal_column(self, x: np.ndarray) -> np.ndarray:
        """Return the residuals' derivative by ln(focal) at ``x``, the focal fixed (central)."""
        return (self._evaluate(x, FOCAL_STEP)[0] - self._evaluate(x, -FOCAL_STEP)[0]) \
            / (2.0 * FOCAL_STEP)

    def _reprojection_blocks(self, ev: '_Evaluation') -> np.ndarray:
        """
        Return the reprojection rows' camera blocks (see :meth:`linearize`).

        One 2 x 6 block per observation and camera of its track, laid out by
        :meth:`_camera_blocks`.
        """
        cams, eye = self.cams, np.eye(3)
        right_per_camera = _right_jacobians(ev.rotvecs)
        # gathered from the transposed view, so contiguous: a product with the view itself (a
        # stack of strided 3 x 3 matrices) takes three times as long
        rot_t = np.swapaxes(ev.rotations, 1, 2)[cams]
        right = right_per_camera[cams]
        d = ev.rays
        projector = eye - d[:, :, None] * d[:, None, :]
        # the unit ray's change with the camera's rotation, then the projector's applied to
        # the camera's offset from its point. The ray d = R r / |r| moves by
        # -(I - d d^T) R [r]x J / |r| = -[d]x R J: R [r]x = [R r]x R, and (I - d d^T) [d]x = [d]x
        d_ray = -_hat(d) @ (ev.rotations @ right_per_camera)[cams]
        offset = ev.centres[cams] - ev.points[self.track]
        along = np.sum(d * offset, axis=1)
        d_projected = -(along[:, None, None] * eye + d[:, :, None] * offset[:, None, :]) @ d_ray
        point_of = np.concatenate([d_projected, projector], axis=2)  # N dX / d(rotvec, C)
        local = ev.local
        z = local[:, 2]
        d_pi = np.zeros((len(d), 2, 3))
        d_pi[:, 0, 0] = d_pi[:, 1, 1] = -1.0 / z
        d_pi[:, :, 2] = local[:, :2] / z[:, None]**2
        radial = ev.radial_dir
        outer = radial[:, :, None] * radial[:, None, :]
        back = outer / ev.stretch[:, None, None] + (np.eye(2) - outer) / ev.factor[:, None, None]
        to_residual = -ev.scale[:, None, None] * back @ d_pi  # d residual / d local
        through_point = to_residual @ rot_t @ np.linalg.inv(ev.normal)[self.track]
        own = to_residual @ np.concatenate([_hat(local) @ right, -rot_t], axis=2)
        k, j, same, _ = self._blocks
        values = through_point[k] @ point_of[j]
        values[same] += own[k[same]]
        return values

    def _camera_blocks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Lay out the reprojection rows' camera blocks: fixed by the tracks, so computed once.

        Observation k's two rows depend on the camera of every observation j of its track
        (:func:`_pairs_in_track`), a fixed camera's excepted. Returns k, j, the blocks where
        k == j (the observation's own camera), and each block's 2 x 6 entries as indices into
        the row-major Jacobian (one flat assignment: a quarter of the time of a 3-D index).
        """
        k, j = _pairs_in_track(self.track, self.n_tracks)
        free = self.camera_column[self.cams[j]] >= 0
        k, j = k[free], j[free]
        rows = 2 * k[:, None] + np.arange(2)
        cols = self.camera_column[self.cams[j]][:, None] + np.arange(CAMERA_PARAMS)
        flat = (rows[:, :, None] * self.n_params + cols[:, None, :]).ravel()
        return k, j, np.flatnonzero(k == j), flat

    def _prior_jacobian(self, x: np.ndarray, ev: '_Evaluation', jac: np.ndarray) -> None:
        """
        Fill the priors' rows of ``jac`` (one per prior, from its row 0).

        Phi of consecutive rotations, heights on a line, the gauge; their intrinsic columns
        (a focal prior's) are :meth:`linearize`'s.
        """
        right = _right_jacobians(ev.rotvecs)
        row = 0
        for (chain, _), line, first in zip(self.chains, self.line_offset, self.first_cam):
            n = len(chain.stamps)
            cameras = first + np.arange(n)
            relative = np.swapaxes(ev.rotations[cameras[:-1]], 1, 2) @ ev.rotations[cameras[1:]]
            r02, r22 = relative[:, 0, 2], relative[:, 2, 2]
            g02, g22 = -r22 / (r02**2 + r22**2), r02 / (r02**2 + r22**2)
            # d phi / d(right perturbation of the later rotation), (left of the earlier one)
            later = np.column_stack([-(g02 * relative[:, 0, 1] + g22 * relative[:, 2, 1]),
                                     g02 * relative[:, 0, 0] + g22 * relative[:, 2, 0],
                                     np.zeros(n - 1)])
            earlier = np.column_stack([-g22 * relative[:, 1, 2],
                                       -g02 * relative[:, 2, 2] + g22 * relative[:, 0, 2],
                                       g02 * relative[:, 1, 2]])
            for i in range(n - 1):
                for camera, grad in ((cameras[i], earlier[i]), (cameras[i + 1], later[i])):
                    col = self.camera_column[camera]
                    if col >= 0:
                        jac[row + i, col:col + 3] = grad @ right[camera] / self.phi_sigma
            row += n - 1
            slope = x[line + 1]
            for i, camera in enumerate(cameras):
                col = self.camera_column[camera]
                if col >= 0:
                    jac[row + i, col + 3] = -slope / self.height_sigma
                    jac[row + i, col + 5] = 1.0 / self.height_sigma
                jac[row + i, line] = -1.0 / self.height_sigma
                jac[row + i, line + 1] = -ev.centres[camera, 0] / self.height_sigma
            row += n
            if self.camera_column[first] < 0:
                jac[row, self.camera_column[first + 1] + 3] = 1.0 / SCALE_GAUGE_SIGMA
                row += 1

    def initial(self, kappa1: float) -> np.ndarray:
        x = np.zeros(self.n_params)
        x[0] = kappa1
        free = self.camera_column >= 0
        x[self.camera_column[free][:, None] + 3 + np.arange(3)] = self.C0[free]
        for first, (chain, _), line_offset in zip(self.first_cam, self.chains, self.line_offset):
            centres = self.C0[first:first + len(chain.stamps)]
            x[line_offset:line_offset + 2] = np.polyfit(centres[:, 0], centres[:, 2], 1)[::-1] \
                if len(centres) > 1 else (0.0, 0.0)
        return x

    def started_from(self, start: AdjustmentResult) -> np.ndarray:
        """
        Return the unknowns of ``start`` in this problem's layout.

        Its poses and focal as they are; its first coefficient as this model's first (negated
        for the division model, whose ``l1`` is ``-kappa1`` to first order: see
        :data:`MODELS`), the second (when this model has one) from ``start`` when it is of
        the same model, else zero.
        """
        given = len(start.coefficients)
        if len(start.x) - given != self.n_params - self.n_dist:
            raise ValueError('start is a solution of another window or focal setting')
        coefficients = np.zeros(self.n_dist)
        if start.model == self.model:
            coefficients[:] = start.coefficients
        else:
            first = start.kappa1 if MODELS[start.model][0] is not Division else -start.kappa1
            coefficients[0] = -first if self.model_class is Division else first
        return np.concatenate([coefficients, start.x[given:]])

    def poses(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the rotations (photo frame -> model frame), centres and rotation vectors.

        Every camera's rotation is its initial one times ``exp(rotvec)`` (zero for a block's
        fixed first camera).
        """
        rotvecs = np.zeros((self.n_cameras, 3))
        centres = self.C0.copy()
        free = self.camera_column >= 0
        block = x[self.camera_column[free][:, None] + np.arange(CAMERA_PARAMS)]
        rotvecs[free], centres[free] = block[:, :3], block[:, 3:]
        rotations = self.R0 @ Rotation.from_rotvec(rotvecs).as_matrix()
        return rotations, centres, rotvecs

    def residuals(self, x: np.ndarray) -> np.ndarray:
        out, evaluation = self._evaluate(x)
        self._last = (x.copy(), self.weight, out, evaluation)
        return out

    def _evaluate(self, x: np.ndarray, fixed_focal_log: float = 0.0
                  ) -> tuple[np.ndarray, '_Evaluation']:
        """
        Return the residuals (reprojection, px x weight; then the priors) and intermediates.

        ``fixed_focal_log`` moves a fixed focal (ln of its ratio to ``focal_px``) for
        :meth:`focal_column`.
        """
        rotations, centres, rotvecs = self.poses(x)
        focal_log = x[self.n_dist] if self.n_intrinsic > self.n_dist else fixed_focal_log
        obs = self.obs * np.exp(-focal_log)  # normalized by the adjusted focal
        r2 = np.sum(obs**2, axis=1)
        factor, stretch = self.model_class(*x[:self.n_dist]).scale(r2)
        ideal = obs * factor[:, None]
        points, rays, normal = _intersect_rays(rotations, centres, self.cams, self.track,
                                               ideal, self.n_tracks)
        local = np.einsum('nji,nj->ni', rotations[self.cams],
                          points[self.track] - centres[self.cams])
        predicted = -local[:, :2] / local[:, 2:3]
        # back to the image as distorted: the correction stretches an error radially by
        # d r_ideal / d r_dist and tangentially by the factor itself. Left in the corrected
        # frame, the residuals would shrink with kappa1 and pull it towards zero (-20 % on a
        # simulated strip with 0.3 px of noise)
        error = ideal - predicted
        radial_dir = obs / np.maximum(np.sqrt(r2), 1e-12)[:, None]
        radial = np.sum(error * radial_dir, axis=1)
        tangential = error - radial[:, None] * radial_dir
        error = radial[:, None] * radial_dir / stretch[:, None] + tangential / factor[:, None]
        scale = self.focal_px * np.exp(focal_log) * self.weight
        reprojection = (error * scale[:, None]).ravel()
        priors = []
        for (chain, _), line_offset, first in zip(self.chains, self.line_offset,
                                                  self.first_cam):
            n = len(chain.stamps)
            relative = np.swapaxes(rotations[first:first + n - 1], 1, 2) @ \
                rotations[first + 1:first + n]
            phi = phi_of_rotations(relative)
            reference = np.array([p if self.use_pose_phi and p is not None else 0.0
                                  for p in chain.pose_phi])
            priors.extend((phi - reference) / self.phi_sigma)
            a, c = x[line_offset:line_offset + 2]
            heights = centres[first:first + n, 2]
            along = centres[first:first + n, 0]
            priors.extend((heights - a - c * along) / self.height_sigma)
            if self.camera_column[first] < 0:  # the block's gauge
                priors.append((centres[first + 1, 0] - self.C0[first + 1, 0])
                              / SCALE_GAUGE_SIGMA)
        if self.n_intrinsic > self.n_dist:
            priors.append(focal_log / self.focal_sigma)
        out = np.concatenate([reprojection, priors])
        evaluation = _Evaluation(rotations, centres, rotvecs, points, rays, normal, local,
                                 radial_dir, factor, stretch, scale)
        return out, evaluation


class _TrackGroups:
    """
    The tracks of a problem grouped by the free cameras they see, for :class:`_BlockJacobian`.

    The reprojection rows of the tracks that see the same cameras are nonzero in the same
    columns (the intrinsic ones and six per camera): each group is one dense block of rows,
    laid out one after the other in a flat buffer. Built once per problem, as
    :meth:`_Problem._camera_blocks` is.
    """

    def __init__(self, problem: _Problem):
        n_i, column = problem.n_intrinsic, problem.camera_column
        free = column[problem.cams] >= 0
        per_track = np.bincount(problem.track, minlength=problem.n_tracks)
        # per track, its free cameras in ascending order, padded with -1
        order = np.lexsort((problem.cams, ~free, problem.track))  # by track, free ones first
        place = np.arange(len(order)) - (np.cumsum(per_track) - per_track)[problem.track[order]]
        kept = free[order]
        widest = int(np.bincount(problem.track[free], minlength=problem.n_tracks).max(initial=1))
        seen = np.full((problem.n_tracks, widest), -1)
        seen[problem.track[order][kept], place[kept]] = problem.cams[order][kept]
        cameras, group_of_track = np.unique(seen, axis=0, return_inverse=True)
        group = group_of_track.ravel()[problem.track]  # per observation
        by_group = np.argsort(group, kind='stable')
        counts = np.bincount(group, minlength=len(cameras))
        self.cols, self.rows, self.offsets = [], [], []
        position = np.empty(len(group), int)  # an observation's row pair within its group
        start, offset = 0, 0
        for g, own in enumerate(cameras):
            own = own[own >= 0]
            members = by_group[start:start + counts[g]]
            start += counts[g]
            position[members] = np.arange(len(members))
            self.cols.append(np.concatenate([np.arange(n_i), (column[own][:, None]
                                             + np.arange(CAMERA_PARAMS)).ravel()]))
            self.rows.append((2 * members[:, None] + np.arange(2)).ravel())
            self.offsets.append(offset)
            offset += len(self.rows[-1]) * len(self.cols[-1])
        self.size = offset
        self.n_rows = 2 * len(group)  # the reprojection rows, before the priors'
        self.entry_row = np.concatenate([np.repeat(rows, len(cols))
                                         for rows, cols in zip(self.rows, self.cols)])
        width = np.array([len(c) for c in self.cols])
        base = np.array(self.offsets)[group] + 2 * position * width[group]  # row 0's start
        rows2 = base[:, None] + np.arange(2)[None, :] * width[group][:, None]  # (obs, 2)
        self.intrinsic_at = (rows2[:, :, None] + np.arange(n_i)).ravel()
        k, j, _, _ = problem._blocks
        q = np.argmax(cameras[group[k]] == problem.cams[j][:, None], axis=1)  # camera's place
        self.block_at = (rows2[k][:, :, None] + n_i + CAMERA_PARAMS * q[:, None, None]
                         + np.arange(CAMERA_PARAMS)).ravel()

    def fill(self, intrinsic: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        """Lay out the reprojection rows' intrinsic columns and camera blocks in the buffer."""
        buffer = np.zeros(self.size)
        buffer[self.intrinsic_at] = intrinsic.ravel()
        buffer[self.block_at] = blocks
        return buffer

    def blocks(self, buffer: np.ndarray):
        """Yield each group's rows, columns and dense block (a view of ``buffer``)."""
        for rows, cols, offset in zip(self.rows, self.cols, self.offsets):
            yield rows, cols, buffer[offset:offset + len(rows) * len(cols)].reshape(
                len(rows), len(cols))


class _BlockJacobian:
    """
    A large problem's Jacobian as its tracks' dense blocks and the priors' dense rows.

    ``J^T J`` (:func:`_gram`) is then one small product per group of tracks that see the same
    cameras, and ``J^T v`` (:func:`_transposed_times`) likewise: a generic sparse product
    (CSR) of the 10-strip flight's 59600 x 229 Jacobian took 68 ms of its 130 ms per step.
    """

    def __init__(self, groups: _TrackGroups, buffer: np.ndarray, prior: np.ndarray):
        self.groups, self.buffer, self.prior = groups, buffer, prior
        self.n_rep = groups.n_rows

    def gram(self) -> np.ndarray:
        out = self.prior.T @ self.prior
        for _, cols, block in self.groups.blocks(self.buffer):
            out[np.ix_(cols, cols)] += block.T @ block
        return out

    def transposed_times(self, v: np.ndarray) -> np.ndarray:
        out = self.prior.T @ v[self.n_rep:]
        for rows, cols, block in self.groups.blocks(self.buffer):
            out[cols] += block.T @ v[rows]
        return out

    def rows_scaled(self, scale: np.ndarray) -> '_BlockJacobian':
        """Return the Jacobian with row ``i`` multiplied by ``scale[i]``."""
        return _BlockJacobian(self.groups, self.buffer * scale[self.groups.entry_row],
                              self.prior * scale[self.n_rep:, None])

    def prior_rows(self, index: np.ndarray) -> np.ndarray:
        """Return the priors' rows ``index`` (counted from the first prior), dense."""
        return self.prior[index]


def _transposed_times(jac: 'np.ndarray | _BlockJacobian', v: np.ndarray) -> np.ndarray:
    """Return ``J^T v`` of a dense or a block Jacobian."""
    return jac.transposed_times(v) if isinstance(jac, _BlockJacobian) else jac.T @ v


def _gram(jac: 'np.ndarray | _BlockJacobian') -> np.ndarray:
    """Return ``J^T J`` as a dense array, of a dense or a block Jacobian."""
    return jac.gram() if isinstance(jac, _BlockJacobian) else jac.T @ jac


def _compressed_rows(normal: np.ndarray, gradient: np.ndarray, cost_x2: float,
                     strict: bool) -> np.ndarray:
    """
    Return the ``n + 1`` rows ``[g^T / c; B]`` whose cost, gradient and ``J^T J`` are given.

    With the residuals ``(c, 0, ..., 0)``, ``c^2 = cost_x2``: ``B^T B = H - g g^T / c^2``,
    any such ``B`` (the steps depend on ``B^T B`` only): its Cholesky factor, 12 times faster
    than an eigendecomposition at a flight's 229 unknowns (0.7 against 8 ms). Where that
    matrix is only semi-definite, its eigendecomposition: its rounding leaves tiny negative
    eigenvalues, clipped; ``strict`` raises :class:`_NotCompressible` when one is beyond that
    (:data:`INDEFINITE_TOLERANCE`).
    """
    norm = max(float(np.sqrt(cost_x2)), np.finfo(float).tiny)
    reduced = normal - np.outer(gradient, gradient) / norm**2
    try:
        return np.vstack([gradient / norm, np.linalg.cholesky(reduced).T])
    except np.linalg.LinAlgError:
        pass
    eigenvalues, eigenvectors = np.linalg.eigh(reduced)
    if strict and eigenvalues[0] < -INDEFINITE_TOLERANCE * abs(eigenvalues[-1]):
        raise _NotCompressible
    return np.vstack([gradient / norm,
                      np.sqrt(np.clip(eigenvalues, 0.0, None))[:, None] * eigenvectors.T])


class _NotCompressible(Exception):
    """Raised when no ``n + 1`` rows of the given cost hold a Gauss-Newton matrix and gradient."""


class _NormalForm:
    """
    A problem's least squares in ``n + 1`` rows: the same cost, gradient and ``J^T J``.

    MINPACK's Levenberg-Marquardt factors the Jacobian (QR, unblocked) at every iteration:
    for a 40-keyframe flight with all its tie points a matrix of 60000 x 229, 30 of the 40 s
    its adjustment took (docs/benchmarks.md, thirteenth session). Its steps depend on the
    Jacobian and the residuals only through ``J^T J``, ``g = J^T f``, ``|f|`` and ``J``'s
    column norms. This problem's residuals are ``(|f|, 0, ..., 0)`` and its Jacobian
    ``[g^T / |f|; B]`` with ``B^T B = J^T J - g g^T / |f|^2`` (positive semi-definite:
    ``g^T (J^T J)^+ g`` is the squared norm of ``f``'s projection on ``J``'s columns): the four
    are the same, and so is the linear model ``|f + J d|^2`` of every step ``d``. The same
    iterations on a small matrix (``J^T J`` is one BLAS product). The robust first solve has
    its own form (:class:`_RobustNormalForm`).
    """

    def __init__(self, problem: _Problem):
        self.problem = problem
        self.linearized: tuple[np.ndarray, np.ndarray] | None = None  # last x, its Jacobian

    def residuals(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros(len(x) + 1)
        out[0] = np.linalg.norm(self.problem.residuals(x))
        return out

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        jac, f = self.problem.linearize(x, in_blocks=True)
        self.linearized = (x.copy(), jac)
        return _compressed_rows(_gram(jac), _transposed_times(jac, f), float(f @ f),
                                strict=False)


class _RobustNormalForm:
    """
    The robust first solve in ``n + 1`` rows: scipy's trust region with soft-L1, its steps.

    scipy's trust region (``trf``, exact) steps from the loss's cost and from the Jacobian
    and residuals as it scales them for the loss (``H = J_s^T J_s``, ``g = J_s^T f_s``, and
    ``J_s``'s column norms), through an SVD of the tall ``J_s``: 6.6 of the 8.9 s of a
    40-keyframe flight's first adjustment. :class:`_NormalForm`'s rows hold ``H`` and ``g``
    only when twice the cost is at least ``g^T H^-1 g``, twice the decrease the loss's
    quadratic model predicts, and that model falls below zero while gross errors are in (on
    the real Seneca strips its decrease was 1.1 and 5.9 times the cost at the start). So the
    cost is shifted by a constant, the start's predicted decrease: the steps depend on cost
    differences only. scipy's ``ftol`` test, relative to the cost, is switched off and made
    on the unshifted cost by :meth:`stop`, as scipy makes it (``dF < ftol F`` and the step's
    actual to predicted decrease above 0.25). A later step the shift does not cover raises
    :class:`_NotCompressible` (the caller then solves the full problem). A Levenberg-Marquardt
    on the loss's square roots, the same cost compressed, takes other steps: on Brighton
    Beach's block it ended in another minimum (docs/benchmarks.md, thirteenth session).
    """

    def __init__(self, problem: _Problem, robust_scale_px: float, ftol: float):
        self.problem, self.robust_scale_px, self.ftol = problem, robust_scale_px, ftol
        self.shift: float | None = None
        self.models: list[tuple] = []  # (x, cost, H, g) at the last two Jacobians
        self._tested = True  # the newest step's ftol test made

    def _costs(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return scipy's soft-L1 ``rho`` of residuals ``f`` and its derivatives by ``f^2``."""
        scale = self.robust_scale_px
        t = 1.0 + (f / scale)**2
        return 2.0 * scale**2 * (np.sqrt(t) - 1.0), t**-0.5, -0.5 * t**-1.5 / scale**2

    def _model(self, x: np.ndarray) -> tuple:
        """Return ``(x, cost, H, g)``, scaled for the loss as scipy scales them (in place)."""
        jac, f = self.problem.linearize(x, in_blocks=True)
        rho, first, second = self._costs(f)
        jac_scale = np.sqrt(np.maximum(first + 2.0 * second * f**2, np.finfo(float).eps))
        jac = jac.rows_scaled(jac_scale) if isinstance(jac, _BlockJacobian) else \
            jac * jac_scale[:, None]
        return x.copy(), 0.5 * float(np.sum(rho)), _gram(jac), \
            _transposed_times(jac, f * first / jac_scale)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        cost = 0.5 * float(np.sum(self._costs(self.problem.residuals(x))[0]))
        if self.shift is None:  # the start, whose Jacobian scipy asks for next
            self.models = [self._model(x)]
            _, _, normal, gradient = self.models[0]
            self.shift = 0.5 * float(gradient @ np.linalg.pinv(normal, hermitian=True)
                                     @ gradient)
        out = np.zeros(len(x) + 1)
        out[0] = np.sqrt(2.0 * (cost + self.shift))
        return out

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        if not np.array_equal(self.models[-1][0], x):
            self.models = [self.models[-1], self._model(x)]
            self._tested = False
        _, cost, normal, gradient = self.models[-1]
        return _compressed_rows(normal, gradient, 2.0 * (cost + self.shift), strict=True)

    def stop(self, intermediate_result) -> None:
        """Stop where scipy's ``ftol`` test would on the unshifted cost (a callback)."""
        if self._tested or not np.array_equal(self.models[-1][0], intermediate_result.x):
            return
        self._tested = True
        (x0, cost0, normal, gradient), (x1, cost1, _, _) = self.models
        step = x1 - x0
        predicted = -(gradient @ step + 0.5 * step @ normal @ step)
        actual = cost0 - cost1
        ratio = actual / predicted if predicted > 0 else float(predicted == actual == 0)
        if actual < self.ftol * cost0 and ratio > 0.25:
            raise StopIteration


@dataclass(frozen=True)
class _Evaluation:
    """What :meth:`_Problem.linearize` needs of an evaluation (per camera, track, point)."""

    rotations: np.ndarray
    centres: np.ndarray
    rotvecs: np.ndarray
    points: np.ndarray
    rays: np.ndarray  # unit, model frame
    normal: np.ndarray  # per track, sum of I - d d^T
    local: np.ndarray  # the point in the camera frame
    radial_dir: np.ndarray
    factor: np.ndarray
    stretch: np.ndarray
    scale: np.ndarray  # px per normalized unit, times the weight


def _hat(v: np.ndarray) -> np.ndarray:
    """Return the cross-product matrices ``[v]x`` of rows ``v`` (n, 3) -> (n, 3, 3)."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def _right_jacobians(rotvecs: np.ndarray) -> np.ndarray:
    """
    Return SO(3)'s right Jacobians at ``rotvecs`` (n, 3): ``exp(v + d) = exp(v) exp(J_r d)``.

    ``J_r = I - (1 - cos t) / t^2 [v]x + (t - sin t) / t^3 [v]x^2``, ``t = |v|`` (series
    below 1e-6 rad).
    """
    theta = np.linalg.norm(rotvecs, axis=1)
    small = theta < 1e-6
    t = np.where(small, 1.0, theta)
    first = np.where(small, 0.5, (1.0 - np.cos(t)) / t**2)
    second = np.where(small, 1.0 / 6.0, (t - np.sin(t)) / t**3)
    hat = _hat(rotvecs)
    return np.eye(3) - first[:, None, None] * hat + second[:, None, None] * hat @ hat


def _error_norm_px(residuals: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Return each observation's reprojection error (px, unweighted; 0 where trimmed)."""
    errors = residuals[:2 * len(weight)].reshape(-1, 2)
    return np.hypot(errors[:, 0], errors[:, 1]) / np.where(weight > 0, weight, 1.0)


def _soft_l1_factor(norm_px: np.ndarray, scale_px: float) -> np.ndarray:
    """
    Return the soft-L1 loss's weight factor for errors ``norm_px`` at ``scale_px``.

    Reweighting the residuals by ``(1 + (e / s)^2)^(-1/4)`` (the square root of the loss's
    derivative ``rho'(z) = 1 / sqrt(1 + z)``) makes plain least squares take the robust
    loss's steps: iteratively reweighted least squares.
    """
    return (1.0 + (norm_px / scale_px)**2)**-0.25


def _pairs_in_track(track: np.ndarray, n_tracks: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return every ordered pair of observations of one track (``track`` sorted).

    An observation's residual depends on every camera of its track (they place its point):
    pair ``(k, j)`` is the block of observation k's rows and observation j's camera.
    """
    length = np.bincount(track, minlength=n_tracks)
    start = np.cumsum(length) - length
    per_obs = length[track]
    k = np.repeat(np.arange(len(track)), per_obs)
    within = np.arange(len(k)) - np.repeat(np.cumsum(per_obs) - per_obs, per_obs)
    return k, start[track[k]] + within


def _robust_solve(problem: _Problem, x: np.ndarray, robust_scale_px: float):
    """
    Solve ``problem`` from ``x`` with scipy's trust region and a soft-L1 loss (px).

    On the normal form (:class:`_RobustNormalForm`), the same steps as on the full problem;
    the full problem when the normal form cannot hold the loss's model at some step.
    """
    form = _RobustNormalForm(problem, robust_scale_px, FTOL)
    try:
        return least_squares(form.residuals, x, jac=form.jacobian, method='trf',
                             tr_solver='exact', x_scale='jac', ftol=None,
                             max_nfev=ROBUST_EVALUATIONS, callback=form.stop)
    except _NotCompressible:
        return least_squares(problem.residuals, x, jac=problem.jacobian, method='trf',
                             tr_solver='exact', loss='soft_l1', f_scale=robust_scale_px,
                             x_scale='jac', ftol=FTOL, max_nfev=ROBUST_EVALUATIONS)


def adjust_window(pairs: list[PairData] | TiePoints, focal_px: float, kappa1_initial: float,
                  phi_sigma_rad: float, use_pose_phi: bool, height_sigma_rel: float,
                  robust_scale_px: float = 1.0, model: str = 'kappa1',
                  max_tracks: int = MAX_TRACKS, weight: np.ndarray | None = None,
                  focal_sigma_rel: float = 0.0, start: AdjustmentResult | None = None
                  ) -> AdjustmentResult | None:
    """
    Adjust the window's keyframes, tie points and kappa1 (see the module docstring).

    Returns None when the window holds too few tracks. Pairs must have been oriented
    (``ro``, ``depth_left``); runs of consecutive pairs of one strip are chained from their
    first keyframe, and every run shares kappa1. A window solved again passes its
    :class:`TiePoints` instead (:func:`tie_points`, on ``max_tracks``, which then goes unused).

    A first solve (px, soft-L1 at ``robust_scale_px``) gives the observation sigma (robust)
    and trims gross errors (beyond ``max(3 robust_scale_px, 5 sigma)``); the next solves
    weight the observations by it, trimming again once and weighting the final solve by a
    soft-L1 loss at :data:`ROBUST_SIGMAS` sigmas too. The priors keep their stated
    sigmas; their RMS residuals are reported, and a prior the residuals contradict is the
    caller's to judge (:func:`radist_ros.core.window.refine_window`).

    ``model`` is the correction fitted (:data:`MODELS`), started from ``kappa1_initial`` as
    its first coefficient (the kappa models; the others' first terms are kappa1 or -kappa1 to
    first order). ``weight`` (per observation 1 / sigma_px x its robust factor, 0 = trimmed, as
    :attr:`AdjustmentResult.weight` returns them) skips the robust solve and the trimming:
    the final solve alone, on those observations, so that models compare on the same data.
    ``focal_sigma_rel`` > 0 adjusts the focal too, with a prior of that relative sigma about
    ``focal_px`` (a focal from EXIF is good to a few per cent; on a tilted strip a 2 % error
    moves the corner by 1-2 px, docs/benchmarks.md); 0 keeps it fixed. ``start`` (a result on
    the same pairs and focal setting) starts the solve from its poses and coefficients instead
    of the chained pairs and ``kappa1_initial``: a second model on the same observations then
    converges in a few iterations. Not for other priors: on the real Seneca strips, solves
    with a widened phi prior started from the solution under the contradicted one ended in
    other minima (strip B 14.5, C 28.3 px at the corner; 18.3 and 20.1 from the chained
    pairs, reference 19.4).
    """
    problem = _Problem(pairs, focal_px, phi_sigma_rad, use_pose_phi, height_sigma_rel,
                       model, max_tracks, focal_sigma_rel)
    if problem.n_tracks < MIN_TRACKS:
        return None
    x = problem.initial(-kappa1_initial if problem.model_class is Division else kappa1_initial)
    if start is not None:
        x = problem.started_from(start)
    n_obs = len(problem.obs)
    first_round = 0
    if weight is not None:
        problem.weight, first_round = np.asarray(weight, float), TRIM_ROUNDS
        inlier = problem.weight > 0
        sigma_px = float(1.0 / np.median(problem.weight[inlier]))
    else:  # tracks merged through a false match, hundreds of px off at the start, go first
        start, evaluation = problem._evaluate(x)
        start_px = np.hypot(*start[:2 * n_obs].reshape(-1, 2).T)
        bad = start_px > START_GROSS_ERROR_PX
        if problem.joined_strips:  # ... and in a block, those meeting behind a camera
            bad |= evaluation.local[:, 2] > -MIN_DEPTH
        merged = np.bincount(problem.track, bad, problem.n_tracks) > 0
        problem.weight = np.where(merged[problem.track], 0.0, 1.0)
    for round_ in range(first_round, TRIM_ROUNDS + 1):
        if round_ == 0:  # gross errors are still in: a robust loss
            result = _robust_solve(problem, x, robust_scale_px)
        else:  # trimmed and weighted: Levenberg-Marquardt (MINPACK) on the normal form
            normal_form = _NormalForm(problem)
            result = least_squares(normal_form.residuals, x, jac=normal_form.jacobian,
                                   method='lm', x_scale='jac',
                                   ftol=FTOL, max_nfev=MAX_EVALUATIONS * len(x))
        x = result.x
        residuals = problem.residuals(x)  # all of them (the normal form holds their norm)
        inlier = problem.weight > 0
        norm = _error_norm_px(residuals, problem.weight)[inlier]
        if round_ == TRIM_ROUNDS:
            break
        # the norm of a 2-D Gaussian error is Rayleigh: its median is 1.1774 sigma; the
        # residuals are smaller than the errors by the redundancy (a point seen twice keeps
        # one of its four coordinates)
        redundancy = 1.0 - (problem.n_params + 3 * problem.n_tracks) / (2.0 * n_obs)
        sigma_px = max(float(np.median(norm)) / RAYLEIGH_MEDIAN / np.sqrt(
            max(redundancy, 0.1)), 1e-3)
        keep = np.zeros_like(inlier)
        keep[inlier] = norm <= max(TRIM_FLOOR_SCALES * robust_scale_px,
                                   GROSS_ERROR_SIGMAS * sigma_px)
        factor = np.ones(n_obs)  # after the least-squares solve, the robust loss as weights
        if round_ > 0:
            factor[inlier] = _soft_l1_factor(norm, ROBUST_SIGMAS * sigma_px)
        problem.weight = np.where(keep, factor / sigma_px, 0.0)
    priors = residuals[2 * n_obs:]
    prior_rms = {group: float(np.sqrt(np.mean(priors[problem.prior_group == group]**2)))
                 if np.any(problem.prior_group == group) else 0.0
                 for group in ('phi', 'height')}
    used = int(np.sum(problem.weight > 0))
    dof = max(2 * used + len(residuals) - 2 * n_obs - problem.n_params - 3 * problem.n_tracks,
              1)
    chi2_red = 2.0 * result.cost / dof
    n = problem.n_intrinsic
    at, jac = normal_form.linearized or (None, None)  # the final solve's, when at x
    if at is None or not np.array_equal(at, x):
        jac = problem.linearize(x, in_blocks=True)[0]
    normal_inverse = np.linalg.pinv(_gram(jac))
    height = problem.prior_group == 'height'
    height_rows = jac.prior_rows(np.flatnonzero(height)) if isinstance(jac, _BlockJacobian) \
        else jac[2 * n_obs + np.flatnonzero(height)]
    # each row's redundancy is 1 less its leverage (the hat matrix's diagonal)
    leverage = np.einsum('ij,jk,ik->i', height_rows, normal_inverse, height_rows)
    height_redundancy = float(np.sum(1.0 - leverage))
    covariance = normal_inverse[:n, :n] * max(1.0, chi2_red)
    variance = float(covariance[0, 0])
    # with the focal fixed, the linearized solution moves by -(J^T J)^+ J^T dr/d ln f
    sensitivity = -(normal_inverse @ _transposed_times(jac, problem.focal_column(x)))[:n] \
        if n == problem.n_dist else np.zeros(0)
    return AdjustmentResult(
        kappa1=float(x[0]), kappa1_std=float(np.sqrt(max(variance, 0.0))), model=model,
        coefficients=tuple(float(v) for v in x[:problem.n_dist]),
        chi2=2.0 * float(result.cost), weight=problem.weight.copy(),
        cameras=problem.n_cameras, tracks=problem.n_tracks, observations=used,
        rms_px=float(np.sqrt(np.mean(norm**2))), sigma_px=sigma_px, chi2_red=float(chi2_red),
        phi_prior_rms=prior_rms['phi'], height_prior_rms=prior_rms['height'],
        converged=bool(result.success), covariance=covariance,
        focal_px=float(focal_px * np.exp(x[problem.n_dist]) if n > problem.n_dist
                       else focal_px), focal_sensitivity=sensitivity, x=x.copy(),
        joined_strips=problem.joined_strips,
        height_variance_factor=float(np.sum(priors[height]**2) / height_redundancy)
        if height_redundancy >= MIN_VARIANCE_REDUNDANCY else float('nan'))


@dataclass(frozen=True)
class ModelFit:
    """
    One correction model adjusted on a window: its coefficients and how well it fits.

    ``rms_px`` is the reprojection RMS of the observations used, ``chi2`` the weighted sum of
    squares (observations and priors, the same observations and sigmas for every model),
    ``bic`` the Bayesian information criterion ``chi2 + k ln N`` (k coefficients, N the
    observations' coordinates), ``corner_px`` the correction ``r_ideal - r_dist`` at the
    image corner (px, + = barrel).
    """

    model: str
    coefficients: tuple[float, ...]
    rms_px: float
    chi2: float
    bic: float
    corner_px: float


def level_flight_changed(sigma_rel: float, before_rel: float) -> bool:
    """Tell whether a level-flight sigma moved beyond :data:`LEVEL_FLIGHT_TOLERANCE`."""
    return abs(np.log(sigma_rel / before_rel)) > np.log1p(LEVEL_FLIGHT_TOLERANCE)


def compare_models(pairs: list[PairData], focal_px: float, kappa1_initial: float,
                   phi_sigma_rad: float, use_pose_phi: bool, height_sigma_rel: float,
                   corner_radius_norm: float, robust_scale_px: float = 1.0,
                   models: tuple[str, ...] = tuple(MODELS)) -> tuple[list[ModelFit], str]:
    """
    Adjust the window with every model of ``models``; return the fits and the chosen one.

    The paper's model is adjusted first, with its robust solve and trimming. The richest model
    (the first with the most coefficients) is then adjusted from it with a robust solve and
    trimming of its own, and the level flight's sigma is taken as its images show it
    (:meth:`AdjustmentResult.level_flight_sigma`) in that model's re-solves; every model is
    then solved on that one's observations with its sigma (the ``weight`` of
    :func:`adjust_window`) and with that level-flight sigma, so their chi-squares compare. Both
    come from the richest model because the paper model's hold its own model error where the
    lens has a second term: its sigma (0.105 px against 0.025 on a rendered moustache strip)
    shrank the chi-square differences between the two-term models 17-fold, below ln N, and its
    heights, bent by that error, loosened the level flight to 4 % of the height (0.01 % as
    the two-term model's show it), which left the two-term profiles 0.6 px uncertain at the
    corner and 0.5 px off (0.05 px and 0.005 px from the richest model's). The choice is the
    smallest BIC: a model with more coefficients wins only when it lowers chi-square by more
    than ln N per coefficient, not whenever its residual is smaller (it always is, by a
    little); models within :data:`BIC_TIE` of it are :func:`tied_models`. ``([], '')`` when
    the window holds too few tracks.
    """
    common = dict(focal_px=focal_px, kappa1_initial=kappa1_initial,
                  phi_sigma_rad=phi_sigma_rad, use_pose_phi=use_pose_phi,
                  height_sigma_rel=height_sigma_rel, robust_scale_px=robust_scale_px)
    ties = tie_points(pairs)  # built once for every solve below
    base = adjust_window(ties, **common)
    if base is None:
        return [], ''
    richest = max(models, key=lambda name: MODELS[name][1])
    reference = adjust_window(ties, model=richest, start=base, **common)
    for _ in range(LEVEL_FLIGHT_ROUNDS):
        sigma_rel = reference.level_flight_sigma(common['height_sigma_rel'])
        if not reference.converged or not level_flight_changed(sigma_rel,
                                                               common['height_sigma_rel']):
            break
        common['height_sigma_rel'] = sigma_rel
        reference = adjust_window(ties, model=richest, weight=reference.weight, start=base,
                                  **common)
    fits = []
    for name in models:
        result = adjust_window(ties, model=name, weight=reference.weight, start=base, **common)
        fits.append(ModelFit(name, result.coefficients, result.rms_px, result.chi2,
                             result.bic, result.corner_px(corner_radius_norm, focal_px)[0]))
    return fits, min(fits, key=lambda f: f.bic).model


def tied_models(fits: list[ModelFit]) -> list[str]:
    """
    Return the models whose BIC is within :data:`BIC_TIE` of the smallest, the chosen first.

    Below that difference the data do not tell the models apart (Kass and Raftery 1995: "not
    worth more than a bare mention"): on rendered strips the two-term models stay 0.02-0.04 px
    apart over the image (docs/benchmarks.md, models).
    """
    best = min(fit.bic for fit in fits)
    return [fit.model for fit in sorted(fits, key=lambda f: f.bic) if fit.bic - best < BIC_TIE]
