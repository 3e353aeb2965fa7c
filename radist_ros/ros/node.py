"""
The radist monitor as an rclpy node: a thin adapter feeding the shared Pipeline.

Executor callbacks only convert cheap things (poses) and enqueue; one worker thread owns the
Pipeline, decodes images and does all geometry. The image queue is bounded and drops its oldest
entry when full (the newest frame wins); the drops are counted and reported on /diagnostics, and
so are frames lost before the node (gaps in the image stamps, ``frames_lost_upstream``).

Every subscription follows its publishers' QoS by default (``*_reliability: auto``, as ``ros2
bag record`` does; :mod:`.qos`), so best-effort drivers (MAVROS, sensor-data cameras) and reliable
ones both connect, and reliable cameras deliver every frame. Frames that arrive before the first
CameraInfo wait for it up to ``camera_info_wait_s``.

Topics (relative to the node, remappable): subscribes ``image`` (sensor_msgs/Image) or
``image/compressed`` (``image_transport: compressed``), ``camera_info``, ``pose``
(``pose_type``: pose | pose_with_covariance | odometry); publishes ``~/estimate``,
``~/relative_orientation``, ``~/detected`` (transient local), ``~/camera_info``,
``~/refined_estimate`` and ``/diagnostics``; serves ``~/reset`` (std_srvs/Trigger).

With ``refine_live`` the self-calibrating adjustment of the window runs in a process of its own
at background priority (a copy of the window, whenever it is full and the last adjustment has
finished: the newest window wins), so the per-keyframe estimates never wait for it, nor share
their core with it on equal terms; its results go to ``~/refined_estimate``.
"""

import copy
import multiprocessing
import sys
import threading
import time
from collections import Counter, deque
from concurrent.futures import Future, ProcessPoolExecutor

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from radist_msgs.msg import DistortionEstimate, RelativeOrientation

from ..bags.messages import (
    ImageError,
    camera_from_info,
    compressed_to_gray,
    corrected_distortion,
    fill_estimate_msg,
    fill_refined_msg,
    fill_relative_orientation_msg,
    image_to_gray,
    pose_frame_convention,
    pose_from_msg,
    stamp_ns,
)
from ..core.frame_gaps import FrameGaps
from ..core.params import SPECS, ParamsError, ParamSpec, check_value, make_params
from ..core.pipeline import Pipeline
from ..core.publish import Published, choose_published, refined_detected
from ..core.records import Estimate, LensChangeRecord, PairRecord, Rejection
from ..core.threads import run_in_background
from ..core.window import RefinedEstimate, refine_live_window
from .qos import MODES, FollowingSubscription

POSE_CLASSES = {
    'pose': (PoseStamped, 'geometry_msgs/msg/PoseStamped'),
    'pose_with_covariance': (PoseWithCovarianceStamped,
                             'geometry_msgs/msg/PoseWithCovarianceStamped'),
    'odometry': (Odometry, 'nav_msgs/msg/Odometry')}

NODE_SPECS: dict[str, ParamSpec] = {
    'image_transport': ParamSpec('raw', 'raw: sensor_msgs/Image on image; compressed: '
                                 'sensor_msgs/CompressedImage on image/compressed.',
                                 choices=('raw', 'compressed')),
    'pose_type': ParamSpec('pose', 'Message type on pose: PoseStamped, '
                           'PoseWithCovarianceStamped or Odometry.', choices=tuple(POSE_CLASSES)),
    'image_reliability': ParamSpec('auto', 'QoS reliability of the image subscription. auto: '
                                   'follow the publishers (reliable when all of them are, best '
                                   'effort otherwise), as ros2 bag record does.', choices=MODES),
    'pose_reliability': ParamSpec('auto', 'QoS reliability of the pose subscription (auto as '
                                  'for images; MAVROS publishes best effort).', choices=MODES),
    'camera_info_reliability': ParamSpec('auto', 'QoS reliability of the camera_info '
                                         'subscription (auto as for images).', choices=MODES),
    # 10 s: on a loaded companion computer the camera_info subscription (it follows its
    # publisher's QoS) matched more than 2 s after the image one, and the first frame was lost
    # (test/ros/test_live.py); the held frames are bounded (HELD_FRAMES), not the wait
    'camera_info_wait_s': ParamSpec(10.0, 'Frames that arrive before the first CameraInfo wait '
                                    'this long for it, then are rejected as no_camera_info (s).',
                                    0.0, 60.0),
    'queue_size': ParamSpec(2, 'Images waiting for the worker; the oldest is dropped when full.',
                            1, 100),
    'pose_queue_depth': ParamSpec(1000, 'Poses buffered for the worker (subscription depth and '
                                  'hand-over queue): at least the pose rate times the longest '
                                  'frame the worker takes (20 s at 50 Hz by default).', 10,
                                  100000),
    'diagnostics_period_s': ParamSpec(1.0, 'Period of /diagnostics and of ~/detected (s).',
                                      0.05, 60.0),
    'refine_live': ParamSpec(True, 'Adjust the window (self-calibrating, refine_model) in a '
                             'background process of its own (niceness 10) whenever it is full '
                             'and the last adjustment has finished; results on '
                             '~/refined_estimate. The per-keyframe estimates never wait for '
                             'it.'),
    'stale_input_s': ParamSpec(5.0, 'No image, pose or camera_info for this long is an ERROR '
                               'on /diagnostics (s).', 0.1, 3600.0),
}
LOG_THROTTLE_S = 5.0
QOS_FOLLOW_PERIOD_S = 0.2  # how often the subscriptions look at their publishers
IMAGE_DEPTH = 5            # the sensor-data depth; the worker's queue bounds the rest
HELD_FRAMES = 32           # decoded frames waiting for the first CameraInfo (1.2 MB each)
LENS_CHANGE_HOLD_S = 30.0  # /diagnostics says WARN this long after a lens change
CAMERA_INFO_DEPTH = 10     # only the newest CameraInfo is used, so a short queue loses nothing


def _descriptor(name: str, spec: ParamSpec, read_only: bool) -> ParameterDescriptor:
    desc = ParameterDescriptor(description=spec.description, read_only=read_only)
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    elif spec.low is not None and isinstance(spec.default, float):
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                        to_value=float(spec.high), step=0.0)]
    elif spec.low is not None and isinstance(spec.default, int) and \
            not isinstance(spec.default, bool):
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                           step=1)]
    return desc


class MonitorNode(Node):
    """Watches the camera's radial distortion; see the module docstring for its interface."""

    def __init__(self, **kwargs):
        super().__init__('monitor', **kwargs)
        for name, spec in SPECS.items():
            self.declare_parameter(name, spec.default, _descriptor(name, spec, False))
        for name, spec in NODE_SPECS.items():
            self.declare_parameter(name, spec.default, _descriptor(name, spec, True))
        node_values = {n: self.get_parameter(n).value for n in NODE_SPECS}
        for name, value in node_values.items():
            check_value(name, value, NODE_SPECS)
        self._pipeline = Pipeline(make_params({n: self.get_parameter(n).value for n in SPECS}))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._lock = threading.Lock()          # guards the pipeline
        self._stats_lock = threading.Lock()    # guards the counters /diagnostics reads
        self._wake = threading.Condition()
        self._images: deque = deque(maxlen=node_values['queue_size'])
        self._held: deque = deque(maxlen=HELD_FRAMES)  # decoded, waiting for a CameraInfo
        self._poses: deque = deque(maxlen=node_values['pose_queue_depth'])
        self._camera_info = None
        self._camera_info_wait_ns = int(node_values['camera_info_wait_s'] * 1e9)
        self._camera_problem = ''  # why the newest CameraInfo cannot be used, or ''
        self._pose_frame = ''
        self._new_params = None
        self._dropped = 0
        self._gaps = FrameGaps()
        self._lost_reported = self._dds_lost_reported = 0
        self._rejections: Counter[str] = Counter()
        self._last_rejection = ''
        self._last_change: LensChangeRecord | None = None
        self._last_change_wall_ns = 0
        self._lens_changes = 0
        self._pipe_stats = self._pipeline_stats()
        self._last_input = {'image': None, 'pose': None, 'camera_info': None}
        self._latency_s = deque(maxlen=50)
        self._estimate: Estimate | None = None
        self._published_detected: bool | None = None
        self._running = True
        # the refiner: one spawned process (not forked: rclpy's threads and DDS must not be
        # copied) on one thread in background, the window adjustment in flight, the last result
        self._refiner = ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context('spawn'), initializer=run_in_background) \
            if node_values['refine_live'] else None
        self._refining: Future | None = None
        self._refined: RefinedEstimate | None = None
        self._refined_stamp = 0  # the newest keyframe of the window it adjusted
        self._refinements = 0

        compressed = node_values['image_transport'] == 'compressed'
        self._compressed = compressed
        pose_cls, self._pose_type = POSE_CLASSES[node_values['pose_type']]
        self._inputs = {
            'image': FollowingSubscription(
                self, CompressedImage if compressed else Image,
                'image/compressed' if compressed else 'image', self._on_image, IMAGE_DEPTH,
                node_values['image_reliability']),
            'pose': FollowingSubscription(self, pose_cls, 'pose', self._on_pose,
                                          node_values['pose_queue_depth'],
                                          node_values['pose_reliability']),
            'camera_info': FollowingSubscription(self, CameraInfo, 'camera_info',
                                                 self._on_camera_info, CAMERA_INFO_DEPTH,
                                                 node_values['camera_info_reliability']),
        }
        self.create_timer(QOS_FOLLOW_PERIOD_S, self._follow_publishers)

        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub_estimate = self.create_publisher(DistortionEstimate, '~/estimate', 10)
        self._pub_pair = self.create_publisher(RelativeOrientation, '~/relative_orientation', 10)
        self._pub_detected = self.create_publisher(Bool, '~/detected', latched)
        self._pub_info = self.create_publisher(CameraInfo, '~/camera_info', 10)
        self._pub_refined = self.create_publisher(DistortionEstimate, '~/refined_estimate', 10)
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(node_values['diagnostics_period_s'], self._on_timer)
        self._stale_ns = int(node_values['stale_input_s'] * 1e9)
        self._worker = threading.Thread(target=self._work, name='radist_worker', daemon=True)
        self._worker.start()
        self._log_start(node_values)

    def _log_start(self, node_values: dict) -> None:
        """Say at start-up what the node listens to and with which settings."""
        subs = ', '.join(f'{role} {sub.topic} ({sub.mode})'
                         for role, sub in self._inputs.items())
        p = self._pipeline.params
        intrinsics = 'parameters fx/fy/cx/cy' if p.fx > 0 else 'camera_info'
        self.get_logger().info(
            f'{self.get_fully_qualified_name()}: subscribing {subs}; intrinsics from '
            f'{intrinsics}; node parameters {node_values}; pipeline parameters '
            f'{ {n: self.get_parameter(n).value for n in SPECS} }')

    # -- executor thread: enqueue only --------------------------------------------------------
    def _follow_publishers(self) -> None:
        for sub in self._inputs.values():
            sub.follow()

    def _on_image(self, msg) -> None:
        self._last_input['image'] = time.monotonic_ns()
        with self._stats_lock:
            self._gaps.add(stamp_ns(msg.header))
        with self._wake:
            if len(self._images) == self._images.maxlen:
                self._dropped += 1
            self._images.append(msg)
            self._wake.notify()

    def _on_pose(self, msg) -> None:
        self._last_input['pose'] = time.monotonic_ns()
        if msg.header.frame_id != self._pose_frame:
            self._pose_frame = msg.header.frame_id
            self.get_logger().info(f'poses in frame {self._pose_frame!r}: '
                                   f'{pose_frame_convention(self._pose_frame)}')
        with self._wake:
            self._poses.append(pose_from_msg(msg, self._pose_type))
            self._wake.notify()

    def _on_camera_info(self, msg) -> None:
        self._last_input['camera_info'] = time.monotonic_ns()
        with self._wake:
            self._camera_info = msg
            self._wake.notify()

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = {}
        try:
            for p in params:
                if p.name in SPECS:
                    values[p.name] = check_value(p.name, p.value)
            current = {n: self.get_parameter(n).value for n in SPECS}
            make_params({**current, **values})
        except ParamsError as err:
            return SetParametersResult(successful=False, reason=str(err))
        if values:
            with self._wake:
                self._new_params = {**current, **values}
                self._wake.notify()
        return SetParametersResult(successful=True)

    def _on_reset(self, request, response):
        with self._lock:
            self._pipeline.reset()
            self._estimate = None
        self._publish_detected(False)
        response.success, response.message = True, 'window cleared'
        self.get_logger().info('window cleared by ~/reset')
        return response

    # -- worker thread ------------------------------------------------------------------------
    def _work(self) -> None:
        while self._running:
            with self._wake:
                if not (self._images or self._poses or self._new_params):
                    self._wake.wait(timeout=0.2)
                poses = list(self._poses)
                self._poses.clear()
                image = self._images.popleft() if self._images else None
                new_params, self._new_params = self._new_params, None
            try:
                with self._lock:
                    if new_params is not None:
                        self._pipeline = self._pipeline.with_params(make_params(new_params))
                        self.get_logger().info('parameters changed: window restarted '
                                               '(counters kept)')
                    events = []
                    for pose in poses:
                        events += self._pipeline.add_pose(*pose)
                    if image is not None:
                        events += self._decode(image)
                    for stamp, gray, t0 in self._ready_frames():
                        events += [self._pipeline.reject_frame(stamp, self._camera_problem)] \
                            if self._camera_problem else self._process_frame(stamp, gray, t0)
                    stats = self._pipeline_stats()
                    if any(isinstance(e, Estimate) for e in events):
                        self._maybe_refine()
                self._publish(events, stats)
            except Exception as err:  # keep monitoring whatever one frame did
                self.get_logger().error(f'frame skipped after an internal error: {err!r}')

    def _maybe_refine(self) -> None:
        """
        Hand a copy of a full window to the refiner, unless it is still busy (under ``_lock``).

        The copy is taken here: the pipeline re-orients its pairs in place.
        """
        pipe = self._pipeline
        if self._refiner is None or len(pipe.window) < pipe.window.maxlen or \
                (self._refining is not None and not self._refining.done()):
            return
        pairs = copy.deepcopy(list(pipe.window))
        stamp, camera, params = pairs[-1].stamp_right_ns, pipe.camera, pipe.params
        prior_kappa1 = camera.prior_kappa1()  # read here, under the lock, not in the callback
        self._refining = self._refiner.submit(refine_live_window, pairs, camera, params, stamp)
        self._refining.add_done_callback(
            lambda future: self._on_refined(future, stamp, prior_kappa1, params))

    def _on_refined(self, future: Future, stamp: int, prior_kappa1: float, params) -> None:
        """Publish a finished refinement (in the refiner's callback thread)."""
        try:
            refined = future.result()
        except Exception as err:  # noqa: BLE001 - one window's failure, not the node's
            if self._running:
                self.get_logger().error(f'window refinement failed: {err!r}')
            return
        if refined is None or not self._running:
            return
        msg = DistortionEstimate()
        fill_refined_msg(msg, refined, stamp, prior_kappa1, refined_detected(refined, params))
        msg.header.frame_id = self._camera_info.header.frame_id if self._camera_info else ''
        with self._stats_lock:
            self._refined, self._refined_stamp = refined, stamp
            self._refinements += 1
        self._pub_refined.publish(msg)

    def _decode(self, msg) -> list:
        """
        Decode ``msg`` to 8-bit gray and hold it for :meth:`_ready_frames`.

        A frame that cannot be decoded is rejected at once (no CameraInfo is needed to tell).
        """
        stamp, t0 = stamp_ns(msg.header), time.perf_counter()
        try:
            gray = compressed_to_gray(msg) if self._compressed else image_to_gray(msg)
        except ImageError as err:
            return [self._pipeline.reject_frame(stamp, err.reason)]
        with self._wake:
            if len(self._held) == self._held.maxlen:
                self._dropped += 1
        self._held.append((time.monotonic_ns(), stamp, gray, t0))
        return []

    def _ready_frames(self) -> list:
        """
        Return the held frames to process now, oldest first.

        All of them once there is a camera, otherwise those that waited ``camera_info_wait_s`` for
        a CameraInfo (to be rejected).
        """
        if not self._held:  # the worker also wakes for every pose: nothing to convert then
            return []
        info = self._camera_info
        self._camera_problem = ''
        if info is not None:
            try:
                camera = camera_from_info(info)
            except ImageError as err:  # a calibration the monitor cannot undo: say so
                self._camera_problem = err.reason
                self.get_logger().error(f'camera_info: {err}',
                                        throttle_duration_sec=LOG_THROTTLE_S)
                camera = None
            if camera is not None:
                self._pipeline.set_camera(camera)
        no_camera = self._pipeline.camera is None and self._pipeline.params.fx <= 0
        deadline = time.monotonic_ns() - self._camera_info_wait_ns
        ready = []
        while self._held and (not no_camera or self._held[0][0] <= deadline or
                              self._camera_problem):
            ready.append(self._held.popleft()[1:])
        return ready

    def _pipeline_stats(self) -> dict:
        """Copy the pipeline's counters (under ``_lock``) for the diagnostics timer."""
        pipe = self._pipeline
        return {'frames_received': pipe.frames_received, 'keyframes': pipe.keyframes,
                'frames_dropped': pipe.frames_dropped,
                'frames_rejected': dict(pipe.frames_rejected),
                'poses_rejected': dict(pipe.poses_rejected)}

    def _process_frame(self, stamp: int, gray, t0: float) -> list:
        events = self._pipeline.add_image(stamp, gray)
        if any(isinstance(e, Estimate) for e in events):
            with self._stats_lock:
                self._latency_s.append(time.perf_counter() - t0)
        return events

    def _publish(self, events, stats: dict) -> None:
        with self._stats_lock:
            self._pipe_stats = stats
            for event in events:
                if isinstance(event, Rejection):
                    self._rejections[event.reason] += 1
                    self._last_rejection = event.reason
                elif isinstance(event, LensChangeRecord):
                    self._last_change, self._last_change_wall_ns = event, time.monotonic_ns()
                    self._lens_changes += 1
        for event in events:
            if isinstance(event, Rejection):
                self.get_logger().warning(
                    f'frame at {event.stamp_ns / 1e9:.3f} s (stamp) rejected: {event.reason}',
                    throttle_duration_sec=LOG_THROTTLE_S)
            elif isinstance(event, LensChangeRecord):
                self.get_logger().warning(
                    f'lens change: corner {event.corner_before_px:.2f} px -> '
                    f'{event.corner_after_px:.2f} px between the frames stamped '
                    f'{event.before_ns / 1e9:.3f} s and {event.after_ns / 1e9:.3f} s; window '
                    f'restarted there (CUSUM {event.statistic:.1f})')
            elif isinstance(event, PairRecord):
                msg = RelativeOrientation()
                fill_relative_orientation_msg(msg, event)
                self._pub_pair.publish(msg)
            elif isinstance(event, Estimate):
                self._estimate = event
                msg = DistortionEstimate()
                fill_estimate_msg(msg, event)
                msg.header.frame_id = self._camera_info.header.frame_id \
                    if self._camera_info else ''
                self._pub_estimate.publish(msg)
                self._publish_camera_info(event)
                if event.detected != self._published_detected:
                    self._publish_detected(event.detected)

    def _publish_camera_info(self, est: Estimate) -> None:
        info = self._camera_info
        if info is None:
            return
        out = CameraInfo()
        out.header, out.height, out.width = info.header, info.height, info.width
        out.k, out.r, out.p = info.k, info.r, info.p
        out.binning_x, out.binning_y, out.roi = info.binning_x, info.binning_y, info.roi
        camera = self._pipeline.camera
        if camera is None:
            return
        out.d = corrected_distortion(camera, self._published(est).correction())
        out.distortion_model = 'rational_polynomial' if len(out.d) == 8 else 'plumb_bob'
        self._pub_info.publish(out)

    def _published(self, est: Estimate) -> Published:
        """
        Return the estimate ``~/camera_info`` carries: ``est`` or the last refinement.

        The refinement when it is trusted and agrees (:func:`choose_published`)
        and its window is of the current lens (it ended after the last lens change).
        """
        with self._stats_lock:
            refined, stamp, change = self._refined, self._refined_stamp, self._last_change
        if change is not None and stamp <= change.after_ns:
            refined = None
        return choose_published(est, refined, self._pipeline.params)

    def _publish_detected(self, detected: bool) -> None:
        self._published_detected = detected
        self._pub_detected.publish(Bool(data=bool(detected)))

    # -- diagnostics --------------------------------------------------------------------------
    def _on_timer(self) -> None:
        self._publish_detected(bool(self._estimate.detected) if self._estimate else False)
        self._pub_diag.publish(self.diagnostics())

    def diagnostics(self) -> DiagnosticArray:
        """
        Make the monitor's DiagnosticStatus.

        OK, WARN (distortion detected, frames rejected or lost, a QoS problem) or ERROR (no recent
        image or pose). Keys are listed in the README.
        """
        est = self._estimate
        now = time.monotonic_ns()
        stale = [k for k, t in self._last_input.items()
                 if t is None or now - t > self._stale_ns]
        with self._stats_lock:
            stats = self._pipe_stats
            rejected = dict(self._rejections)
            self._rejections.clear()
            last_rejection = self._last_rejection
            latency_s = sorted(self._latency_s)
            change, changes = self._last_change, self._lens_changes
            refined, refinements = self._refined, self._refinements
            recent_change = change is not None and \
                now - self._last_change_wall_ns < LENS_CHANGE_HOLD_S * 1e9
            lost, period_s, steady = self._gaps.lost, self._gaps.period_s, self._gaps.steady
            lost_new = lost - self._lost_reported if steady else 0
            self._lost_reported = lost
        dds_lost = self._inputs['image'].samples_lost
        dds_lost_new, self._dds_lost_reported = dds_lost - self._dds_lost_reported, dds_lost
        problems = [p for p in (sub.problem() for sub in self._inputs.values()) if p]
        if 'image' in stale or 'pose' in stale:
            level, text = DiagnosticStatus.ERROR, '; '.join(['no recent ' + ' / '.join(
                k for k in stale if k != 'camera_info'), *problems])
        elif problems:
            level, text = DiagnosticStatus.WARN, '; '.join(problems)
        elif recent_change:
            level, text = DiagnosticStatus.WARN, (
                f'lens changed in flight: corner {change.corner_before_px:.1f} px -> '
                f'{change.corner_after_px:.1f} px; the window restarted at the change')
        elif est is not None and est.detected:
            level, text = DiagnosticStatus.WARN, (
                f'radial distortion detected: kappa1 {est.kappa1:.4g} +- {est.kappa1_std:.2g}, '
                f'corner {est.corner_distortion_px:.1f} px: the calibration no longer holds')
        elif rejected or lost_new > 0 or dds_lost_new > 0:
            level, text = DiagnosticStatus.WARN, ', '.join(
                [f'frames rejected: {k} {v}' for k, v in sorted(rejected.items())] +
                ([f'{lost_new} frames lost before the node (gaps in the image stamps)']
                 if lost_new > 0 else []) +
                ([f'{dds_lost_new} image samples lost in transport (middleware)']
                 if dds_lost_new > 0 else []))
        else:
            level, text = DiagnosticStatus.OK, ('monitoring' if est else 'waiting for keyframes')
        values = {
            'frames_in_window': est.frames_in_window if est else 0,
            'frames_received': stats['frames_received'], 'keyframes': stats['keyframes'],
            'frames_dropped': self._dropped + stats['frames_dropped'],
            'frames_lost_upstream': lost,
            'frame_rate_hz': f'{1 / period_s:.3g}' if period_s else 'none',
            'frame_rate_steady': steady,
            'last_rejection': last_rejection,
            'kappa1': f'{est.kappa1:.6g}' if est else 'none',
            'kappa1_std': f'{est.kappa1_std:.3g}' if est else 'none',
            'corner_distortion_px': f'{est.corner_distortion_px:.2f}' if est else 'none',
            'detected': bool(est.detected) if est else False,
            'method': est.method if est else 'none',
            'latency_ms': f'{1000 * latency_s[len(latency_s) // 2]:.0f}' if latency_s else 'none',
            'stale_inputs': ','.join(stale),
            'pose_frame': f'{self._pose_frame} ({pose_frame_convention(self._pose_frame)})'
                          if self._pose_frame else 'none yet',
            'refinements': refinements,
            'refined': (f'{refined.method}: corner {refined.corner_distortion_px:.2f} +- '
                        f'{refined.corner_distortion_std_px:.2f} px, '
                        f'{"trusted" if refined.trusted else "not trusted"}, '
                        f'{refined.seconds:.1f} s' if refined else 'none'),
            'lens_changes': changes,
            'last_lens_change': (f'corner {change.corner_before_px:.2f} -> '
                                 f'{change.corner_after_px:.2f} px between stamps '
                                 f'{change.before_ns / 1e9:.3f} and {change.after_ns / 1e9:.3f} s'
                                 if change else 'none'),
        }
        for role, sub in self._inputs.items():
            values[f'qos.{role}'] = f'{sub.topic} {sub.describe_qos()} ({sub.mode}), ' \
                                    f'{sub.publishers} publisher(s)'
            values[f'dds_samples_lost.{role}'] = sub.samples_lost
        values.update({f'rejected.{k}': v for k, v in stats['frames_rejected'].items()})
        values.update({f'poses_rejected.{k}': v for k, v in stats['poses_rejected'].items()})
        info = self._camera_info
        status = DiagnosticStatus(level=level,
                                  name=f'{self.get_fully_qualified_name()}: radial distortion',
                                  message=text,
                                  hardware_id=info.header.frame_id if info is not None and
                                  info.header.frame_id else 'camera')
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        return array

    def destroy_node(self):
        self._running = False
        with self._wake:
            self._wake.notify()
        self._worker.join(timeout=5.0)
        if self._refiner is not None:
            self._refiner.shutdown(wait=False, cancel_futures=True)
        return super().destroy_node()


def main(args=None) -> int:
    """``ros2 run radist_ros monitor`` / ``radist monitor``: accepts the usual --ros-args."""
    rclpy.init(args=args)
    node = None
    try:
        node = MonitorNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParamsError, InvalidParameterValueException) as err:
        print(f'monitor: error: {err}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
