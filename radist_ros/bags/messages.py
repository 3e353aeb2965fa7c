"""
ROS message <-> numpy conversion, for rclpy messages and rosbags messages alike.

Both libraries give messages the same field names, so these functions read and set attributes
only (no ROS library is imported here); the one ROS 1 difference that matters (CameraInfo
``D``/``K`` for ``d``/``k``) is handled here. Stamps become int nanoseconds; images become 8-bit
grayscale (what the features use).
"""

import re

import cv2
import numpy as np

from ..core.conventions import (
    matrix_from_quaternion_xyzw,
    quaternion_xyzw_from_matrix,
)
from ..core.lens_models import Then, from_camera_info, to_camera_info
from ..core.publish import refined_p_value
from ..core.records import Camera

NS_PER_S = 1_000_000_000

IMAGE_TYPE = 'sensor_msgs/msg/Image'
COMPRESSED_TYPE = 'sensor_msgs/msg/CompressedImage'
CAMERA_INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
# rotation variance (rad^2) from which a pose's orientation counts as unknown: 90 deg, 1 sigma
UNKNOWN_ROTATION_VARIANCE = (np.pi / 2)**2
POSE_TYPES = ('geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/PoseWithCovarianceStamped',
              'nav_msgs/msg/Odometry')
# a pose frame named as NED (MAVROS and PX4: map_ned, odom_ned; REP-105 frames are ENU)
NED_FRAME = re.compile(r'(^|[_/])ned($|[_/])', re.IGNORECASE)
# ENU from NED: swap x and y, negate z (a rotation of 180 deg about (1, 1, 0) / sqrt 2)
ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# CameraInfo distortion models whose D the prior calibration can be undistorted with (OpenCV)
DISTORTION_MODELS = ('plumb_bob', 'rational_polynomial')

_BAYER = {
    'bayer_rggb8': cv2.COLOR_BayerBG2GRAY, 'bayer_bggr8': cv2.COLOR_BayerRG2GRAY,
    'bayer_gbrg8': cv2.COLOR_BayerGR2GRAY, 'bayer_grbg8': cv2.COLOR_BayerGB2GRAY,
}
# bytes per pixel; 8UC1 / 16UC1 are the generic OpenCV names drivers use for mono8 / mono16
_CHANNELS = {'mono8': 1, 'mono16': 2, '8uc1': 1, '16uc1': 2, 'rgb8': 3, 'bgr8': 3, 'rgba8': 4,
             'bgra8': 4, **{k: 1 for k in _BAYER}}
# packed 4:2:2: sensor_msgs 'yuv422' is UYVY (Y in the odd bytes), 'yuv422_yuy2' / 'yuyv'
# (usb_cam's default) are YUYV (Y in the even bytes): two bytes per pixel
_YUV422 = {'yuv422': cv2.COLOR_YUV2GRAY_UYVY, 'uyvy': cv2.COLOR_YUV2GRAY_UYVY,
           'yuv422_yuy2': cv2.COLOR_YUV2GRAY_YUY2, 'yuyv': cv2.COLOR_YUV2GRAY_YUY2}
_SIXTEEN_BIT = ('mono16', '16uc1')
_COLOUR = {'rgb8': cv2.COLOR_RGB2GRAY, 'bgr8': cv2.COLOR_BGR2GRAY,
           'rgba8': cv2.COLOR_RGBA2GRAY, 'bgra8': cv2.COLOR_BGRA2GRAY}
# sensor_msgs/Image encodings read here (and written by the simulator), and the
# sensor_msgs/CompressedImage formats
IMAGE_ENCODINGS = tuple(_CHANNELS) + tuple(_YUV422)
COMPRESSED_FORMATS = ('jpeg', 'png')


class ImageError(ValueError):
    """An image message that cannot be used; ``reason`` is the rejection key."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def ns_from_time(time_msg) -> int:
    """builtin_interfaces/Time as int nanoseconds."""
    return int(time_msg.sec) * NS_PER_S + int(time_msg.nanosec)


def stamp_ns(header) -> int:
    """Header stamp as int nanoseconds."""
    return ns_from_time(header.stamp)


def sec_nanosec(stamp_ns_: int) -> tuple[int, int]:
    """Int nanoseconds as the (sec, nanosec) of a builtin_interfaces/Time."""
    return divmod(int(stamp_ns_), NS_PER_S)


def image_to_gray(msg) -> np.ndarray:
    """
    sensor_msgs/Image to uint8 grayscale; checks encoding and that step/size agree.

    16-bit images are scaled by the significant bits of the frame's largest value (a 12-bit
    camera's 0-4095 becomes 0-255, not 0-15 as a fixed ``>> 8`` would make it); the features
    are invariant to that per-frame gain.
    """
    enc = msg.encoding.lower()
    if enc not in IMAGE_ENCODINGS:
        raise ImageError('unsupported_encoding', f'unsupported image encoding {msg.encoding!r}'
                         f' (supported: {", ".join(IMAGE_ENCODINGS)})')
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    bytes_per_px = 2 if enc in _YUV422 else _CHANNELS[enc]
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data,
                         dtype=np.uint8)
    if width <= 0 or height <= 0 or step < width * bytes_per_px or data.size < step * height \
            or (enc in _YUV422 and width % 2):
        raise ImageError('size_mismatch', f'image {width}x{height} {enc} with step {step} and '
                                          f'{data.size} bytes does not add up')
    rows = data[:step * height].reshape(height, step)[:, :width * bytes_per_px]
    if enc in _SIXTEEN_BIT:
        big = bool(msg.is_bigendian)
        values = rows.copy().view('>u2' if big else '<u2').reshape(height, width)
        shift = max(int(values.max()).bit_length() - 8, 0)
        return (values >> shift).astype(np.uint8)
    if enc in _YUV422:
        return cv2.cvtColor(np.ascontiguousarray(rows).reshape(height, width, 2), _YUV422[enc])
    pixels = np.ascontiguousarray(rows).reshape(height, width, bytes_per_px)
    if enc in ('mono8', '8uc1'):
        return pixels[:, :, 0]
    if enc in _BAYER:
        return cv2.cvtColor(pixels[:, :, 0], _BAYER[enc])
    return cv2.cvtColor(pixels, _COLOUR[enc])


def compressed_to_gray(msg) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg, png) to uint8 grayscale."""
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data,
                         dtype=np.uint8)
    gray = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if gray is None:
        raise ImageError('bad_compressed', f'compressed image ({msg.format!r}, {data.size} '
                                           'bytes) does not decode')
    return gray


def camera_from_info(msg) -> Camera | None:
    """
    Camera from sensor_msgs/CameraInfo; None when K is unset (all zero) or not usable.

    A calibration in another model than :data:`DISTORTION_MODELS` (``equidistant``: a fisheye
    lens) raises ImageError ``unsupported_distortion_model``: treating it as undistorted would
    report the whole fisheye as a change.
    """
    ros1 = hasattr(msg, 'K')  # ROS 1 sensor_msgs/CameraInfo spells them D, K
    K = np.asarray(msg.K if ros1 else msg.k, float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or msg.width <= 0:
        return None
    D = np.zeros(5)
    d = np.asarray(msg.D if ros1 else msg.d, float)
    if d.size and np.any(d != 0) and msg.distortion_model not in DISTORTION_MODELS:
        raise ImageError('unsupported_distortion_model',
                         f'CameraInfo distortion model {msg.distortion_model!r} with D '
                         f'{d.tolist()} is not supported (only {", ".join(DISTORTION_MODELS)})')
    if msg.distortion_model in DISTORTION_MODELS and d.size:
        if not np.all(np.isfinite(d)):
            return None
        D = d[:8] if msg.distortion_model == 'rational_polynomial' else d[:5]
    return Camera(int(msg.width), int(msg.height), K, D)


def is_ned_frame(frame_id: str) -> bool:
    """Tell whether a pose frame is named as north-east-down (``map_ned``, ``odom_ned``...)."""
    return bool(NED_FRAME.search(frame_id or ''))


def pose_frame_convention(frame_id: str) -> str:
    """How a pose in ``frame_id`` is read, in words (for logs and /diagnostics)."""
    return 'NED by its name, turned into ENU' if is_ned_frame(frame_id) else \
        'ENU (REP-103; a NED frame must be named *_ned)'


def attitude_unknown(covariance) -> bool:
    """
    Tell whether a 6x6 pose covariance marks the orientation as not measured.

    True when a 6x6 pose covariance (x y z, then rotation about x y z) marks the orientation
    as not measured: a negative first rotation variance (as sensor_msgs/Imu marks it) or a
    rotation sigma of 90 deg or more.
    """
    rotation_variance = float(np.asarray(covariance, float).reshape(6, 6)[3, 3])
    return rotation_variance < 0 or rotation_variance >= UNKNOWN_ROTATION_VARIANCE


def attitude_sigma_deg(covariance) -> float | None:
    """
    Return the rotation sigma a 6x6 pose covariance states (deg), the largest of the three.

    None when it states none (zero rotation variances, as many drivers leave them).
    """
    variances = np.diag(np.asarray(covariance, float).reshape(6, 6))[3:]
    largest = float(np.max(variances))
    return float(np.degrees(np.sqrt(largest))) if largest > 0 else None


def pose_from_msg(msg, msgtype: str
                  ) -> tuple[int, np.ndarray, np.ndarray, bool, float | None]:
    """
    Read a pose message in ENU.

    (stamp_ns, position_m, quaternion_xyzw, attitude_known, attitude_sigma_deg) of
    PoseStamped, PoseWithCovarianceStamped or Odometry (the pose of ``child_frame_id`` in
    ``header.frame_id``), in ENU; ``attitude_known`` is false when the covariance says so
    (:func:`attitude_unknown`), and ``attitude_sigma_deg`` is the rotation sigma it states
    (:func:`attitude_sigma_deg`; None without one). A pose in a NED frame
    (:func:`is_ned_frame`) is turned into ENU (the body frame is left as it is: the mount
    parameters relate the camera to it).
    """
    known, sigma_deg = True, None
    if msgtype == POSE_TYPES[0]:
        pose = msg.pose
    elif msgtype in POSE_TYPES[1:]:
        pose = msg.pose.pose
        known = not attitude_unknown(msg.pose.covariance)
        sigma_deg = attitude_sigma_deg(msg.pose.covariance) if known else None
    else:
        raise ValueError(f'not a pose type: {msgtype}')
    p, q = pose.position, pose.orientation
    position = np.array([p.x, p.y, p.z], float)
    quaternion = np.array([q.x, q.y, q.z, q.w], float)
    if is_ned_frame(msg.header.frame_id):
        position = ENU_FROM_NED @ position
        if np.all(np.isfinite(quaternion)) and np.linalg.norm(quaternion) > 0:
            quaternion = quaternion_xyzw_from_matrix(
                ENU_FROM_NED @ matrix_from_quaternion_xyzw(quaternion))
    return stamp_ns(msg.header), position, quaternion, known, sigma_deg


def set_stamp(time_msg, stamp_ns_: int) -> None:
    """Write int nanoseconds into a builtin_interfaces/Time."""
    time_msg.sec, time_msg.nanosec = sec_nanosec(stamp_ns_)


def fill_estimate_msg(msg, est) -> None:
    """radist_msgs/DistortionEstimate from a :class:`~radist_ros.core.records.Estimate`."""
    set_stamp(msg.header.stamp, est.stamp_ns)
    msg.kappa1, msg.kappa1_std = est.kappa1, est.kappa1_std
    msg.kappa1_phi, msg.kappa1_phi_std = est.kappa1_phi, est.kappa1_phi_std
    msg.kappa1_bz, msg.kappa1_bz_std = est.kappa1_bz, est.kappa1_bz_std
    msg.kappa1_total, msg.k1_opencv = est.kappa1_total, est.k1_opencv
    msg.corner_distortion_px = est.corner_distortion_px
    msg.method, msg.attitude_reason = est.method, est.attitude_reason
    msg.frames_in_window, msg.pairs_in_window = est.frames_in_window, est.pairs_in_window
    msg.phi_slope, msg.p_value = est.phi_slope, est.p_value
    msg.trend_r2, msg.bz_agrees, msg.detected = est.trend_r2, est.bz_agrees, est.detected
    msg.altitude_reason, msg.test_failed = est.altitude_reason, list(est.test_failed)


def fill_refined_msg(msg, refined, stamp_ns_: int, prior_kappa1: float,
                     detected: bool) -> None:
    """
    radist_msgs/DistortionEstimate from a :class:`~radist_ros.core.window.RefinedEstimate`.

    ``method`` is ``refined/<model>/<phi reference>``, ``attitude_reason`` says why it is or is
    not trusted; ``kappa1`` is the model's first coefficient (with kappa2 beside it, read
    ``corner_distortion_px``); the trends' fields are NaN; ``p_value`` tests the corner
    against zero and ``detected`` is the caller's verdict on it.
    """
    nan = float('nan')
    set_stamp(msg.header.stamp, stamp_ns_)
    msg.kappa1, msg.kappa1_std = refined.kappa1, refined.kappa1_std
    msg.kappa1_phi = msg.kappa1_phi_std = msg.kappa1_bz = msg.kappa1_bz_std = nan
    msg.kappa1_total, msg.k1_opencv = prior_kappa1 + refined.kappa1, nan
    msg.corner_distortion_px = refined.corner_distortion_px
    msg.method, msg.attitude_reason = refined.method, refined.reason
    msg.phi_slope = msg.trend_r2 = nan
    msg.p_value = refined_p_value(refined)
    msg.bz_agrees, msg.detected = True, detected


def fill_relative_orientation_msg(msg, rec) -> None:
    """radist_msgs/RelativeOrientation from a :class:`~radist_ros.core.records.PairRecord`."""
    set_stamp(msg.header.stamp, rec.stamp_right_ns)
    set_stamp(msg.stamp_left, rec.stamp_left_ns)
    set_stamp(msg.stamp_right, rec.stamp_right_ns)
    msg.strip_id, msg.index_in_strip = rec.strip_id, rec.index_in_strip
    msg.b_x, msg.b_y, msg.b_z = rec.bx, rec.by, rec.bz
    msg.phi, msg.omega, msg.kappa = rec.phi_rad, rec.omega_rad, rec.kappa_rad
    msg.inliers, msg.residual_rms_px = rec.inliers, rec.residual_rms_px
    msg.kappa1_applied = rec.kappa1_applied


def corrected_distortion(camera: Camera, correction) -> list[float]:
    """
    Return CameraInfo's ``d`` of the corrected calibration (5 plumb_bob or 8 rational values).

    The corrected lens is CameraInfo's calibration (plumb_bob or rational_polynomial, as
    ``camera.D`` holds it) followed by ``correction``, the residual a published estimate
    found on the points that calibration had corrected (a :mod:`~radist_ros.core.lens_models`
    model: :meth:`~radist_ros.core.publish.Published.correction`; without a prior: it alone).
    :func:`~radist_ros.core.lens_models.to_camera_info` fits it over the image: ``plumb_bob``
    when its five coefficients stay within 0.05 px of it, else ``rational_polynomial``.
    """
    if camera.has_prior:
        prior = from_camera_info('rational_polynomial' if len(camera.D) == 8 else 'plumb_bob',
                                 camera.D)
        correction = Then(prior, correction)
    _, d, _ = to_camera_info(correction, camera.width, camera.height, camera.K)
    return [float(v) for v in d]
