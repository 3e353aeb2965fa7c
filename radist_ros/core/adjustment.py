"""Self-calibrating adjustment of a window: poses, tie points and kappa1 together.

The linear trends (:mod:`radist_ros.core.estimation`) read kappa1 off phi and b_z with Duan's
vertical-pair formulas. This adjustment states the same two references as priors of a bundle
adjustment instead, so no vertical-pair approximation is left and tilted frames (fixed-wing
strips pitched 5-15 deg) are exact:

- **reprojection**: every keypoint of every keyframe of a track (tie points of two or more
  keyframes, linked through the keypoint indices of consecutive pairs), in the aligned
  photogrammetric frame (normalized, y up, camera looking along -z). The observation is
  corrected with the paper's model, ``x_ideal = x_dist (1 + kappa1 r_dist^2)``
  (:data:`radist_ros.core.conventions.CONVENTIONS`), so no iteration is needed; residuals are
  in px (``focal_px``), down-weighted by a soft-L1 loss, gross errors trimmed and solved again;
- **phi reference**: the relative phi of consecutive keyframes equals the pose topic's (when the
  attitude check accepted it) or zero (straight flight), with ``phi_sigma_rad`` per pair - the
  phi trend's reference;
- **level flight**: camera heights lie on a straight line along the strip (level flight or a
  steady climb; the line's two coefficients are free, so the first camera's tilt is a
  nuisance as in the b_z trend), with ``height_sigma_rel`` of the height - the b_z trend's.

Without these priors a straight nadir strip is a critical configuration (kappa1 trades for a
dome, docs/facts.md). The gauge: each strip's first keyframe is fixed (identity, origin) and
its second keyframe's along-track position is held by a stiff prior (the model scale).

Solved with scipy's ``least_squares`` (trust-region reflective, sparse finite-difference
Jacobian from ``jac_sparsity``); kappa1's standard deviation comes from the Schur complement
of the normal matrix at the solution, scaled by the reduced chi-square when above one.
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import diags, lil_matrix
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation

from .chaining import StripState
from .conventions import phi_omega_kappa_from_rotation
from .orientation import GROSS_ERROR_SIGMAS
from .records import PairData

MIN_TRACKS = 30
MAX_TRACKS = 1500
# a relative cost change of 1e-5 moves kappa1 by less than 1e-3 of itself (simulated strip)
FTOL = 1e-5
MAX_EVALUATIONS = 100
ROBUST_SCALE_SIGMAS = 2.0  # soft-L1 scale once residuals are in observation sigmas
# the scale gauge (second keyframe's along-track position), model units: kappa1 does not
# depend on the scale, so a soft gauge is enough and keeps the problem well conditioned
SCALE_GAUGE_SIGMA = 1e-3
RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))
CAMERA_PARAMS = 6  # rotation vector (rad) and centre (model units)


@dataclass(frozen=True)
class AdjustmentResult:
    """kappa1 (paper convention, on top of the points as imaged) with its standard deviation.

    ``rms_px`` is the reprojection RMS of the inliers; ``chi2_red`` the reduced chi-square
    with the observation sigma ``sigma_px`` (robust, from the first solve); ``phi_prior_rms``
    and ``height_prior_rms`` the priors' RMS residuals in their own sigmas (about 1 when the
    flight was as straight and level as assumed).
    """

    kappa1: float
    kappa1_std: float
    cameras: int
    tracks: int
    observations: int
    rms_px: float
    sigma_px: float
    chi2_red: float
    phi_prior_rms: float
    height_prior_rms: float
    converged: bool


@dataclass
class _Chain:
    """Consecutive pairs of one strip: keyframe stamps, initial poses, the priors' inputs."""

    stamps: list[int]
    rotations: list[np.ndarray]
    centres: list[np.ndarray]
    pose_phi: list[float | None]  # per pair: the pose topic's relative phi (rad)


def _chains(pairs: list[PairData]) -> list[tuple[_Chain, list[PairData]]]:
    """Split the window into runs of consecutive pairs of one strip, chained from their first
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
    """Tie points of a run: keypoints linked through consecutive pairs' keypoint indices.

    Returns observations (camera, track, x, y) and, per track, an initial point from the
    first pair that sees it. A keypoint index is unique per keyframe, so a track is the chain
    ``pair k right idx == pair k+1 left idx``.
    """
    cams, tracks, xs, ys, first_seen = [], [], [], [], []
    open_tracks: dict[int, int] = {}  # keypoint index in the current keyframe -> track
    for k, pair in enumerate(run):
        left_cam, right_cam = first_camera + k, first_camera + k + 1
        next_open = {}
        for i, (il, ir) in enumerate(zip(pair.idx_left, pair.idx_right)):
            track = open_tracks.get(int(il))
            if track is None:
                track = len(first_seen)
                first_seen.append((k, i))
                cams.append(left_cam)
                tracks.append(track)
                xs.append(pair.left[i, 0])
                ys.append(pair.left[i, 1])
            cams.append(right_cam)
            tracks.append(track)
            xs.append(pair.right[i, 0])
            ys.append(pair.right[i, 1])
            next_open[int(ir)] = track
        open_tracks = next_open
    return np.array(cams), np.array(tracks), np.column_stack([xs, ys]), first_seen


def _initial_points(run: list[PairData], chain: _Chain, first_seen) -> np.ndarray:
    """Each track's point from the depth below the left camera of the first pair seeing it."""
    points = np.empty((len(first_seen), 3))
    for t, (k, i) in enumerate(first_seen):
        pair = run[k]
        x, y = pair.left[i] * (1.0 + pair.kappa1_applied * np.sum(pair.left[i]**2))
        depth = pair.depth_left[i] if pair.depth_left is not None else 1.0
        if not np.isfinite(depth) or depth <= 0:
            depth = 1.0
        points[t] = chain.centres[k] + pair.scale * depth * chain.rotations[k] @ [x, y, -1.0]
    return points


class _Problem:
    """Unknowns and residuals of one window; the layout of the parameter vector is
    ``[kappa1, kappa2?, per chain: (camera 1..n: rotvec, centre), (line a, c)], points``.
    """

    def __init__(self, pairs: list[PairData], focal_px: float, phi_sigma_rad: float,
                 use_pose_phi: bool, height_sigma_rel: float, with_kappa2: bool,
                 max_tracks: int):
        self.focal_px, self.phi_sigma, self.height_sigma = focal_px, phi_sigma_rad, \
            height_sigma_rel
        self.use_pose_phi = use_pose_phi
        self.n_dist = 2 if with_kappa2 else 1
        self.chains = _chains(pairs)
        self.cam_offset, self.line_offset = [], []   # per chain: first free camera parameter
        cams, tracks, obs, points, self.camera_fixed = [], [], [], [], []
        self.R0, self.C0 = [], []
        n_cam = 0
        n_track = 0
        index = self.n_dist
        for chain, run in self.chains:
            c, t, xy, first_seen = _tracks(run, n_cam)
            cams.append(c)
            tracks.append(t + n_track)
            obs.append(xy)
            points.append(_initial_points(run, chain, first_seen))
            self.R0 += chain.rotations
            self.C0 += chain.centres
            self.camera_fixed += [True] + [False] * (len(chain.stamps) - 1)
            self.cam_offset.append(index - CAMERA_PARAMS)  # camera 0 of the chain is fixed
            index += CAMERA_PARAMS * (len(chain.stamps) - 1)
            self.line_offset.append(index)
            index += 2
            n_cam += len(chain.stamps)
            n_track += len(first_seen)
        self.n_cameras = n_cam
        self.point_offset = index
        self.cams = np.concatenate(cams)
        self.track = np.concatenate(tracks)
        self.obs = np.concatenate(obs)
        self.points0 = np.concatenate(points)
        self._keep_tracks(max_tracks)
        self.n_tracks = len(self.points0)
        self.weight = np.ones(len(self.obs))  # 1 / sigma_px, 0 for trimmed observations
        # which prior each prior residual belongs to, in the order residuals() appends them
        self.prior_group = np.concatenate([
            ['phi'] * (len(ch.stamps) - 1) + ['height'] * len(ch.stamps) + ['gauge']
            for ch, _ in self.chains])
        self.first_cam = np.cumsum([0] + [len(ch.stamps) for ch, _ in self.chains])[:-1]

    def _keep_tracks(self, max_tracks: int) -> None:
        """Keep at most ``max_tracks`` tracks, the longest first (they tie three keyframes
        together), evenly spread over the rest: the solve time grows with the points while
        kappa1's precision saturates (a few thousand points over the image suffice).
        """
        n = len(self.points0)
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
        self.points0 = self.points0[keep]

    @property
    def n_params(self) -> int:
        return self.point_offset + 3 * self.n_tracks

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
        x[self.point_offset:] = self.points0.ravel()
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
        points = x[self.point_offset:].reshape(-1, 3)
        r2 = np.sum(self.obs**2, axis=1)
        factor = 1.0 + x[0] * r2 + (x[1] * r2**2 if self.n_dist == 2 else 0.0)
        ideal = self.obs * factor[:, None]
        local = np.einsum('nji,nj->ni', rotations[self.cams],
                          points[self.track] - centres[self.cams])
        predicted = -local[:, :2] / local[:, 2:3]
        reprojection = ((ideal - predicted) * (self.focal_px * self.weight)[:, None]).ravel()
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
        return np.concatenate([reprojection, priors])

    def sparsity(self) -> lil_matrix:
        n_obs = len(self.obs)
        n_prior = sum(2 * len(ch.stamps) for ch, _ in self.chains)
        sparse = lil_matrix((2 * n_obs + n_prior, self.n_params), dtype=int)
        rows = np.arange(n_obs)
        for axis in range(2):
            r = 2 * rows + axis
            sparse[r, 0] = 1
            if self.n_dist == 2:
                sparse[r, 1] = 1
            for k in range(3):
                sparse[r, self.point_offset + 3 * self.track + k] = 1
        camera_columns = self._camera_columns()
        for cam in range(self.n_cameras):
            cols = camera_columns[cam]
            if cols is None:
                continue
            r = rows[self.cams == cam]
            for col in cols:
                sparse[2 * r, col] = 1
                sparse[2 * r + 1, col] = 1
        row = 2 * n_obs
        for (chain, _), line_offset, first in zip(self.chains, self.line_offset,
                                                  self.first_cam):
            n = len(chain.stamps)
            for j in range(1, n):
                for cam in (first + j - 1, first + j):
                    if camera_columns[cam] is not None:
                        sparse[row, camera_columns[cam][:3]] = 1
                row += 1
            for j in range(n):
                sparse[row, [line_offset, line_offset + 1]] = 1
                if camera_columns[first + j] is not None:
                    sparse[row, camera_columns[first + j][3:]] = 1
                row += 1
            sparse[row, camera_columns[first + 1][3]] = 1
            row += 1
        return sparse

    def _camera_columns(self) -> list[list[int] | None]:
        columns: list[list[int] | None] = []
        for (chain, _), cam_offset in zip(self.chains, self.cam_offset):
            columns.append(None)
            for j in range(1, len(chain.stamps)):
                columns.append(list(range(cam_offset + CAMERA_PARAMS * j,
                                          cam_offset + CAMERA_PARAMS * (j + 1))))
        return columns


def adjust_window(pairs: list[PairData], focal_px: float, kappa1_initial: float,
                  phi_sigma_rad: float, use_pose_phi: bool, height_sigma_rel: float,
                  robust_scale_px: float = 1.0, with_kappa2: bool = False,
                  max_tracks: int = MAX_TRACKS) -> AdjustmentResult | None:
    """Adjust the window's keyframes, tie points and kappa1 (see the module docstring).

    Returns None when the window holds too few tracks. Pairs must have been oriented
    (``ro``, ``depth_left``); runs of consecutive pairs of one strip are chained from their
    first keyframe, and every run shares kappa1.

    A first solve (px, soft-L1 at ``robust_scale_px``) gives the observation sigma (robust)
    and trims gross errors; the second weights the observations by it. The priors keep their
    stated sigmas: widening them to what their residuals show lets a straight nadir strip
    fall into its critical configuration (on Brighton Beach the corner went from -15 to
    -89 px, docs/benchmarks.md); their RMS residuals are reported instead, and a prior the
    residuals contradict is the caller's reason not to trust the estimate.
    """
    problem = _Problem(pairs, focal_px, phi_sigma_rad, use_pose_phi, height_sigma_rel,
                       with_kappa2, max_tracks)
    if problem.n_tracks < MIN_TRACKS:
        return None
    sparsity = problem.sparsity()
    x = problem.initial(kappa1_initial)
    n_obs = len(problem.obs)
    scale = robust_scale_px
    for round_ in range(2):
        result = least_squares(problem.residuals, x, jac_sparsity=sparsity, method='trf',
                               loss='soft_l1', f_scale=scale,
                               x_scale='jac', ftol=FTOL, max_nfev=MAX_EVALUATIONS)
        x = result.x
        inlier = problem.weight > 0
        errors = result.fun[:2 * n_obs].reshape(-1, 2)[inlier] / problem.weight[inlier, None]
        norm = np.hypot(errors[:, 0], errors[:, 1])
        if round_ == 0:
            # the norm of a 2-D Gaussian error is Rayleigh: its median is 1.1774 sigma; the
            # residuals are smaller than the errors by the redundancy (a point seen twice
            # keeps one of its four coordinates)
            redundancy = 1.0 - problem.n_params / (2.0 * n_obs)
            sigma_px = max(float(np.median(norm)) / RAYLEIGH_MEDIAN / np.sqrt(
                max(redundancy, 0.1)), 1e-3)
            keep = np.zeros_like(inlier)
            keep[inlier] = norm <= max(3.0 * robust_scale_px, GROSS_ERROR_SIGMAS * sigma_px)
            problem.weight = np.where(keep, 1.0 / sigma_px, 0.0)
            scale = ROBUST_SCALE_SIGMAS
            continue
    priors = result.fun[2 * n_obs:]
    prior_rms = {group: float(np.sqrt(np.mean(priors[problem.prior_group == group]**2)))
                 if np.any(problem.prior_group == group) else 0.0
                 for group in ('phi', 'height')}
    jac = result.jac.tocsc()
    normal = (jac.T @ jac).tocsc()
    # tracks whose observations were all trimmed leave empty columns: a vanishing ridge
    normal = normal + diags(np.full(problem.n_params, 1e-12 * normal.diagonal().max()))
    unit = np.zeros(problem.n_params)
    unit[0] = 1.0
    used = int(np.sum(problem.weight > 0))
    dof = max(2 * used + len(result.fun) - 2 * n_obs - problem.n_params, 1)
    chi2_red = 2.0 * result.cost / dof
    variance = float(spsolve(normal, unit)[0]) * max(1.0, chi2_red)
    return AdjustmentResult(
        kappa1=float(x[0]), kappa1_std=float(np.sqrt(max(variance, 0.0))),
        cameras=problem.n_cameras, tracks=problem.n_tracks, observations=used,
        rms_px=float(np.sqrt(np.mean(norm**2))), sigma_px=sigma_px, chi2_red=float(chi2_red),
        phi_prior_rms=prior_rms['phi'], height_prior_rms=prior_rms['height'],
        converged=bool(result.success))
