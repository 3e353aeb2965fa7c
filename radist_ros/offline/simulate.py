"""
A simulated UAV strip over textured terrain, seen through a radially distorted camera.

The camera is nadir-looking with its image x axis east and y south (yaw locked north-up, like a
gimbal in that mode), so ``heading_deg`` (compass: 0 north, 90 east) sets the direction of flight
in the image: 0 deg flies along image -y, 90 deg along +x, 45 deg diagonally.

Distortion follows the paper's convention: a pixel at distorted normalized position ``x_d`` shows
the ground along the ideal ray ``x_d (1 + kappa1 r_d^2 + kappa2 r_d^4)`` (``kappa2`` 0 unless
set), so rendering needs no inversion. ``lens`` swaps that correction for another model of
:mod:`radist_ros.core.lens_models` with the same two numbers: the division model
``x_d / (1 - kappa1 r_d^2 - kappa2 r_d^4)`` or the hyperbolic ``x_d exp(kappa1 r_d^2 + kappa2
r_d^4)``, each kappa1 to first order (a lens whose truth is another model).
The true attitude wanders (smooth random process, ``attitude_noise_deg`` 1-sigma per axis); the
published attitude is the true one times an error rotation (``attitude_error_deg`` per axis).

What real flights showed can be switched on (all off by default, so seeded strips stay as they
were): a fixed wing's steady pitch (``pitch_deg``, the optical axis tilted about the across-track
axis) and roll oscillation (``roll_amplitude_deg`` over ``roll_period_s``, about the direction of
flight); GPS noise (``gps_noise_m`` per axis, varying over seconds) and an altitude that drifts
linearly by ``gps_alt_drift_m`` over the flight, in the published poses only; a true altitude
that swings (``altitude_wander_m`` amplitude over ``altitude_wander_period_s``, a sine: an
altitude hold hunting, in the images and the poses alike); a pose origin at
the first camera (``pose_origin='first_camera'``, as VIO odometry starts) instead of on the
ground below it; photo-rate capture (``frame_overlap`` 0.6-0.7, ``frame_period_s`` 1-3 s); and a
low-contrast texture (``texture_contrast`` < 1, early-season NIR fields); farmland
(``terrain='fields'``: few corners but at the fields' edges, faint stripes within them, on
which the KLT tracker holds few points, as on the real Seneca photos); and a rolling shutter
(``line_delay_us`` per image row: row ``v`` is exposed ``(v - cy) line_delay`` after the stamp,
which is the centre row's time, while the camera moves on; its attitude is held at the
stamp's).

With ``strips > 1`` the flight is a lawnmower: parallel strips of ``frames`` images each, flown
alternately out and back ``strip_spacing_m`` apart, joined by half-circle turns in which the
camera banks with the aircraft (up to ``turn_bank_deg``, about the direction of flight) while
the gimbal keeps the yaw north-up; images are taken through the turns at the same period.
"""

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from ..bags import io
from ..bags.messages import (
    CAMERA_INFO_TYPE,
    COMPRESSED_FORMATS,
    COMPRESSED_TYPE,
    IMAGE_ENCODINGS,
    IMAGE_TYPE,
    POSE_TYPES,
)
from ..core.conventions import (
    CONVENTIONS,
    camera_matrix,
    corner_radius_norm,
    kappa1_from_corner_px,
    opencv_k1_from_kappa1,
)
from ..core.keyframes import chord_norm
from ..core.lens_models import Division, Hyperbolic, Kappa

NADIR_NORTH_UP = np.diag([1.0, -1.0, -1.0])  # map_from_optical: x east, y south, z down
T0_NS = 1_700_000_000 * 10**9
FIELD_M = 70.0  # the size of a field of terrain='fields'
STRIPE_PERIOD_M = (1.0, 3.0)  # the range of its tilled stripes' periods
STRIPE_DEPTH = 6.0  # their amplitude, grey levels
TRACK_M = 2.0  # the width of the dark tracks between fields
TERRAINS = ('mixed', 'fields')


@dataclass(frozen=True)
class FlightSpec:
    """What to simulate; lengths in metres, angles in degrees, kappa1 in the paper convention."""

    kappa1: float | None = None
    corner_px: float | None = 15.0
    # r^4 term of the same correction model, x_ideal = x_d (1 + kappa1 r^2 + kappa2 r^4):
    # 0 is the kappa1 lens the method assumes; set it to try a lens it does not model
    kappa2: float = 0.0
    # the correction model of the lens, with (kappa1, kappa2) as its coefficients: 'kappa',
    # 'division' (l1 = -kappa1, l2 = -kappa2: the sign of kappa1 stays the barrel's) or
    # 'hyperbolic' (k1 = kappa1, k2 = kappa2)
    lens: str = 'kappa'
    frames: int = 25
    heading_deg: float = 0.0
    attitude_noise_deg: float = 0.1
    attitude_error_deg: float = 0.05
    relief_m: float = 2.0
    seed: int = 0
    width: int = 1280
    height: int = 960
    focal_px: float = 1100.0
    altitude_m: float = 80.0
    frame_overlap: float = 0.85
    frame_period_s: float = 1.0
    pose_rate_hz: float = 50.0
    image_noise: float = 1.5
    strips: int = 1
    side_overlap: float = 0.6
    turn_bank_deg: float = 25.0
    pitch_deg: float = 0.0
    roll_amplitude_deg: float = 0.0
    roll_period_s: float = 8.0
    gps_noise_m: float = 0.0
    gps_alt_drift_m: float = 0.0
    altitude_wander_m: float = 0.0
    altitude_wander_period_s: float = 20.0
    pose_origin: str = 'ground'
    texture_contrast: float = 1.0
    # the ground's texture: 'mixed' (value noise at four scales with fields, roofs and bushes,
    # rich at every scale) or 'fields' (farmland: fields of about FIELD_M, each one grey with
    # faint tilled stripes, between dark tracks: the Seneca survey's ground)
    terrain: str = 'mixed'
    # straight roads (dark bands ``road_width_m`` wide) at seeded angles across the ground the
    # strip sees: the straight lines of the line-based estimator (set relief_m 0 for them to
    # stay straight in the image)
    roads: int = 0
    road_width_m: float = 2.0
    line_delay_us: float = 0.0
    # a lens that changes in flight (a knock, a hard landing): frames from this index on are
    # imaged with corner_px_after (px at the corner, paper sign); None: one lens throughout
    change_at_frame: int | None = None
    corner_px_after: float = 0.0
    # the first frame's stamp (ns since the Unix epoch, UTC) and the camera's frame id
    # (CameraInfo's and the images' header.frame_id): flights of a fleet
    start_ns: int = T0_NS
    camera_frame: str = 'camera_optical'

    @property
    def strip_spacing_m(self) -> float:
        """Distance between parallel strips: (1 - side overlap) x the across-track footprint."""
        heading = np.radians(self.heading_deg)
        across = NADIR_NORTH_UP.T @ np.array([np.cos(heading), -np.sin(heading), 0.0])
        chord = chord_norm(across[:2], self.width, self.height, self.K)
        return (1.0 - self.side_overlap) * chord * self.altitude_m

    @property
    def K(self) -> np.ndarray:
        return camera_matrix(self.focal_px, self.focal_px, (self.width - 1) / 2,
                             (self.height - 1) / 2)

    def true_kappa1(self) -> float:
        if self.kappa1 is not None:
            return float(self.kappa1)
        return kappa1_from_corner_px(self.corner_px or 0.0, self.width, self.height, self.K)

    def lens_model(self, kappa1: float):
        """Return the lens as a correction model (:mod:`~radist_ros.core.lens_models`)."""
        if self.lens == 'kappa':
            return Kappa(kappa1, self.kappa2)
        if self.lens == 'division':
            return Division(-kappa1, -self.kappa2)
        if self.lens == 'hyperbolic':
            return Hyperbolic(kappa1, self.kappa2)
        raise ValueError(f"lens {self.lens!r}: one of 'kappa', 'division', 'hyperbolic'")

    def kappa1_after_change(self) -> float | None:
        """kappa1 (paper convention) of the frames from ``change_at_frame`` on, or None."""
        if self.change_at_frame is None:
            return None
        return kappa1_from_corner_px(self.corner_px_after, self.width, self.height, self.K)


def _smooth_noise(rng: np.random.Generator, times_s: np.ndarray, knot_s: float,
                  sigma: float) -> np.ndarray:
    """(len(times), 3) smooth random process: a cubic spline through iid N(0, sigma) knots."""
    knots = np.arange(times_s[0] - 2 * knot_s, times_s[-1] + 2 * knot_s, knot_s)
    values = rng.normal(0.0, sigma, size=(len(knots), 3))
    return CubicSpline(knots, values)(times_s)


def _texture(rng: np.random.Generator, shape: tuple[int, int], texel_m: float) -> np.ndarray:
    """uint8 ground texture: multi-scale value noise plus fields, roofs and bushes."""
    h, w = shape
    tex = np.zeros(shape, np.float32)
    for cell_m, amp in ((40.0, 50.0), (8.0, 35.0), (2.0, 25.0), (0.5, 12.0)):
        cell = max(cell_m / texel_m, 1.0)
        grid = rng.random((int(h / cell) + 2, int(w / cell) + 2)).astype(np.float32)
        tex += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
    area_m2 = h * w * texel_m**2
    for _ in range(int(area_m2 / 3.0)):
        centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        size = max(int(rng.uniform(0.1, 1.2) / texel_m), 1)
        value = float(rng.uniform(0, 160))
        if rng.random() < 0.5:
            cv2.circle(tex, centre, size, value, -1)
        else:
            axes = (size, int(size * rng.uniform(0.3, 1.0)))
            box = cv2.boxPoints(((float(centre[0]), float(centre[1])), axes,
                                 float(rng.uniform(0, 180))))
            cv2.fillConvexPoly(tex, box.astype(np.int32), value)
    tex = cv2.GaussianBlur(tex, (0, 0), 0.7)
    lo, hi = np.percentile(tex, [1, 99])
    return np.clip((tex - lo) / (hi - lo) * 215 + 20, 0, 255).astype(np.uint8)


def _fields_texture(rng: np.random.Generator, shape: tuple[int, int],
                    texel_m: float) -> np.ndarray:
    """
    uint8 farmland: fields of about :data:`FIELD_M` with faint stripes, between dark tracks.

    Each field (a cell of a jittered grid's Voronoi diagram) is one grey with tilled stripes
    of its own direction and period (:data:`STRIPE_PERIOD_M`) a few grey levels deep, and a
    faint grain; the tracks between fields are darker, :data:`TRACK_M` wide.
    """
    h, w = shape
    cell = FIELD_M / texel_m
    grid_h, grid_w = int(h / cell) + 2, int(w / cell) + 2
    seeds = (np.stack(np.meshgrid(np.arange(grid_w), np.arange(grid_h)), -1).reshape(-1, 2)
             + rng.uniform(-0.4, 0.4, (grid_h * grid_w, 2))) * cell
    # the nearest seed, among the nine grid cells around, on a grid 8 texels apart
    ys, xs = np.mgrid[0:h:8, 0:w:8]
    points = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    home = np.minimum((points / cell).astype(int), [grid_w - 1, grid_h - 1])
    best, label = np.full(len(points), np.inf), np.zeros(len(points), int)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            k = np.clip(home[:, 1] + dy, 0, grid_h - 1) * grid_w + \
                np.clip(home[:, 0] + dx, 0, grid_w - 1)
            d2 = np.sum((points - seeds[k])**2, axis=1)
            closer = d2 < best
            best[closer], label[closer] = d2[closer], k[closer]
    labels = cv2.resize(label.reshape(ys.shape).astype(np.float32), (w, h),
                        interpolation=cv2.INTER_NEAREST).astype(np.int32)
    n = grid_h * grid_w
    angle = rng.uniform(0.0, np.pi, n)
    period_px = rng.uniform(*STRIPE_PERIOD_M, n) / texel_m
    cols, rows = np.arange(w, dtype=float)[None, :], np.arange(h, dtype=float)[:, None]
    phase = (cols * np.cos(angle)[labels] + rows * np.sin(angle)[labels]) / period_px[labels]
    tex = rng.uniform(70.0, 190.0, n).astype(np.float32)[labels] + \
        STRIPE_DEPTH * np.sin(2.0 * np.pi * phase).astype(np.float32)
    for cell_m, amp in ((20.0, 8.0), (0.5, 4.0)):  # a faint slope of moisture, and grain
        step = max(cell_m / texel_m, 1.0)
        noise = rng.random((int(h / step) + 2, int(w / step) + 2)).astype(np.float32)
        tex += amp * cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    edge = (cv2.Laplacian(labels.astype(np.float32), cv2.CV_32F) != 0).astype(np.uint8)
    track = cv2.dilate(edge, np.ones((int(TRACK_M / texel_m) + 1,) * 2, np.uint8)) > 0
    tex[track] *= 0.5
    return np.clip(cv2.GaussianBlur(tex, (0, 0), 0.7), 0, 255).astype(np.uint8)


class Flight:
    """A rendered strip: ``poses()`` at the pose rate and ``images()`` one frame at a time."""

    def __init__(self, spec: FlightSpec):
        if spec.terrain not in TERRAINS:
            raise ValueError(f'terrain {spec.terrain!r}: one of {", ".join(TERRAINS)}')
        self.spec = spec
        self.kappa1 = spec.true_kappa1()
        rng = np.random.default_rng(spec.seed)
        heading = np.radians(spec.heading_deg)
        self.direction = np.array([np.sin(heading), np.cos(heading), 0.0])
        d_img = NADIR_NORTH_UP.T @ self.direction
        footprint_m = chord_norm(d_img[:2], spec.width, spec.height, spec.K) * spec.altitude_m
        self.speed_mps = (1.0 - spec.frame_overlap) * footprint_m / spec.frame_period_s
        self.right = np.array([self.direction[1], -self.direction[0], 0.0])
        self.strip_s = spec.frame_period_s * spec.frames
        self.turn_radius_m = spec.strip_spacing_m / 2
        self.turn_s = np.pi * self.turn_radius_m / self.speed_mps if spec.strips > 1 else 0.0
        duration = spec.strips * self.strip_s + (spec.strips - 1) * self.turn_s
        self.image_times_s = 0.5 + spec.frame_period_s * np.arange(
            int(round((duration - 0.5) / spec.frame_period_s)) + 1 if spec.strips > 1
            else spec.frames)
        duration = self.image_times_s[-1] + 0.5
        self.pose_times_s = np.arange(0.0, duration + 1e-9, 1.0 / spec.pose_rate_hz)
        all_times = np.concatenate([self.pose_times_s, self.image_times_s])
        order = np.argsort(all_times)
        wander = _smooth_noise(rng, all_times[order], 0.5, np.radians(spec.attitude_noise_deg))
        error = _smooth_noise(rng, all_times[order], 1.0, np.radians(spec.attitude_error_deg))
        inverse = np.empty_like(order)
        inverse[order] = np.arange(len(order))
        wander, error = wander[inverse], error[inverse]
        n_pose = len(self.pose_times_s)
        self._pose_wander, self._image_wander = wander[:n_pose], wander[n_pose:]
        self._pose_error = error[:n_pose]
        self._setup_ground(rng)

    def position(self, t_s: float | np.ndarray) -> np.ndarray:
        """Camera centre (m, ENU map) at time ``t_s`` after the start, with its altitude swing."""
        t = np.asarray(t_s, float)
        spec = self.spec
        swing = spec.altitude_wander_m * np.sin(2 * np.pi * t / spec.altitude_wander_period_s)
        if spec.strips == 1:
            start = -self.direction * self.speed_mps * self.image_times_s[-1] / 2
            position = start + np.multiply.outer(t, self.direction * self.speed_mps) + \
                np.array([0.0, 0.0, spec.altitude_m])
        else:
            position = self._lawnmower(t)[0]
        return position + np.multiply.outer(swing, np.array([0.0, 0.0, 1.0]))

    def _lawnmower(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), unit direction of flight and bank angle (rad) along a lawnmower."""
        v, radius, period = self.speed_mps, self.turn_radius_m, self.strip_s + self.turn_s
        k = np.clip(np.floor(t / period), 0, self.spec.strips - 1)
        local = t - k * period
        sign = np.where(k % 2 == 0, 1.0, -1.0)[..., None]
        d = sign * self.direction
        start = (-self.direction * v * self.strip_s / 2 * sign
                 + self.right * (2 * radius * k)[..., None])
        in_turn = (local > self.strip_s) & (k < self.spec.strips - 1)
        theta = np.where(in_turn, (local - self.strip_s) * v / radius, 0.0)[..., None]
        along = np.minimum(local, self.strip_s)[..., None] * v
        strip_end = start + d * along
        turn_offset = self.right * radius * (1 - np.cos(theta)) + d * radius * np.sin(theta)
        position = strip_end + np.where(in_turn[..., None], turn_offset, 0.0)
        direction = np.where(in_turn[..., None],
                             d * np.cos(theta) + self.right * np.sin(theta), d)
        bank = np.where(in_turn, np.radians(self.spec.turn_bank_deg) * np.sin(theta[..., 0]), 0.0)
        return position + np.array([0.0, 0.0, self.spec.altitude_m]), direction, bank

    def true_rotation(self, t_s: float, wander_rotvec: np.ndarray) -> np.ndarray:
        """
        Return the true map_from_optical at ``t_s``.

        Wander x bank and roll (about the direction of flight) x pitch (about the across-track
        axis, right-handed about the right wing) x nadir.
        """
        spec = self.spec
        rot = Rotation.from_rotvec(wander_rotvec).as_matrix()
        direction, bank = self.direction, 0.0
        if spec.strips > 1:
            _, direction, bank = self._lawnmower(np.asarray(t_s, float))
            bank = float(bank)
        bank += np.radians(spec.roll_amplitude_deg) * np.sin(2 * np.pi * t_s / spec.roll_period_s)
        if bank:
            rot = rot @ Rotation.from_rotvec(bank * direction).as_matrix()
        if spec.pitch_deg:
            right = np.array([direction[1], -direction[0], 0.0])
            rot = rot @ Rotation.from_rotvec(np.radians(spec.pitch_deg) * right).as_matrix()
        return rot @ NADIR_NORTH_UP

    def turn_frames(self) -> list[int]:
        """Return the indices of the images taken while banked in a turn (|bank| > 0)."""
        if self.spec.strips == 1:
            return []
        return [i for i, t in enumerate(self.image_times_s)
                if abs(float(self._lawnmower(np.asarray(t))[2])) > 0]

    def _setup_ground(self, rng: np.random.Generator) -> None:
        spec = self.spec
        self.texel_m = spec.altitude_m / spec.focal_px
        half_diag = np.hypot(spec.width, spec.height) / 2 / spec.focal_px * spec.altitude_m
        margin = half_diag * 1.3 + 3 * spec.relief_m + 5.0
        ends = self.position(np.linspace(0.0, self.image_times_s[-1] + 0.5, 200))[:, :2]
        self.x0, self.y1 = ends[:, 0].min() - margin, ends[:, 1].max() + margin
        x1, y0 = ends[:, 0].max() + margin, ends[:, 1].min() - margin
        shape = (int((self.y1 - y0) / self.texel_m) + 1, int((x1 - self.x0) / self.texel_m) + 1)
        self.texture = (_fields_texture if spec.terrain == 'fields' else _texture)(
            rng, shape, self.texel_m)
        if spec.texture_contrast != 1.0:
            mid = np.float32(128.0)
            self.texture = np.clip(mid + spec.texture_contrast * (self.texture - mid), 0,
                                   255).astype(np.uint8)
        cell = 15.0 / self.texel_m
        coarse = rng.normal(size=(int(shape[0] / cell) + 2, int(shape[1] / cell) + 2))
        self.height_cell_m = 15.0
        self.heights = (spec.relief_m * coarse / max(np.abs(coarse).max(), 1e-9)).astype(
            np.float32)
        self._draw_roads(rng, ends)
        u, v = np.meshgrid(np.arange(spec.width, dtype=np.float64),
                           np.arange(spec.height, dtype=np.float64))
        x = (u - spec.K[0, 2]) / spec.focal_px
        y = (v - spec.K[1, 2]) / spec.focal_px
        r2 = x**2 + y**2

        def rays(kappa1):
            scale = spec.lens_model(kappa1).scale(r2)[0]
            return np.stack([x * scale, y * scale, np.ones_like(x)], axis=-1).reshape(-1, 3)

        self._rays = rays(self.kappa1)
        after = spec.kappa1_after_change()
        self._rays_after = rays(after) if after is not None else self._rays

    def _draw_roads(self, rng: np.random.Generator, track_m: np.ndarray) -> None:
        """Paint ``roads`` straight dark bands through points along the track, any angle."""
        spec = self.spec
        length_px = 4 * max(self.texture.shape)
        for _ in range(spec.roads):
            east, north = track_m[int(rng.integers(0, len(track_m)))] + rng.normal(0, 20, 2)
            angle = rng.uniform(0, np.pi)
            centre = np.array([(east - self.x0) / self.texel_m, (self.y1 - north) / self.texel_m])
            step = length_px * np.array([np.cos(angle), np.sin(angle)])
            cv2.line(self.texture, tuple(int(v) for v in centre - step),
                     tuple(int(v) for v in centre + step), int(rng.uniform(15, 45)),
                     max(int(spec.road_width_m / self.texel_m), 1), cv2.LINE_AA)

    def _ground_height(self, east: np.ndarray, north: np.ndarray) -> np.ndarray:
        col = ((east - self.x0) / self.height_cell_m).astype(np.float32)
        row = ((self.y1 - north) / self.height_cell_m).astype(np.float32)
        return cv2.remap(self.heights, col, row, cv2.INTER_CUBIC,
                         borderMode=cv2.BORDER_REFLECT)

    def render(self, index: int, rng: np.random.Generator) -> np.ndarray:
        """uint8 image of frame ``index`` (true attitude, distorted camera, sensor noise)."""
        spec = self.spec
        rot = self.true_rotation(self.image_times_s[index], self._image_wander[index])
        rows = np.arange(spec.height, dtype=float) - spec.K[1, 2]
        # (height, 1, 3): each row's camera centre (the same for all rows without a rolling
        # shutter)
        centre = self.position(self.image_times_s[index]
                               + rows * spec.line_delay_us * 1e-6)[:, None, :]
        changed = spec.change_at_frame is not None and index >= spec.change_at_frame
        rays = (self._rays_after if changed else self._rays) @ rot.T
        dz = rays[:, 2].reshape(spec.height, spec.width)
        dx = rays[:, 0].reshape(spec.height, spec.width)
        dy = rays[:, 1].reshape(spec.height, spec.width)
        ground = np.zeros_like(dz, dtype=np.float32)
        for _ in range(4):
            t = (ground - centre[..., 2]) / dz
            east, north = centre[..., 0] + t * dx, centre[..., 1] + t * dy
            ground = self._ground_height(east, north)
        col = ((east - self.x0) / self.texel_m).astype(np.float32)
        row = ((self.y1 - north) / self.texel_m).astype(np.float32)
        image = cv2.remap(self.texture, col, row, cv2.INTER_LINEAR).astype(np.float32)
        image += rng.normal(0.0, spec.image_noise, image.shape).astype(np.float32)
        return np.clip(image, 0, 255).astype(np.uint8)

    def images(self):
        """Yield (stamp_ns, uint8 image) for every frame."""
        rng = np.random.default_rng(self.spec.seed + 1)
        for i, t in enumerate(self.image_times_s):
            yield self.spec.start_ns + int(round(t * 1e9)), self.render(i, rng)

    def published_positions(self) -> np.ndarray:
        """
        Pose positions (m) as the pose topic gives them.

        The true camera centres with the GPS noise and altitude drift of the spec, relative to the
        pose origin.
        """
        spec = self.spec
        positions = self.position(self.pose_times_s)
        if spec.gps_noise_m:  # slowly varying, as GPS errors are: knots 5 s apart
            noise_rng = np.random.default_rng(spec.seed + 2)  # apart from the scene's draws
            positions = positions + _smooth_noise(noise_rng, self.pose_times_s, 5.0,
                                                  spec.gps_noise_m)
        if spec.gps_alt_drift_m:
            positions[:, 2] += spec.gps_alt_drift_m * self.pose_times_s / self.pose_times_s[-1]
        if spec.pose_origin == 'first_camera':
            positions = positions - self.position(self.image_times_s[0])
        return positions

    def poses(self):
        """Yield (stamp_ns, position_m, published map_from_optical) at the pose rate."""
        positions = self.published_positions()
        for i, t in enumerate(self.pose_times_s):
            true = self.true_rotation(t, self._pose_wander[i])
            published = Rotation.from_rotvec(self._pose_error[i]).as_matrix() @ true
            yield self.spec.start_ns + int(round(t * 1e9)), positions[i], published

    def corner_distortion_px(self) -> float:
        """Return the lens's ``r_ideal - r_dist`` at the image corner (px, + barrel)."""
        spec = self.spec
        radius = corner_radius_norm(spec.width, spec.height, spec.K)
        factor = spec.lens_model(self.kappa1).scale(np.array([radius**2]))[0][0]
        return float((factor - 1.0) * radius * spec.focal_px)

    def truth(self) -> dict:
        """Return the known answer, with its conventions spelled out."""
        spec = self.spec
        return {
            'kappa1': self.kappa1,
            'kappa1_convention': CONVENTIONS['kappa1'],
            'kappa2': spec.kappa2,
            'lens': spec.lens,
            'corner_distortion_px': self.corner_distortion_px(),
            'k1_opencv': opencv_k1_from_kappa1(self.kappa1, spec.width, spec.height, spec.K),
            'camera': {'width': spec.width, 'height': spec.height, 'K': spec.K.tolist()},
            'speed_mps': self.speed_mps,
            'strips': spec.strips,
            'turn_frames': self.turn_frames(),
            'spec': asdict(spec),
            'change': self._change_truth(),
        }

    def _change_truth(self) -> dict | None:
        """Where the lens changes and to what, or None: the truth of a change test."""
        spec = self.spec
        after = spec.kappa1_after_change()
        if after is None:
            return None
        index = spec.change_at_frame
        return {'at_frame': index,
                'stamp_ns': self.spec.start_ns + int(round(self.image_times_s[index] * 1e9))
                if index < len(self.image_times_s) else None,
                'kappa1_after': after,
                'corner_distortion_px_after': spec.corner_px_after,
                'k1_opencv_after': opencv_k1_from_kappa1(after, spec.width, spec.height,
                                                         spec.K)}


IMAGE_TOPIC = '/camera/image_raw'
CAMERA_INFO_TOPIC = '/camera/camera_info'
POSE_TOPIC = '/camera/pose'


def write_flight_bag(flight: Flight, out: Path, storage: str = 'mcap', encoding: str = 'mono8',
                     *, D=(0.0, 0.0, 0.0, 0.0, 0.0), pose_type: str = POSE_TYPES[0],
                     pose_msg=None, image_msg=None, with_poses: bool = True,
                     with_images: bool = True, with_camera_info: bool = True) -> Path:
    """
    Write the flight as a bag at ``out`` and its truth beside it (:func:`truth_path`).

    Return ``out``. The one writer of simulated flights (CLI, tests and benchmarks).

    ``storage``: mcap or sqlite3 (rosbag2 folder) or ros1 (``.bag`` file). ``encoding``: an
    Image encoding of :data:`~radist_ros.bags.IMAGE_ENCODINGS` on ``/camera/image_raw``, or
    ``jpeg`` / ``png`` as CompressedImage on ``/camera/image_raw/compressed``. Also
    ``/camera/camera_info`` (K set, plumb_bob ``D``) 1 ns before each image and ``/camera/pose``
    (PoseStamped of the camera optical frame in ``map``, ENU) at the pose rate.

    Tests replace messages to inject what real stacks send: ``pose_msg(i, stamp_ns,
    position_m, map_from_optical)`` returns the i-th pose message, of type ``pose_type``, and
    ``image_msg(i, stamp_ns, gray)`` the i-th image message; ``with_poses``, ``with_images``
    and ``with_camera_info`` leave a topic out.
    """
    spec = flight.spec
    compressed = encoding in COMPRESSED_FORMATS
    if not compressed and encoding not in IMAGE_ENCODINGS:
        raise ValueError(f'unknown encoding {encoding!r}')
    image_topic = IMAGE_TOPIC + ('/compressed' if compressed else '')
    image_type = COMPRESSED_TYPE if compressed else IMAGE_TYPE
    poses = list(flight.poses()) if with_poses else []

    def default_image(i, stamp, gray):
        return (io.compressed_msg(stamp, gray, spec.camera_frame, image_format=encoding)
                if compressed else io.image_msg(stamp, gray, spec.camera_frame, encoding=encoding))

    make_pose = pose_msg or (lambda i, stamp, position, rot: io.pose_msg(stamp, position, rot))
    make_image = image_msg or default_image
    with io.BagWriter(out, storage) as writer:
        pose_i = 0

        def write_poses(until_ns):
            nonlocal pose_i
            while pose_i < len(poses) and poses[pose_i][0] <= until_ns:
                writer.write(POSE_TOPIC, pose_type, poses[pose_i][0],
                             make_pose(pose_i, *poses[pose_i]))
                pose_i += 1

        for i, (stamp, image) in enumerate(flight.images() if with_images else ()):
            write_poses(stamp)
            if with_camera_info:
                info = io.camera_info_msg(stamp - 1, spec.width, spec.height, spec.K, D,
                                          spec.camera_frame)
                writer.write(CAMERA_INFO_TOPIC, CAMERA_INFO_TYPE, stamp - 1, info)
            writer.write(image_topic, image_type, stamp, make_image(i, stamp, image))
        write_poses(float('inf'))
    truth_path(out).write_text(json.dumps(flight.truth(), indent=1))
    return Path(out)


def truth_path(bag: Path) -> Path:
    """Where the simulator writes a bag's truth: ``<bag>.truth.json`` beside it."""
    return Path(str(bag).rstrip('/') + '.truth.json')
