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

Solved with scipy's ``least_squares`` on the poses and kappa1 alone (variable projection):
each evaluation places every tie point where its rays meet best (a closed form), so the
unknowns are six per keyframe, not three more per point. The full problem with the points as
unknowns (trust-region reflective, sparse finite-difference Jacobian) did not converge in
3000 evaluations on a six-keyframe strip; this one converges in seconds
(docs/benchmarks.md). A first robust solve (soft-L1) finds the gross errors, then
Levenberg-Marquardt on the trimmed, weighted observations; kappa1's standard deviation
comes from the Jacobian at the solution, scaled by the reduced chi-square when above one.
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

from .chaining import StripState
from .conventions import phi_omega_kappa_from_rotation
from .lens_models import Division, Hyperbolic, Kappa
from .orientation import GROSS_ERROR_SIGMAS
from .records import PairData

MIN_TRACKS = 30
MAX_TRACKS = 1500
# a relative cost change of 1e-5 moves kappa1 by less than 1e-3 of itself (simulated strip)
FTOL = 1e-5
# the robust first solve only has to get near enough to tell the gross errors: a limit on
# its evaluations (each a finite-difference Jacobian of the poses) keeps it to seconds
ROBUST_EVALUATIONS = 30
MAX_EVALUATIONS = 100  # per unknown (Levenberg-Marquardt's finite differences count too)
TRIM_ROUNDS = 2  # solve, trim gross errors and reweight, twice; then the final solve
# the scale gauge (second keyframe's along-track position), model units: kappa1 does not
# depend on the scale, so a soft gauge is enough and keeps the problem well conditioned
SCALE_GAUGE_SIGMA = 1e-3
RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))
CAMERA_PARAMS = 6  # rotation vector (rad) and centre (model units)
FD_STEP = float(np.sqrt(np.finfo(float).eps))  # relative forward-difference step (scipy's)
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
    weight: np.ndarray  # per observation: 1 / sigma_px, 0 where trimmed
    # of the coefficients and, when it was adjusted, ln(focal), scaled as kappa1_std is
    covariance: np.ndarray
    focal_px: float  # as adjusted (the given one when fixed)

    @property
    def bic(self) -> float:
        """Bayesian information criterion, ``chi2 + k ln N`` (N observation coordinates)."""
        return self.chi2 + len(self.coefficients) * float(np.log(max(2 * self.observations, 2)))

    def corner_px(self, radius_norm: float, focal_px: float) -> tuple[float, float]:
        """
        Return the correction at ``radius_norm`` and its sigma (px).

        The correction ``r_ideal - r_dist`` (px, + = barrel) at the distorted radius
        ``radius_norm`` and its standard deviation from the coefficients' covariance (the
        coefficients of a two-term model correlate strongly: their corner is far better
        determined than either).
        """
        model, n = MODELS[self.model][0], len(self.coefficients)
        radius_px = radius_norm * focal_px  # the corner in pixels, whatever the focal

        def corner(values):
            focal = self.focal_px * (np.exp(values[n]) if len(values) > n else 1.0)
            factor, _ = model(*values[:n]).scale(np.array((radius_px / focal)**2))
            return float((factor - 1.0) * radius_px)

        values = np.concatenate([self.coefficients, np.zeros(len(self.covariance) - n)])
        value = corner(values)
        gradient = np.array([(corner(values + step) - value) / step[i]
                             for i, step in enumerate(np.eye(len(values)) * 1e-7)])
        return value, float(np.sqrt(max(gradient @ self.covariance @ gradient, 0.0)))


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


def _tracks(run: list[PairData], first_camera: int):
    """
    Tie points of a run: (camera, track, xy) per observation.

    A node is a keypoint of a keyframe (keypoint indices are unique per keyframe); edges are
    the matches of consecutive pairs and the skip matches of a pair (the keyframe before its
    left one with its right one, :class:`~radist_ros.core.records.PairData`). A track is a
    connected component (scipy's ``connected_components``); one that holds two keypoints of
    the same keyframe is a false match somewhere and is left out.
    """
    node_of: dict[tuple[int, int], int] = {}
    xy: list[np.ndarray] = []
    cam_of: list[int] = []
    edges: list[tuple[int, int]] = []

    def node(cam: int, keypoint: int, point: np.ndarray) -> int:
        key = (cam, keypoint)
        if key not in node_of:
            node_of[key] = len(xy)
            xy.append(point)
            cam_of.append(cam)
        return node_of[key]

    for k, pair in enumerate(run):
        for il, ir, pl, pr in zip(pair.idx_left, pair.idx_right, pair.left, pair.right):
            edges.append((node(k, int(il), pl), node(k + 1, int(ir), pr)))
        if k > 0 and pair.skip_idx_left is not None:
            for il, ir, pl, pr in zip(pair.skip_idx_left, pair.skip_idx_right, pair.skip_left,
                                      pair.skip_right):
                edges.append((node(k - 1, int(il), pl), node(k + 1, int(ir), pr)))
    n = len(xy)
    if not edges:
        return np.empty(0, int), np.empty(0, int), np.empty((0, 2))
    e = np.array(edges)
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    cams = np.array(cam_of)
    # a component seeing one keyframe twice: drop it
    per_camera = np.unique(np.column_stack([label, cams]), axis=0)[:, 0]
    size = np.bincount(label)
    distinct = np.bincount(per_camera, minlength=len(size))
    good = (distinct == size) & (size >= 2)
    keep = good[label]
    _, track = np.unique(label[keep], return_inverse=True)
    order = np.lexsort((cams[keep], track))
    return (cams[keep][order] + first_camera, track[order], np.array(xy)[keep][order])


def _intersect_rays(rotations: np.ndarray, centres: np.ndarray, cams: np.ndarray,
                    track: np.ndarray, ideal: np.ndarray, n_tracks: int) -> np.ndarray:
    """
    Each track's point nearest (least squares) to the rays of all its observations.

    ``ideal`` are the observations after the distortion correction, in the photogrammetric
    frame (ray ``(x, y, -1)``); the point minimises the squared distances to the rays, a
    closed form of two or more views: ``X = (sum A_i)^-1 sum A_i C_i``, ``A_i = I - d_i d_i^T``.
    """
    rays = np.einsum('nij,nj->ni', rotations[cams],
                     np.column_stack([ideal, -np.ones(len(ideal))]))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    projector = (np.eye(3) - rays[:, :, None] * rays[:, None, :]).reshape(-1, 9)
    weighted = np.einsum('nij,nj->ni', projector.reshape(-1, 3, 3), centres[cams])
    # per-track sums (bincount is far faster than np.add.at)
    normal = np.stack([np.bincount(track, projector[:, k], n_tracks) for k in range(9)], 1)
    rhs = np.stack([np.bincount(track, weighted[:, k], n_tracks) for k in range(3)], 1)
    return np.linalg.solve(normal.reshape(-1, 3, 3), rhs[:, :, None])[:, :, 0]


class _Problem:
    """
    Unknowns and residuals of one window.

    The layout of the parameter vector is ``[model coefficients, (focal: ln(f / focal_px)),
    per chain: (camera 1..n: rotvec, centre), (line a, c)]``; the focal is an unknown only with
    a ``focal_sigma_rel`` prior. The tie points are not unknowns: every evaluation places them
    (:func:`_intersect_rays`).
    """

    def __init__(self, pairs: list[PairData], focal_px: float, phi_sigma_rad: float,
                 use_pose_phi: bool, height_sigma_rel: float, model: str,
                 max_tracks: int, focal_sigma_rel: float = 0.0):
        self.focal_px, self.phi_sigma, self.height_sigma = focal_px, phi_sigma_rad, \
            height_sigma_rel
        self.use_pose_phi = use_pose_phi
        self.model_class, self.n_dist = MODELS[model]
        self.focal_sigma = focal_sigma_rel
        self.n_intrinsic = self.n_dist + (1 if focal_sigma_rel > 0 else 0)
        self.chains = _chains(pairs)
        self.cam_offset, self.line_offset = [], []   # per chain: first free camera parameter
        cams, tracks, obs = [], [], []
        self.R0, self.C0 = [], []
        n_cam = 0
        n_track = 0
        index = self.n_intrinsic
        for chain, run in self.chains:
            c, t, xy = _tracks(run, n_cam)
            cams.append(c)
            tracks.append(t + n_track)
            obs.append(xy)
            self.R0 += chain.rotations
            self.C0 += chain.centres
            self.cam_offset.append(index - CAMERA_PARAMS)  # camera 0 of the chain is fixed
            index += CAMERA_PARAMS * (len(chain.stamps) - 1)
            self.line_offset.append(index)
            index += 2
            n_cam += len(chain.stamps)
            n_track += int(t.max()) + 1 if len(t) else 0
        self.n_cameras = n_cam
        self.n_params = index
        self.cams = np.concatenate(cams)
        self.track = np.concatenate(tracks)
        self.obs = np.concatenate(obs)
        self.n_tracks = n_track
        self._keep_tracks(max_tracks)
        self.weight = np.ones(len(self.obs))  # 1 / sigma_px, 0 for trimmed observations
        # which prior each prior residual belongs to, in the order residuals() appends them
        self.prior_group = np.concatenate([
            ['phi'] * (len(ch.stamps) - 1) + ['height'] * len(ch.stamps) + ['gauge']
            for ch, _ in self.chains] + [['focal'] * (self.n_intrinsic - self.n_dist)])
        self.first_cam = np.cumsum([0] + [len(ch.stamps) for ch, _ in self.chains])[:-1]
        structure = self._jacobian_structure()
        self._groups = _column_groups(structure)
        self._rows_of = structure.tocsc()  # per column, the rows that depend on it
        # the last evaluation (x, weights, residuals): least_squares asks for the Jacobian at
        # the point it just evaluated
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _camera_columns(self, camera: int) -> np.ndarray:
        """Return the parameter columns of a camera (none for a chain's first, fixed, camera)."""
        chain = int(np.searchsorted(self.first_cam, camera, side='right')) - 1
        j = camera - self.first_cam[chain]
        if j == 0:
            return np.empty(0, int)
        start = self.cam_offset[chain] + CAMERA_PARAMS * j
        return np.arange(start, start + CAMERA_PARAMS)

    def _jacobian_structure(self) -> csr_matrix:
        """
        Which parameter each residual depends on, in the order residuals() returns them.

        An observation on the model's coefficients and every camera that sees its track (they
        place its point); a phi prior on its two cameras' rotations; a height prior on its
        camera's centre and its chain's line; the scale gauge on the second camera's centre.
        """
        rows, cols = [], []
        n_obs = len(self.obs)
        track_cams = [[] for _ in range(self.n_tracks)]
        for cam, track in zip(self.cams, self.track):
            track_cams[track].append(cam)
        cam_cols = [self._camera_columns(c) for c in range(self.n_cameras)]
        track_cols = [np.concatenate([np.arange(self.n_intrinsic)] + [cam_cols[c] for c in cams])
                      for cams in track_cams]
        for i, track in enumerate(self.track):
            for row in (2 * i, 2 * i + 1):
                rows.append(np.full(len(track_cols[track]), row))
                cols.append(track_cols[track])
        row = 2 * n_obs
        for (chain, _), line, first in zip(self.chains, self.line_offset, self.first_cam):
            n = len(chain.stamps)
            for j in range(1, n):
                rotation = np.concatenate([cam_cols[first + j - 1][:3], cam_cols[first + j][:3]])
                rows.append(np.full(len(rotation), row))
                cols.append(rotation)
                row += 1
            for j in range(n):
                depends = np.concatenate([cam_cols[first + j][3:], [line, line + 1]])
                rows.append(np.full(len(depends), row))
                cols.append(depends)
                row += 1
            rows.append(np.full(len(cam_cols[first + 1][3:4]), row))
            cols.append(cam_cols[first + 1][3:4])
            row += 1
        if self.n_intrinsic > self.n_dist:  # the focal's prior
            rows.append(np.array([row]))
            cols.append(np.array([self.n_dist]))
            row += 1
        rows, cols = np.concatenate(rows), np.concatenate(cols).astype(int)
        return csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(row, self.n_params))

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """
        Differentiate :meth:`residuals` forwards, a group of columns at a time.

        Forward differences of :meth:`residuals`, perturbing at once the columns of a group
        (no residual depends on two of them): tracks span a few consecutive keyframes, so a
        40-camera flight needs about 35 evaluations instead of 240.
        """
        last = self._last
        if last is not None and last[1] is self.weight and np.array_equal(last[0], x):
            f0 = last[2]
        else:
            f0 = self.residuals(x)
        rows_of = self._rows_of
        jac = np.zeros((len(f0), len(x)))
        for group in self._groups:
            step = FD_STEP * np.maximum(1.0, np.abs(x[group]))
            moved = x.copy()
            moved[group] += step
            change = self.residuals(moved) - f0
            for col, h in zip(group, step):
                rows = rows_of.indices[rows_of.indptr[col]:rows_of.indptr[col + 1]]
                jac[rows, col] = change[rows] / h
        return jac

    def _keep_tracks(self, max_tracks: int) -> None:
        """
        Keep at most ``max_tracks`` tracks, the longest first, evenly spread over the rest.

        Keep at most ``max_tracks`` tracks, the longest first (they tie three keyframes
        together), evenly spread over the rest: the solve time grows with the points while
        kappa1's precision saturates (on the simulated strips, 1000 to 1500 of them).
        """
        n = self.n_tracks
        if n <= max_tracks:
            return
        length = np.bincount(self.track, minlength=n)
        order = np.argsort(-length, kind='stable')
        long_ones = order[length[order] > 2][:max_tracks]
        rest = order[length[order] <= 2]
        spare = max_tracks - len(long_ones)
        picked = rest[np.linspace(0, len(rest), spare, endpoint=False).astype(int)] \
            if spare > 0 else np.empty(0, int)
        keep = np.sort(np.concatenate([long_ones, picked]))
        new_id = np.full(n, -1)
        new_id[keep] = np.arange(len(keep))
        mask = new_id[self.track] >= 0
        self.cams, self.obs = self.cams[mask], self.obs[mask]
        self.track = new_id[self.track[mask]]
        self.n_tracks = len(keep)

    def initial(self, kappa1: float) -> np.ndarray:
        x = np.zeros(self.n_params)
        x[0] = kappa1
        for (chain, _), cam_offset, line_offset in zip(self.chains, self.cam_offset,
                                                       self.line_offset):
            for j in range(1, len(chain.stamps)):
                x[cam_offset + CAMERA_PARAMS * j + 3:cam_offset + CAMERA_PARAMS * j + 6] = \
                    chain.centres[j]
            heights = np.array([c[2] for c in chain.centres])
            along = np.array([c[0] for c in chain.centres])
            x[line_offset:line_offset + 2] = np.polyfit(along, heights, 1)[::-1] \
                if len(along) > 1 else (0.0, 0.0)
        return x

    def poses(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (photo frame -> model frame) and centres of every camera."""
        rotations = np.array(self.R0)
        centres = np.array(self.C0)
        for (chain, _), cam_offset, first in zip(self.chains, self.cam_offset, self.first_cam):
            n = len(chain.stamps)
            block = x[cam_offset + CAMERA_PARAMS:cam_offset + CAMERA_PARAMS * n].reshape(-1, 6)
            rotations[first + 1:first + n] = rotations[first + 1:first + n] @ \
                Rotation.from_rotvec(block[:, :3]).as_matrix()
            centres[first + 1:first + n] = block[:, 3:]
        return rotations, centres

    def residuals(self, x: np.ndarray) -> np.ndarray:
        rotations, centres = self.poses(x)
        focal_log = x[self.n_dist] if self.n_intrinsic > self.n_dist else 0.0
        obs = self.obs * np.exp(-focal_log)  # normalized by the adjusted focal
        r2 = np.sum(obs**2, axis=1)
        factor, stretch = self.model_class(*x[:self.n_dist]).scale(r2)
        ideal = obs * factor[:, None]
        points = _intersect_rays(rotations, centres, self.cams, self.track, ideal,
                                 self.n_tracks)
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
        reprojection = (error * (self.focal_px * np.exp(focal_log) * self.weight)[:, None]
                        ).ravel()
        priors = []
        for (chain, _), line_offset, first in zip(self.chains, self.line_offset,
                                                  self.first_cam):
            n = len(chain.stamps)
            for j in range(1, n):
                relative = rotations[first + j - 1].T @ rotations[first + j]
                phi = phi_omega_kappa_from_rotation(relative)[0]
                reference = chain.pose_phi[j - 1] if self.use_pose_phi and \
                    chain.pose_phi[j - 1] is not None else 0.0
                priors.append((phi - reference) / self.phi_sigma)
            a, c = x[line_offset:line_offset + 2]
            heights = centres[first:first + n, 2]
            along = centres[first:first + n, 0]
            priors.extend((heights - a - c * along) / self.height_sigma)
            priors.append((centres[first + 1, 0] - chain.centres[1][0]) / SCALE_GAUGE_SIGMA)
        if self.n_intrinsic > self.n_dist:
            priors.append(focal_log / self.focal_sigma)
        out = np.concatenate([reprojection, priors])
        self._last = (x.copy(), self.weight, out)
        return out


def _column_groups(structure: csr_matrix) -> list[np.ndarray]:
    """
    Group the columns so that no two in a group share a row.

    Columns in groups that share no row (greedy colouring of their conflict graph,
    Curtis-Powell-Reid): one residual evaluation gives a whole group's derivatives.
    """
    conflicts = (structure.T @ structure).tocsr()
    colour = np.full(structure.shape[1], -1)
    for col in range(structure.shape[1]):
        taken = colour[conflicts.indices[conflicts.indptr[col]:conflicts.indptr[col + 1]]]
        colour[col] = next(c for c in range(structure.shape[1] + 1) if c not in set(taken))
    return [np.flatnonzero(colour == c) for c in range(colour.max() + 1)]


def adjust_window(pairs: list[PairData], focal_px: float, kappa1_initial: float,
                  phi_sigma_rad: float, use_pose_phi: bool, height_sigma_rel: float,
                  robust_scale_px: float = 1.0, model: str = 'kappa1',
                  max_tracks: int = MAX_TRACKS, weight: np.ndarray | None = None,
                  focal_sigma_rel: float = 0.0) -> AdjustmentResult | None:
    """
    Adjust the window's keyframes, tie points and kappa1 (see the module docstring).

    Returns None when the window holds too few tracks. Pairs must have been oriented
    (``ro``, ``depth_left``); runs of consecutive pairs of one strip are chained from their
    first keyframe, and every run shares kappa1.

    A first solve (px, soft-L1 at ``robust_scale_px``) gives the observation sigma (robust)
    and trims gross errors (beyond ``max(3 robust_scale_px, 5 sigma)``); the next solves
    weight the observations by it, trimming again once. The priors keep their stated
    sigmas; their RMS residuals are reported, and a prior the residuals contradict is the
    caller's to judge (:func:`radist_ros.core.window.refine_window`).

    ``model`` is the correction fitted (:data:`MODELS`), started from ``kappa1_initial`` as
    its first coefficient (the kappa models; the others' first terms are kappa1 or -kappa1 to
    first order). ``weight`` (1 / sigma_px per observation, 0 = trimmed, as
    :attr:`AdjustmentResult.weight` returns them) skips the robust solve and the trimming:
    the final solve alone, on those observations, so that models compare on the same data.
    ``focal_sigma_rel`` > 0 adjusts the focal too, with a prior of that relative sigma about
    ``focal_px`` (a focal from EXIF is good to a few per cent; on a tilted strip a 2 % error
    moves the corner by 1-2 px, docs/benchmarks.md); 0 keeps it fixed.
    """
    problem = _Problem(pairs, focal_px, phi_sigma_rad, use_pose_phi, height_sigma_rel,
                       model, max_tracks, focal_sigma_rel)
    if problem.n_tracks < MIN_TRACKS:
        return None
    x = problem.initial(-kappa1_initial if problem.model_class is Division else kappa1_initial)
    n_obs = len(problem.obs)
    first_round = 0
    if weight is not None:
        problem.weight, first_round = np.asarray(weight, float), TRIM_ROUNDS
        inlier = problem.weight > 0
        sigma_px = float(1.0 / np.median(problem.weight[inlier]))
    for round_ in range(first_round, TRIM_ROUNDS + 1):
        if round_ == 0:  # gross errors are still in: a robust loss
            result = least_squares(problem.residuals, x, jac=problem.jacobian, method='trf',
                                   tr_solver='exact',
                                   loss='soft_l1', f_scale=robust_scale_px, x_scale='jac',
                                   ftol=FTOL, max_nfev=ROBUST_EVALUATIONS)
        else:  # trimmed and weighted: plain least squares, Levenberg-Marquardt (MINPACK)
            result = least_squares(problem.residuals, x, jac=problem.jacobian, method='lm',
                                   x_scale='jac',
                                   ftol=FTOL, max_nfev=MAX_EVALUATIONS * len(x))
        x = result.x
        inlier = problem.weight > 0
        errors = result.fun[:2 * n_obs].reshape(-1, 2)[inlier] / problem.weight[inlier, None]
        norm = np.hypot(errors[:, 0], errors[:, 1])
        if round_ == TRIM_ROUNDS:
            break
        # the norm of a 2-D Gaussian error is Rayleigh: its median is 1.1774 sigma; the
        # residuals are smaller than the errors by the redundancy (a point seen twice keeps
        # one of its four coordinates)
        redundancy = 1.0 - (problem.n_params + 3 * problem.n_tracks) / (2.0 * n_obs)
        sigma_px = max(float(np.median(norm)) / RAYLEIGH_MEDIAN / np.sqrt(
            max(redundancy, 0.1)), 1e-3)
        keep = np.zeros_like(inlier)
        keep[inlier] = norm <= max(3.0 * robust_scale_px, GROSS_ERROR_SIGMAS * sigma_px)
        problem.weight = np.where(keep, 1.0 / sigma_px, 0.0)
    priors = result.fun[2 * n_obs:]
    prior_rms = {group: float(np.sqrt(np.mean(priors[problem.prior_group == group]**2)))
                 if np.any(problem.prior_group == group) else 0.0
                 for group in ('phi', 'height')}
    used = int(np.sum(problem.weight > 0))
    dof = max(2 * used + len(result.fun) - 2 * n_obs - problem.n_params - 3 * problem.n_tracks,
              1)
    chi2_red = 2.0 * result.cost / dof
    n = problem.n_intrinsic
    covariance = np.linalg.pinv(result.jac.T @ result.jac)[:n, :n] * max(1.0, chi2_red)
    variance = float(covariance[0, 0])
    return AdjustmentResult(
        kappa1=float(x[0]), kappa1_std=float(np.sqrt(max(variance, 0.0))), model=model,
        coefficients=tuple(float(v) for v in x[:problem.n_dist]),
        chi2=2.0 * float(result.cost), weight=problem.weight.copy(),
        cameras=problem.n_cameras, tracks=problem.n_tracks, observations=used,
        rms_px=float(np.sqrt(np.mean(norm**2))), sigma_px=sigma_px, chi2_red=float(chi2_red),
        phi_prior_rms=prior_rms['phi'], height_prior_rms=prior_rms['height'],
        converged=bool(result.success), covariance=covariance,
        focal_px=float(focal_px * np.exp(x[problem.n_dist]) if n > problem.n_dist
                       else focal_px))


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


def compare_models(pairs: list[PairData], focal_px: float, kappa1_initial: float,
                   phi_sigma_rad: float, use_pose_phi: bool, height_sigma_rel: float,
                   corner_radius_norm: float, robust_scale_px: float = 1.0,
                   models: tuple[str, ...] = tuple(MODELS)) -> tuple[list[ModelFit], str]:
    """
    Adjust the window with every model of ``models``; return the fits and the chosen one.

    The paper's model is adjusted first, with its robust solve and trimming; every model is
    then solved on its observations with its sigma (the ``weight`` of :func:`adjust_window`),
    so their chi-squares compare. The choice is the smallest BIC: a model with more
    coefficients wins only when it lowers chi-square by more than ln N per coefficient, not
    whenever its residual is smaller (it always is, by a little). ``([], '')`` when the window
    holds too few tracks.
    """
    common = dict(focal_px=focal_px, kappa1_initial=kappa1_initial,
                  phi_sigma_rad=phi_sigma_rad, use_pose_phi=use_pose_phi,
                  height_sigma_rel=height_sigma_rel, robust_scale_px=robust_scale_px)
    base = adjust_window(pairs, **common)
    if base is None:
        return [], ''
    fits = []
    for name in models:
        result = adjust_window(pairs, model=name, weight=base.weight, **common)
        fits.append(ModelFit(name, result.coefficients, result.rms_px, result.chi2,
                             result.bic, result.corner_px(corner_radius_norm, focal_px)[0]))
    return fits, min(fits, key=lambda f: f.bic).model
