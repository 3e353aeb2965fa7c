"""
The monitor pipeline: frames, poses and intrinsics in; pair records and estimates out.

ROS-free and single-threaded: the rclpy node and the bag replay both feed one :class:`Pipeline`.
A frame waits (in a short queue) until a pose at or after its stamp has arrived, so that the pose
can be interpolated; :meth:`Pipeline.flush` processes what is left at the end of a bag.
"""

from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from .chaining import StripState, scale_transfer
from .change import ChangeDetector
from .conventions import (
    camera_matrix,
    corner_distortion_px,
    kappa1_from_corner_px,
    norm_from_px,
    phi_omega_kappa_from_rotation,
    photo_relative_rotation,
    rotation_about_z,
    rotation_from_phi_omega_kappa,
    tilt_from_nadir_rad,
)
from .estimation import Hysteresis, decide_attitude_reference
from .features import FULL_RESOLUTION_INTERVAL_S, FeatureMatcher, Features, Matches
from .keyframes import KeyframeSelector, chord_norm
from .orientation import (
    align_points,
    baseline_angle_rad,
    essential_geometry,
    essential_start,
    solve_relative_orientation,
    triangulate_depths,
)
from .params import Params
from .poses import CameraPose, PoseBuffer
from .records import (
    Camera,
    Estimate,
    LensChangeRecord,
    PairData,
    PairRecord,
    Rejection,
    SideMatch,
)
from .refinement import image_scale_baseline, orient_pair
from .tracking import KltTracker
from .window import estimate_window, reference_sigma_rad

# poses kept for interpolation: far more than a frame waits for its pose (max_pending_frames
# frames) and than any gap max_pose_gap_s allows, while bounding memory on long flights
POSE_SPAN_S = 30.0
# A pair cannot tilt one optical axis against the other by more than the two tilts from nadir
# together (triangle inequality on the sphere), nor climb or crab by more than half its forward
# base. Beyond these the orientation is false - the mirror solution of near-planar ground, or
# matches on moving water - and would bend the strip's trend.
MAX_BASE_RATIO = 0.5
ATTITUDE_SLACK_SIGMAS = 3.0
# ... but a pair may always turn this far, so that a gimbal publishing its commanded angle
# (tilt ~0 while the camera tilts a few degrees) cannot starve the strip
MIN_RELATIVE_TILT_BOUND_DEG = 5.0
# what confirms a gap or a turn that the pose predicted ('' = the images turned)
STRIP_BREAKS = ('textureless', 'few_matches', 'no_parallax', '')
# side matches (photo regime): the keyframes kept for them, bounded memory (SIFT descriptors
# kept as bytes, 2 MB per photo at 16000 keypoints). A lawnmower survey flies the strip beside
# the current one just before it, so its keyframe beside the current one is at most two strips'
# length back: 40 keyframes cover strips of 20
SIDE_KEYFRAMES = 40
SIDE_MATCHES_PER_KEYFRAME = 2  # the nearest keyframes of other strips, each matched
# a keyframe of another strip is beside this one when their centres are closer than this
# fraction of the footprint's longer side (m, from the height above ground)
SIDE_REACH = 0.6


@dataclass
class _Keyframe:
    stamp_ns: int
    features: Features
    pose: CameraPose


@dataclass(frozen=True)
class _SideKeyframe:
    """A keyframe kept for side matches: its features, position (m) and strip frame."""

    stamp_ns: int
    features: Features  # SIFT's descriptors (whole numbers 0-255 in float32) kept as bytes
    position_m: np.ndarray
    strip_id: int
    angle_rad: float
    sift: bool

    @staticmethod
    def keep(keyframe: '_Keyframe', strip_id: int, angle_rad: float) -> '_SideKeyframe':
        """Keep ``keyframe`` with SIFT descriptors as bytes: a quarter of the memory."""
        d = keyframe.features.descriptors
        sift = d is not None and d.dtype == np.float32
        features = Features(keyframe.features.points_px, d.astype(np.uint8)) if sift \
            else keyframe.features
        return _SideKeyframe(keyframe.stamp_ns, features, keyframe.pose.position_m.copy(),
                             strip_id, angle_rad, sift)

    def matchable(self) -> Features:
        """Return the features as the matcher takes them (FLANN's kd-trees take float32)."""
        if not self.sift:
            return self.features
        return Features(self.features.points_px, self.features.descriptors.astype(np.float32))


@dataclass
class _Candidate:
    """
    The newest frame skipped for too much overlap (``overlap`` with the last keyframe).

    The keyframe to fall back on when the next frame is farther from the target overlap (look-back;
    one image is kept).
    """

    stamp_ns: int
    gray: np.ndarray
    pose: CameraPose
    overlap: float = float('nan')
    features: Features | None = None


@dataclass
class _Strip:
    strip_id: int
    before_last: _Keyframe | None = None  # the keyframe before the last one (skip matches)
    angle_rad: float | None = None
    state: StripState = field(default_factory=StripState.start)
    last_pair: PairData | None = None


class Pipeline:
    """
    Feed with :meth:`set_camera`, :meth:`add_pose`, :meth:`add_image`.

    Each returns events (:class:`Rejection`, :class:`PairRecord`, :class:`Estimate`).

    ``on_pair`` is called with every pair the window takes, as the pipeline keeps it (its
    orientation is refined in place later): a replay's post-flight analysis keeps them all.
    """

    def __init__(self, params: Params, camera: Camera | None = None,
                 on_pair: Callable[[PairData], None] | None = None):
        self.params = params
        self._on_pair = on_pair
        # video rate, and photos less than FULL_RESOLUTION_INTERVAL_S apart: KLT tracks ('klt'),
        # or descriptors; photos seconds apart: always descriptors (SIFT for 'klt'), as tracks
        # do not bridge their changes of light and attitude
        klt = params.feature_method == 'klt'
        self.tracker = KltTracker(params.max_features, params.feature_scale,
                                  params.ransac_threshold_px, params.min_matches) if klt else None
        self.matcher = FeatureMatcher('sift' if klt else params.feature_method,
                                      params.max_features, 0.0 if klt else params.feature_scale,
                                      params.ratio_test, params.ransac_threshold_px,
                                      params.min_matches, params.contrast_clip)
        self.regime_chosen = False  # two frames in a row were keyframes (_choose_photo_regime)
        self.photos_tracked = False  # ... less than 2 s apart, and tracked (until they fail)
        self.photo_rate = False  # ... or described: max_features_photo
        self._photo_interval_s = 0.0
        self.photo_seconds_apart = False  # ... and seconds apart: time for full resolution
        self.poses = PoseBuffer(POSE_SPAN_S, params.max_pose_gap_s, params.mount_xyzw,
                                params.mount_xyz_m)
        self.camera: Camera | None = None
        self.selector: KeyframeSelector | None = None
        self.window: deque[PairData] = deque(maxlen=params.window_pairs)
        self.hysteresis = Hysteresis(params.hysteresis_on, params.hysteresis_off)
        self.frames_received = 0
        self.keyframes = 0
        self.frames_skipped = 0
        self.frames_dropped = 0
        self.frames_rejected: Counter[str] = Counter()
        self.poses_rejected: Counter[str] = Counter()
        self.latest_estimate: Estimate | None = None
        self.tilt_margin_deg = 0.0
        self._change: ChangeDetector | None = None  # made with the camera (its corner scale)
        self._since_change = False  # the window restarted at a lens change
        self._pending: deque[tuple[int, np.ndarray]] = deque()
        self._last_image_ns: int | None = None
        self._previous: _Keyframe | None = None
        self._previous_gray: np.ndarray | None = None  # its image, for the photo regime's switch
        self._candidate: _Candidate | None = None
        self._last_frame_ns: int | None = None  # the frame _process saw before this one
        self._strip: _Strip | None = None
        self._strip_count = 0
        self._side: deque[_SideKeyframe] = deque(maxlen=SIDE_KEYFRAMES)
        if camera is not None:
            self.set_camera(camera)

    # -- inputs -------------------------------------------------------------------------------
    def set_camera(self, camera: Camera) -> None:
        """Set or update the intrinsics (a change of K or D restarts the window)."""
        if self.camera is not None and np.array_equal(camera.K, self.camera.K) and \
                np.array_equal(camera.D, self.camera.D) and \
                (camera.width, camera.height) == (self.camera.width, self.camera.height):
            return
        if self.camera is not None:
            self.reset()
        p = self.params
        self.camera = camera
        self.selector = KeyframeSelector(camera.width, camera.height, camera.K, p.max_tilt_deg,
                                         p.target_overlap, p.min_overlap,
                                         p.max_heading_change_deg, p.ground_altitude_m)
        self._change = ChangeDetector(
            kappa1_from_corner_px(p.change_min_corner_px, camera.width, camera.height,
                                  camera.K), p.change_false_alarms_per_1000, p.window_pairs) \
            if p.change_detection else None

    def add_pose(self, stamp_ns: int, position_m, quaternion_xyzw,
                 attitude_known: bool = True, attitude_sigma_deg: float | None = None) -> list:
        """
        Buffer a pose of the pose frame (mount applied here); process frames it unblocks.

        A pose whose ``attitude_known`` is false gives the position only: the tilt and yaw tests
        and the phi reference then rest on the images. ``attitude_sigma_deg`` is the rotation
        sigma its covariance states (None: ``attitude_accuracy_deg``); the plausibility of a
        pair's relative tilt allows for it.
        """
        reason = self.poses.add(stamp_ns, position_m, quaternion_xyzw, attitude_known,
                                attitude_sigma_deg)
        if reason:
            self.poses_rejected[reason] += 1
        return self._drain(final=False)

    def add_image(self, stamp_ns: int, gray: np.ndarray) -> list:
        """Queue an 8-bit grayscale frame; it is processed once its pose can be interpolated."""
        self.frames_received += 1
        if self._last_image_ns is not None and stamp_ns <= self._last_image_ns:
            return [self._reject(stamp_ns, 'out_of_order')]
        self._last_image_ns = stamp_ns
        self._pending.append((stamp_ns, gray))
        while len(self._pending) > self.params.max_pending_frames:  # poses lag: oldest goes
            self._pending.popleft()
            self.frames_dropped += 1
        return self._drain(final=False)

    def reject_frame(self, stamp_ns: int, reason: str) -> Rejection:
        """Count a frame an adapter could not decode (bad encoding, size mismatch...)."""
        self.frames_received += 1
        return self._reject(stamp_ns, reason)

    def flush(self) -> list:
        """
        Process every queued frame with the poses there are (end of a bag).

        A frame skipped last for its overlap becomes the strip's last keyframe.
        """
        events = self._drain(final=True)
        candidate, self._candidate = self._candidate, None
        if candidate is not None:
            self.frames_skipped -= 1
            events += self._keyframe(candidate, new_strip=False)
        return events

    def with_params(self, params: Params) -> 'Pipeline':
        """
        Make a new pipeline on ``params`` that keeps this one's camera and counters.

        A new pipeline on ``params`` (an empty window) that keeps this one's camera and its
        frame and pose counters, so a parameter change does not reset what users watch.
        """
        new = Pipeline(params, self.camera, self._on_pair)
        new.frames_received, new.keyframes = self.frames_received, self.keyframes
        new.frames_skipped, new.frames_dropped = self.frames_skipped, self.frames_dropped
        new.frames_rejected = self.frames_rejected.copy()
        new.poses_rejected = self.poses_rejected.copy()
        return new

    def reset(self) -> None:
        """Forget the window, the strips and the verdict (e.g. after a lens change)."""
        self.window.clear()
        self.hysteresis.reset()
        self._pending.clear()
        self._previous = None
        self._candidate = None
        self._strip = None
        self._side.clear()
        self.latest_estimate = None
        self.tilt_margin_deg = 0.0
        if self.selector is not None:
            self.selector.reset()
        if self._change is not None:
            self._change.reset()
        self._since_change = False

    # -- processing ---------------------------------------------------------------------------
    def _reject(self, stamp_ns: int, reason: str) -> Rejection:
        self.frames_rejected[reason] += 1
        return Rejection(stamp_ns, reason)

    def _drain(self, final: bool) -> list:
        events = []
        while self._pending and (final or self.poses.covers(self._pending[0][0])):
            stamp_ns, gray = self._pending.popleft()
            events += self._process(stamp_ns, gray)
        return events

    def _ensure_camera(self, gray: np.ndarray) -> bool:
        p = self.params
        if self.camera is None and p.fx > 0 and p.fy > 0:
            self.set_camera(Camera(gray.shape[1], gray.shape[0],
                                   camera_matrix(p.fx, p.fy, p.cx, p.cy)))
        return self.camera is not None

    def _photo(self, points_px: np.ndarray) -> np.ndarray:
        """Pixels to photogrammetric normalized coordinates (y up), prior calibration removed."""
        cam = self.camera
        if cam.has_prior:
            norm = cv2.undistortPoints(points_px.reshape(-1, 1, 2), cam.K,
                                       np.asarray(cam.D, float)).reshape(-1, 2)
        else:
            norm = norm_from_px(points_px, cam.K)
        return norm * np.array([1.0, -1.0])

    def _process(self, stamp_ns: int, gray: np.ndarray) -> list:
        p = self.params
        frame_before_ns, self._last_frame_ns = self._last_frame_ns, stamp_ns
        if not self._ensure_camera(gray):
            return [self._reject(stamp_ns, 'no_camera_info')]
        if gray.shape != (self.camera.height, self.camera.width):
            return [self._reject(stamp_ns, 'size_mismatch')]
        pose = self.poses.at(stamp_ns)
        if isinstance(pose, str):
            return [self._reject(stamp_ns, pose)]
        decision = self.selector.decide(pose, self.tilt_margin_deg)
        if decision.action == 'reject':
            return [self._reject(stamp_ns, decision.reason)]
        if decision.action == 'skip':
            self.frames_skipped += 1
            self._candidate = _Candidate(stamp_ns, gray, pose, decision.overlap)
            return []
        candidate, self._candidate = self._candidate, None
        if candidate is not None and decision.reason in ('', 'gap') and \
                abs(candidate.overlap - p.target_overlap) <= \
                abs(decision.overlap - p.target_overlap):
            # the frame skipped just above the target overlap is nearer to it than this one
            # (or this one falls below min_overlap, a gap that would end the strip): the
            # skipped one becomes the keyframe, then this one is decided again against it
            self.frames_skipped -= 1
            events = self._keyframe(candidate, new_strip=False)
            return events + self._process(stamp_ns, gray)
        if not self.regime_chosen and self._previous is not None and \
                self._previous.stamp_ns == frame_before_ns:
            # the frame before must have been taken: a video strip's last keyframe before a
            # turn, then the refused frames of the turn, then the next strip's first one, is not
            # two keyframes in a row
            self._choose_photo_regime((stamp_ns - self._previous.stamp_ns) / 1e9)
        # a gap or a yaw turn predicted from the pose attitude is checked on the images: the
        # strip ends only if this frame does not pair with the last keyframe as a straight,
        # overlapping continuation
        verify = decision.reason if decision.reason in ('gap', 'yaw') else ''
        return self._keyframe(_Candidate(stamp_ns, gray, pose), decision.new_strip and not verify,
                              measure_overlap=decision.reason == 'unknown_height',
                              verify_strip=verify)

    def _choose_photo_regime(self, interval_s: float) -> None:
        """
        Choose how photos are matched, once: two frames in a row are keyframes, interval_s apart.

        Photos less than :data:`FULL_RESOLUTION_INTERVAL_S` apart keep the KLT tracker ('klt'):
        their keyframes are as far apart in the image as video-rate ones, which it follows; on
        20 seeded strips of 1 Hz photos at 70 % overlap it took 54 ms per keyframe where SIFT
        took 326, and erred 0.07 % (median) where SIFT erred 0.20 % (docs/benchmarks.md).
        Otherwise, or once tracks fail to bridge two such photos (:meth:`_describe_photos`),
        descriptors. Chosen once, so that a frame lost later does not switch a 1 Hz stream to
        full-resolution SIFT.
        """
        self.regime_chosen, self._photo_interval_s = True, interval_s
        if self.tracker is not None and interval_s < FULL_RESOLUTION_INTERVAL_S:
            self.photos_tracked = True
            return
        self._describe_photos()
        if self._previous_gray is not None:  # the first photo, as the rest are detected
            self._previous.features = self.matcher.extract(self._previous_gray)

    def _describe_photos(self) -> None:
        """
        Match photos by descriptors from now on.

        With the photo-rate budget ``max_features_photo`` (fewer keypoints fall in the shared
        area of photos at 60-70 % overlap), the contrast normalisation of every photo (survey
        fields are faint in places) and, for photos seconds apart, time for full resolution.
        Tracked photos switch here when a pair's tracks fail: real photos of a fixed wing
        (Seneca, re-timed a second apart) kept 0-18 tracks per pair where 30 are needed.
        """
        self.photos_tracked, self.photo_rate = False, True
        self.matcher.use_photo_regime(self.params.max_features_photo, self.camera.width,
                                      self._photo_interval_s)
        self.photo_seconds_apart = self._photo_interval_s >= FULL_RESOLUTION_INTERVAL_S

    def _keyframe(self, frame: _Candidate, new_strip: bool, measure_overlap: bool = False,
                  verify_strip: str = '') -> list:
        """
        Extract the frame's features.

        Start a strip with it or pair it with the last one (``verify_strip``: and start a strip
        with it if they do not pair).
        """
        previous = None if new_strip else self._previous
        features = frame.features
        if features is None or self._tracking != (features.descriptors is None):
            features = self._extract(frame.gray, frame.stamp_ns, previous)
        if len(features.points_px) < self.params.min_matches:
            return [self._reject(frame.stamp_ns, 'textureless')]
        keyframe = _Keyframe(frame.stamp_ns, features, frame.pose)
        if new_strip or self._previous is None or self._strip is None:
            self._start_strip(keyframe)
            events = []
        elif measure_overlap:
            events = self._add_pair(keyframe, skip_above=self.params.target_overlap,
                                    gray=frame.gray)
        else:
            events = self._add_pair(keyframe, verify_strip=verify_strip)
        if self._previous is keyframe:
            self._previous_gray = frame.gray
        return events

    @property
    def _tracking(self) -> bool:
        """Keyframes are tracked (KLT at video rate), not matched by descriptors."""
        return self.tracker is not None and not self.photo_rate

    def _extract(self, gray: np.ndarray, stamp_ns: int, previous: _Keyframe | None) -> Features:
        """Give a keyframe-to-be its features: tracked from ``previous`` or described."""
        if self._tracking:
            return self.tracker.extract(gray, previous.features if previous else None,
                                        stamp_ns)
        return self.matcher.extract(gray)

    def _describe(self, keyframe: _Keyframe) -> None:
        """
        Descriptors for a keyframe that was tracked, from the image it keeps.

        A keyframe tracked at video rate and matched after the switch to the photo regime.
        """
        if keyframe.features.descriptors is None and keyframe.features.gray is not None:
            keyframe.features = self.matcher.extract(keyframe.features.gray)

    def _match(self, left: _Keyframe, right: _Keyframe) -> Matches:
        """Match two keyframes, by tracks at video rate, else by descriptors."""
        if self._tracking:
            return self.tracker.match(left.features, right.features)
        self._describe(left)
        self._describe(right)
        return self.matcher.match(left.features, right.features)

    def _start_strip(self, keyframe: _Keyframe) -> None:
        self._strip_count += 1
        self._strip = _Strip(self._strip_count)
        self._previous = keyframe
        self.selector.accept(keyframe.pose, new_strip=True)
        self.keyframes += 1

    def _add_pair(self, keyframe: _Keyframe, skip_above: float | None = None,
                  gray: np.ndarray | None = None, verify_strip: str = '') -> list:
        """
        Orient ``keyframe`` against the last one.

        With ``skip_above`` (no height known to predict the overlap) the overlap is measured on the
        matches, and a frame that still overlaps more than that is skipped instead, kept as the
        look-back candidate. With ``verify_strip`` ('gap' or 'yaw': what the pose predicted) the
        images decide whether the strip goes on: after a predicted yaw turn any failure to pair
        straight on starts a new strip, as the turn did before; after a predicted gap only too
        little overlap (:data:`STRIP_BREAKS`) does, and a false orientation is rejected as anywhere
        else.
        """
        prev, strip, p = self._previous, self._strip, self.params

        def fail(reason: str) -> list:
            if verify_strip == 'yaw' or (verify_strip == 'gap' and reason in STRIP_BREAKS):
                self._start_strip(keyframe)
                return []
            return [self._reject(keyframe.stamp_ns, reason)]

        matches = self._match(prev, keyframe)
        if not matches.ok and self.photos_tracked:  # the tracks do not bridge these photos
            self._describe_photos()
            matches = self._match(prev, keyframe)
        if not matches.ok:
            return fail('textureless' if matches.reason.startswith('textureless')
                        else 'few_matches')
        left = self._photo(prev.features.points_px[matches.idx_left])
        right = self._photo(keyframe.features.points_px[matches.idx_right])
        measured, rotation = self._baseline_angle(left, right,
                                                  bool(verify_strip) or self.photo_seconds_apart)
        angle = measured if strip.angle_rad is None else strip.angle_rad
        turn_rad = np.radians(p.max_heading_change_deg)
        # the travel direction in the strip's frame: the baseline as this left image sees it,
        # turned back by the camera's yaw since the strip began (fixed-wing photos swing
        # 15-20 deg about the optical axis within a straight strip)
        travel = measured + strip.state.angles[2]
        if verify_strip and abs(np.angle(np.exp(1j * (travel - angle)))) > turn_rad:
            return fail('')  # the flight turned: a new strip
        left, right = align_points(left, angle), align_points(right, angle)
        start = None  # the fit's rotation in this frame, with the base along +x
        if rotation is not None:
            turn = rotation_about_z(angle)
            rotation = turn.T @ rotation @ turn
            start = np.array([0.0, 0.0, *phi_omega_kappa_from_rotation(rotation)])
        shift = image_scale_baseline(left, right, rotation)
        if skip_above is not None:
            chord = chord_norm(np.array([np.cos(angle), np.sin(angle)]), self.camera.width,
                               self.camera.height, self.camera.K)
            overlap = 1.0 - shift / chord
            if overlap > skip_above:
                self.frames_skipped += 1
                self._candidate = _Candidate(keyframe.stamp_ns, gray, keyframe.pose, overlap,
                                             keyframe.features)
                return []
        if shift < 1e-3:
            return fail('no_parallax')
        pose_angles = None  # the pose topic's relative rotation, when both attitudes are known
        if prev.pose.attitude_known and keyframe.pose.attitude_known:
            rz = rotation_about_z(angle)
            pose_angles = phi_omega_kappa_from_rotation(rz.T @ photo_relative_rotation(
                prev.pose.map_from_optical, keyframe.pose.map_from_optical) @ rz)
        pair = PairData(strip.strip_id, prev.stamp_ns, keyframe.stamp_ns, left, right,
                        matches.idx_left, matches.idx_right, pose_angles,
                        index_in_strip=strip.state.pairs + 1,
                        pose_heights_m=(float(prev.pose.position_m[2]),
                                        float(keyframe.pose.position_m[2])),
                        pose_base_m=float(np.linalg.norm(keyframe.pose.position_m
                                                         - prev.pose.position_m)))
        kappa1_applied = self.latest_estimate.kappa1 if self.latest_estimate else 0.0
        failure = self._orient(pair, kappa1_applied, prev, keyframe, start)
        if failure:  # a false minimum, or none found: start again from the essential matrix
            start = essential_start(pair.left, pair.right, pair.ro.bx, self.camera.K[0, 0])
            if start is not None:
                failure = self._orient(pair, kappa1_applied, prev, keyframe, start)
        if failure:
            return fail(failure)
        strip.angle_rad = angle
        if self.photo_rate and strip.before_last is not None:
            self._match_skip(pair, strip.before_last, keyframe, angle)
        if self.photo_rate:  # descriptors: the strips beside this one
            new = [prev, keyframe] if pair.index_in_strip == 1 else [keyframe]
            pair.side = tuple(m for k in new for m in self._match_side(k, strip.strip_id, angle))
        strip.before_last = prev
        if strip.last_pair is not None:
            s = scale_transfer(strip.last_pair, pair)
            pair.scale = strip.last_pair.scale * (s if s is not None else 1.0)
        strip.state.advance(pair)
        strip.last_pair = pair
        self.window.append(pair)
        if self._on_pair is not None:
            self._on_pair(pair)
        self.selector.observe_height(
            float(np.linalg.norm(keyframe.pose.position_m - prev.pose.position_m)), pair.ro.bx)
        self._previous = keyframe
        self.selector.accept(keyframe.pose, new_strip=False)
        self.keyframes += 1
        ro = pair.ro
        phi_n = strip.state.angles[0]
        record = PairRecord(pair.stamp_left_ns, pair.stamp_right_ns, pair.strip_id,
                            pair.index_in_strip, ro.bx, ro.by, ro.bz, ro.phi_rad, ro.omega_rad,
                            ro.kappa_rad, ro.inliers, ro.residual_rms_px, pair.kappa1_applied,
                            float(strip.state.centre[0]), float(strip.state.centre[2]), phi_n)
        change = self._test_change(keyframe.stamp_ns)
        estimate = self._estimate(keyframe.stamp_ns)
        return [record, *change, estimate]

    def _match_skip(self, pair: PairData, before: _Keyframe, keyframe: _Keyframe,
                    angle_rad: float) -> None:
        """
        Match the keyframe before ``pair``'s left one with its right one (k-1 with k+1).

        At photo overlap (60-70 %) few keypoints of the middle image pass the ratio test in
        both of its pairs, so few tie points see three keyframes; these matches close the
        triangle. The self-calibrating adjustment needs them: on the Seneca strips the same
        COLMAP tie points split into two-view tracks moved the corner by up to 18 px
        (docs/benchmarks.md). A failed match leaves the pair without them.
        """
        matches = self._match(before, keyframe)
        if not matches.ok:
            return
        pair.skip_idx_left, pair.skip_idx_right = matches.idx_left, matches.idx_right
        pair.skip_left = align_points(self._photo(before.features.points_px[matches.idx_left]),
                                      angle_rad)
        pair.skip_right = align_points(
            self._photo(keyframe.features.points_px[matches.idx_right]), angle_rad)

    def _match_side(self, keyframe: _Keyframe, strip_id: int, angle_rad: float
                    ) -> list[SideMatch]:
        """
        Match ``keyframe`` with the nearest kept keyframes of other strips beside it; keep it.

        A survey's parallel strips share 60 % of their width; without matches across them every
        strip is adjusted on its own, the critical configuration of a nadir strip (kappa1
        trades for a dome), and a three-strip block (Brighton Beach) came out at -5.5 px against
        its reference's -17.7 (docs/benchmarks.md). Candidates are the keyframes of other strips
        within :data:`SIDE_REACH` of the footprint (height from the images), the nearest
        :data:`SIDE_MATCHES_PER_KEYFRAME` of them; a failed match adds nothing.
        """
        matches = []
        height_m = self.selector.height_m(keyframe.pose)
        if height_m is not None:
            reach_m = SIDE_REACH * height_m * max(self.camera.width, self.camera.height) \
                / self.camera.K[0, 0]
            others = [(float(np.linalg.norm(k.position_m[:2] - keyframe.pose.position_m[:2])),
                       k) for k in self._side if k.strip_id != strip_id]
            nearest = sorted((d, i, k) for i, (d, k) in enumerate(others) if d < reach_m)
            for _, _, other in nearest[:SIDE_MATCHES_PER_KEYFRAME]:
                found = self.matcher.match(keyframe.features, other.matchable())
                if not found.ok:
                    continue
                matches.append(SideMatch(
                    keyframe.stamp_ns, other.stamp_ns, found.idx_left, found.idx_right,
                    align_points(self._photo(keyframe.features.points_px[found.idx_left]),
                                 angle_rad),
                    align_points(self._photo(other.features.points_px[found.idx_right]),
                                 other.angle_rad)))
        self._side.append(_SideKeyframe.keep(keyframe, strip_id, angle_rad))
        return matches

    def _baseline_angle(self, left: np.ndarray, right: np.ndarray, solve: bool
                        ) -> tuple[float, np.ndarray | None]:
        """
        Direction of the pair's base in the left image (rad, photogrammetric points).

        From the median parallax; with ``solve``, the median parallax and the essential
        matrix's base each give a frame, the pair is oriented in both, and the better fit's
        base decides: a fixed wing's photos turn by 10-25 deg, which shifts every point as a
        base would (Seneca strip B: the median parallax read 78-120 deg and once -106 deg
        where the essential matrix read 92-103 deg, and broke the strip three times). In each
        frame the image-scale base is measured with the rotation taken out, and a fit that puts
        most points behind the cameras (the mirror solution) is no fit. Also returns the
        chosen fit's rotation in the photo frame (R maps the right camera's rays into the left
        one's), or None without ``solve`` or a fit.
        """
        angle = baseline_angle_rad(left, right)
        if not solve:
            return angle, None
        f = self.camera.K[0, 0]
        candidates = [angle]
        geometry = essential_geometry(left, right, f)
        if geometry is not None:
            candidates.append(float(np.arctan2(geometry[1][1], geometry[1][0])))
        fits = []
        for candidate in candidates:
            aligned_left, aligned_right = align_points(left, candidate), \
                align_points(right, candidate)
            turn = rotation_about_z(candidate)
            for start in (np.zeros(5), essential_start(aligned_left, aligned_right, 1.0, f)):
                if start is None:
                    continue
                bx = image_scale_baseline(aligned_left, aligned_right,
                                          rotation_from_phi_omega_kappa(*start[2:]))
                if bx < 1e-3:
                    continue
                ro = solve_relative_orientation(aligned_left, aligned_right, bx, f,
                                                self.params.robust_scale_px,
                                                initial=start * [bx, bx, 1, 1, 1])
                depth_left, depth_right = triangulate_depths(aligned_left, aligned_right, ro)
                in_front = np.mean((depth_left > 0) & (depth_right > 0))
                if ro.converged and max(abs(ro.by), abs(ro.bz)) <= MAX_BASE_RATIO * ro.bx \
                        and in_front > 0.5:
                    fit_rotation = turn @ rotation_from_phi_omega_kappa(
                        ro.phi_rad, ro.omega_rad, ro.kappa_rad) @ turn.T
                    fits.append((ro.residual_rms_px, candidate + float(np.arctan2(ro.by, ro.bx)),
                                 fit_rotation))
        if not fits:
            return angle, None
        _, best_angle, best_rotation = min(fits, key=lambda fit: fit[0])
        return best_angle, best_rotation

    def _orient(self, pair: PairData, kappa1_applied: float, prev: _Keyframe,
                keyframe: _Keyframe, initial: np.ndarray | None = None) -> str:
        """Orient ``pair`` (from ``initial``, if given); return why it failed, or ''."""
        p = self.params
        orient_pair(pair, kappa1_applied, self.camera.K[0, 0], p.robust_scale_px, initial)
        if not pair.ro.converged or pair.ro.inliers < p.min_matches // 2:
            return 'orientation_failed'
        if not self._plausible(pair.ro, prev.pose, keyframe.pose):
            return 'implausible_orientation'
        return ''

    def _plausible(self, ro, left: CameraPose, right: CameraPose) -> bool:
        """
        Tell whether the pair's relative tilt and crab are plausible for its cameras.

        The pair's relative tilt ``arccos(cos phi cos omega)`` is within the two cameras'
        tilts from nadir (the tilt gate for an unknown attitude) plus three attitude sigmas
        each (the poses' own, else ``attitude_accuracy_deg``) - or within
        :data:`MIN_RELATIVE_TILT_BOUND_DEG`, whichever is larger, so that a gimbal publishing
        its commanded angle (tilt ~0) cannot starve the
        strip - and ``|b_y|, |b_z| <= 0.5 b_x``.
        """
        p = self.params
        sigmas_deg = [p.attitude_accuracy_deg if pose.attitude_sigma_deg is None
                      else pose.attitude_sigma_deg for pose in (left, right)]
        slack_rad = np.radians(ATTITUDE_SLACK_SIGMAS * sum(sigmas_deg)
                               + 2.0 * self.tilt_margin_deg)
        bound_rad = max(self._tilt_bound_rad(left) + self._tilt_bound_rad(right) + slack_rad,
                        np.radians(MIN_RELATIVE_TILT_BOUND_DEG + self.tilt_margin_deg))
        relative_tilt = np.arccos(np.clip(np.cos(ro.phi_rad) * np.cos(ro.omega_rad), -1, 1))
        return bool(relative_tilt <= bound_rad and
                    max(abs(ro.by), abs(ro.bz)) <= MAX_BASE_RATIO * abs(ro.bx))

    def _tilt_bound_rad(self, pose: CameraPose) -> float:
        """Return the camera's tilt from nadir: the pose's, or the tilt gate when it is unknown."""
        if pose.attitude_known:
            return tilt_from_nadir_rad(pose.map_from_optical)
        return float(np.radians(self.params.max_tilt_deg))

    def _test_change(self, stamp_ns: int) -> list[LensChangeRecord]:
        """
        Test the newest pair for a lens change.

        On an alarm restart the window with the pairs of the new lens
        (:mod:`radist_ros.core.change`) and return the change.
        """
        if self._change is None:
            return []
        window, p, cam = list(self.window), self.params, self.camera
        decision = decide_attitude_reference([q.observation() for q in window],
                                             p.attitude_accuracy_deg, p.straight_flight_sigma_deg,
                                             p.attitude_check_factor, p.use_attitude)
        change = self._change.update(window[-1].observation(), reference_sigma_rad(decision, p),
                                     decision.used)
        if change is None:
            return []
        at = max(len(window) + change.holding_from_newest, 0)  # the pair holding the knock
        holding, kept = window[at], window[at + 1:]
        self.window.clear()
        self.window.extend(kept)
        self._change.reset([q.observation() for q in kept])
        record = LensChangeRecord(
            stamp_ns, holding.stamp_left_ns, holding.stamp_right_ns,
            change.kappa1_before, change.kappa1_after,
            corner_distortion_px(change.kappa1_before, cam.width, cam.height, cam.K),
            corner_distortion_px(change.kappa1_after, cam.width, cam.height, cam.K),
            change.statistic)
        self._since_change = True
        return [record]

    def _estimate(self, stamp_ns: int) -> Estimate:
        """
        Return the running window's estimate, with the debounced flag.

        ``method`` ends in ``/since_change`` once the window restarted at a lens change.
        """
        result = estimate_window(list(self.window), self.camera, self.params, stamp_ns)
        decision = result.attitude
        # a pose attitude the images contradict cannot gate tilt to better than its own
        # error: widen the gate by twice the per-frame error measured (relative RMS / sqrt 2)
        measured = not decision.used and np.isfinite(decision.rms_deg)
        self.tilt_margin_deg = 2.0 * decision.rms_deg / np.sqrt(2.0) if measured else 0.0
        estimate = replace(result.estimate,
                           detected=self.hysteresis.update(result.estimate.test_passed))
        if self._since_change:
            estimate = replace(estimate, method=estimate.method + '/since_change')
        self.latest_estimate = estimate
        return estimate
