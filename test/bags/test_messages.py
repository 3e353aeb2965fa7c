"""
Message round trips through real CDR (rosbags).

Every image encoding, stamps, intrinsics, poses and the results messages; malformed images give the
rejection key.
"""

import cv2
import numpy as np
import pytest
from conftest import TOL
from scipy.spatial.transform import Rotation

from radist_ros.bags import io as bagio
from radist_ros.bags import messages
from radist_ros.core import lens_models
from radist_ros.core.conventions import camera_matrix, quaternion_xyzw_from_matrix
from radist_ros.core.records import Camera, Estimate, PairRecord

K = camera_matrix(550.0, 551.0, 319.5, 239.5)


def gray_image(seed=0, shape=(48, 64)):
    """
    Make a smooth random image.

    The Bayer mosaics interpolate neighbours, so noise would not survive them while real scenes do.
    """
    import cv2

    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (shape[0] // 8, shape[1] // 8)).astype(np.float32)
    return cv2.resize(small, shape[::-1], interpolation=cv2.INTER_CUBIC).clip(0, 255).astype(
        np.uint8)


def through_cdr(msg, msgtype):
    """Serialize and deserialize as a bag or a live topic would carry the message."""
    store = bagio.ros2_typestore()
    return store.deserialize_cdr(store.serialize_cdr(msg, msgtype), msgtype)


@pytest.mark.parametrize('encoding', messages.IMAGE_ENCODINGS)
def test_every_image_encoding_round_trips_to_gray(encoding):
    gray = gray_image()
    msg = through_cdr(bagio.image_msg(5, gray, encoding=encoding), messages.IMAGE_TYPE)
    assert msg.encoding == encoding
    back = messages.image_to_gray(msg)
    assert back.shape == gray.shape and back.dtype == np.uint8
    if encoding.startswith('bayer_'):  # demosaicing interpolates: close, not exact
        assert np.mean(np.abs(back.astype(int) - gray)) < 2.0
    else:
        assert np.array_equal(back, gray)


@pytest.mark.parametrize('image_format', messages.COMPRESSED_FORMATS)
def test_compressed_formats_round_trip(image_format):
    gray = gray_image(1)
    msg = through_cdr(bagio.compressed_msg(5, gray, image_format=image_format),
                      messages.COMPRESSED_TYPE)
    back = messages.compressed_to_gray(msg)
    if image_format == 'png':
        assert np.array_equal(back, gray)
    else:  # jpeg at quality 95
        assert np.mean(np.abs(back.astype(int) - gray)) < 1.5


def test_padded_rows_and_big_endian_mono16():
    gray = gray_image(2)
    msg = bagio.image_msg(5, gray)
    padded = np.zeros((gray.shape[0], gray.shape[1] + 16), np.uint8)
    padded[:, :gray.shape[1]] = gray
    msg.step, msg.data = padded.shape[1], padded.reshape(-1)
    assert np.array_equal(messages.image_to_gray(msg), gray)
    big = bagio.image_msg(5, gray, encoding='mono16')
    big.is_bigendian = 1
    big.data = (gray.astype('>u2') * 257).view(np.uint8).reshape(-1)
    assert np.array_equal(messages.image_to_gray(big), gray)


@pytest.mark.parametrize('change,reason', [
    (dict(encoding='nv24'), 'unsupported_encoding'),
    (dict(step=10), 'size_mismatch'),
    (dict(height=100), 'size_mismatch'),
    (dict(width=0), 'size_mismatch')])
def test_malformed_images_name_their_rejection(change, reason):
    msg = bagio.image_msg(5, gray_image())
    for key, value in change.items():
        setattr(msg, key, value)
    with pytest.raises(messages.ImageError) as err:
        messages.image_to_gray(msg)
    assert err.value.reason == reason


def test_undecodable_compressed_image():
    msg = bagio.encoded_image_msg(5, b'not a jpeg')
    with pytest.raises(messages.ImageError) as err:
        messages.compressed_to_gray(msg)
    assert err.value.reason == 'bad_compressed'


@pytest.mark.parametrize('stamp_ns', [0, 1, 999_999_999, 1_700_000_000_123_456_789])
def test_stamps_round_trip_in_int_nanoseconds(stamp_ns):
    header = through_cdr(bagio.header_msg(stamp_ns, 'cam'), 'std_msgs/msg/Header')
    assert messages.stamp_ns(header) == stamp_ns
    assert messages.sec_nanosec(stamp_ns) == (header.stamp.sec, header.stamp.nanosec)


def test_camera_info_round_trip_and_unusable_intrinsics():
    d = (-0.01, 0.002, 0.0, 0.0, 0.0)
    msg = through_cdr(bagio.camera_info_msg(5, 640, 480, K, d), messages.CAMERA_INFO_TYPE)
    camera = messages.camera_from_info(msg)
    assert (camera.width, camera.height) == (640, 480)
    assert np.array_equal(camera.K, K) and np.array_equal(camera.D, d) and camera.has_prior
    msg.k = np.zeros(9)
    assert messages.camera_from_info(msg) is None


def test_ros1_camera_info_spells_d_and_k_in_capitals():
    class Ros1Info:  # the Noetic field names, as rosbags deserializes a ROS 1 bag
        width, height, distortion_model = 640, 480, 'plumb_bob'
        K = K.reshape(-1)
        D = np.array([-0.02, 0.0, 0.0, 0.0, 0.0])

    camera = messages.camera_from_info(Ros1Info())
    assert np.array_equal(camera.K, K) and camera.D[0] == -0.02


@pytest.mark.parametrize('pose_type', messages.POSE_TYPES)
def test_every_pose_type_gives_stamp_position_quaternion(pose_type):
    rot = np.diag([1.0, -1.0, -1.0])
    stamped = bagio.pose_msg(7, np.array([1.0, 2.0, 3.0]), rot)
    t = bagio.ros2_typestore().types
    with_cov = t['geometry_msgs/msg/PoseWithCovariance'](pose=stamped.pose,
                                                         covariance=np.zeros(36))
    zero = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    twist = t['geometry_msgs/msg/TwistWithCovariance'](
        twist=t['geometry_msgs/msg/Twist'](linear=zero, angular=zero), covariance=np.zeros(36))
    msg = {messages.POSE_TYPES[0]: lambda: stamped,
           messages.POSE_TYPES[1]: lambda: t[pose_type](header=stamped.header, pose=with_cov),
           messages.POSE_TYPES[2]: lambda: t[pose_type](
               header=stamped.header, child_frame_id='base_link', pose=with_cov, twist=twist),
           }[pose_type]()
    stamp, position, q, known, sigma_deg = messages.pose_from_msg(through_cdr(msg, pose_type),
                                                                  pose_type)
    assert stamp == 7 and np.array_equal(position, [1.0, 2.0, 3.0]) and known
    assert sigma_deg is None  # PoseStamped states none, a zero covariance neither
    assert np.allclose(np.abs(q), np.abs(quaternion_xyzw_from_matrix(rot)), atol=TOL['geometry'])
    with pytest.raises(ValueError, match='not a pose type'):
        messages.pose_from_msg(msg, 'std_msgs/msg/Header')


def test_a_pose_covariance_states_the_attitude_sigma():
    """The largest rotation variance of a PoseWithCovarianceStamped, as a sigma in degrees."""
    rot = np.diag([1.0, -1.0, -1.0])
    msg = bagio.pose_msg(7, np.zeros(3), rot, attitude_known=True, attitude_sigma_deg=3.0)
    msg = through_cdr(msg, messages.POSE_TYPES[1])
    assert messages.pose_from_msg(msg, messages.POSE_TYPES[1])[3:] == (True, pytest.approx(3.0))
    covariance = np.zeros((6, 6))
    covariance[3:, 3:] = np.diag(np.radians([1.0, 2.0, 0.5])**2)
    assert messages.attitude_sigma_deg(covariance.ravel()) == pytest.approx(2.0)
    unknown = bagio.pose_msg(7, np.zeros(3), rot, attitude_known=False, attitude_sigma_deg=3.0)
    assert messages.pose_from_msg(unknown, messages.POSE_TYPES[1])[3:] == (False, None)


def test_results_messages_carry_every_field():
    from rosbags.convert.converter import default_message

    store = bagio.results_typestore()
    est = Estimate(11, 0.03, 0.001, 0.031, 0.002, 0.029, 0.0015, -0.028, 14.9, 0.5,
                   'phi_trend+bz_trend/straight_flight', 'dropped', 6, 7, -0.06, 1e-4, 0.9,
                   True, True, (), True, 0.01, 0.04)
    msg = default_message(store, 'radist_msgs/msg/DistortionEstimate')
    messages.fill_estimate_msg(msg, est)
    msg = store.deserialize_cdr(store.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)
    assert messages.stamp_ns(msg.header) == 11
    assert (msg.kappa1, msg.kappa1_bz_std, msg.kappa1_total, msg.k1_opencv) == (
        0.03, 0.0015, 0.04, -0.028)
    assert msg.method == est.method and msg.detected and msg.pairs_in_window == 6
    rec = PairRecord(10, 11, 2, 3, 0.2, 0.01, -0.02, 0.003, 0.001, -0.002, 150, 0.4, 0.03,
                     0.6, -0.01, 0.009)
    msg = default_message(store, 'radist_msgs/msg/RelativeOrientation')
    messages.fill_relative_orientation_msg(msg, rec)
    assert messages.ns_from_time(msg.stamp_left) == 10
    assert messages.ns_from_time(msg.stamp_right) == 11
    assert (msg.strip_id, msg.b_z, msg.kappa, msg.kappa1_applied) == (2, -0.02, -0.002, 0.03)


def test_corrected_distortion_is_the_prior_then_the_estimate():
    """The published D undistorts as CameraInfo's calibration followed by the estimate."""
    prior_d = np.array([-0.05, 0.01, 1e-4, -2e-4, 0.001])
    d = messages.corrected_distortion(Camera(640, 480, K, prior_d), lens_models.Kappa(0.02))
    grid = lens_models.image_grid_norm(640, 480, K, 15)
    expected = lens_models.Kappa(0.02).undistort(
        lens_models.from_camera_info('plumb_bob', prior_d).undistort(grid))
    assert len(d) == 5
    got = cv2.undistortPointsIter(grid.reshape(-1, 1, 2), np.eye(3), np.array(d), None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    assert np.max(np.linalg.norm(got.reshape(-1, 2) - expected, axis=1)) * K[0, 0] < \
        TOL['opencv_px']
    none = messages.corrected_distortion(Camera(640, 480, K), lens_models.Kappa(0.03))
    assert none[2:4] == [0.0, 0.0] and none[0] == pytest.approx(-0.03, rel=0.15)
    # a correction with kappa2 (a published adjustment) is fitted the same way
    two = lens_models.Kappa(0.03, -0.02)
    d = messages.corrected_distortion(Camera(640, 480, K), two)
    got = cv2.undistortPointsIter(grid.reshape(-1, 1, 2), np.eye(3), np.array(d), None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    assert np.max(np.linalg.norm(got.reshape(-1, 2) - two.undistort(grid), axis=1)) * \
        K[0, 0] < TOL['opencv_px']


def test_a_12_bit_camera_is_scaled_by_its_range_not_by_8_bits():
    """12-bit values in mono16 / 16UC1: the 8-bit image keeps its contrast (>> 4, not >> 8)."""
    gray = np.random.default_rng(4).integers(0, 256, (6, 8), dtype=np.uint8)
    for encoding in ('mono16', '16UC1'):
        msg = bagio.image_msg(5, gray, encoding='mono16')
        twelve_bit = (gray.astype('<u2') * 16 + 15).view(np.uint8).reshape(-1)
        msg = type(msg)(header=msg.header, height=6, width=8, encoding=encoding,
                        is_bigendian=0, step=16, data=twelve_bit)
        assert np.array_equal(messages.image_to_gray(through_cdr(msg, messages.IMAGE_TYPE)),
                              gray)


def test_an_odd_width_yuv422_image_is_a_size_mismatch():
    msg = bagio.image_msg(5, np.zeros((4, 5), np.uint8), encoding='yuyv')
    with pytest.raises(messages.ImageError) as err:
        messages.image_to_gray(msg)
    assert err.value.reason == 'size_mismatch'


@pytest.mark.parametrize('frame_id', ['map_ned', 'odom_ned', 'uav1/ned'])
def test_a_ned_pose_is_read_as_enu(frame_id):
    """
    Read a camera pose written in a NED frame back as the same pose in ENU.

    A camera pose written in a NED frame (x north, y east, z down) reads back as the same
    pose in ENU: position and rotation.
    """
    rng = np.random.default_rng(7)
    enu_from_optical = Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix()
    position_enu = np.array([12.0, -3.0, 80.0])
    ned_from_enu = messages.ENU_FROM_NED.T
    msg = bagio.pose_msg(5, ned_from_enu @ position_enu, ned_from_enu @ enu_from_optical,
                         frame_id=frame_id)
    _, position, quaternion, _, _ = messages.pose_from_msg(
        through_cdr(msg, messages.POSE_TYPES[0]), messages.POSE_TYPES[0])
    assert np.allclose(position, position_enu, atol=TOL['geometry'])
    assert np.allclose(Rotation.from_quat(quaternion).as_matrix(), enu_from_optical,
                       atol=TOL['geometry'])
    assert messages.is_ned_frame(frame_id) and not messages.is_ned_frame('map') and \
        not messages.is_ned_frame('planed_area')


def test_a_fisheye_calibration_is_refused_and_a_rational_one_kept():
    info = bagio.camera_info_msg(5, 640, 480, K, D=(0.1, 0.01, 0.0, 0.0, 0.0))
    fisheye = type(info)(header=info.header, height=480, width=640,
                         distortion_model='equidistant', d=np.array([0.1, 0.01, 0.0, 0.0]),
                         k=info.k, r=info.r, p=info.p, binning_x=0, binning_y=0, roi=info.roi)
    with pytest.raises(messages.ImageError) as err:
        messages.camera_from_info(through_cdr(fisheye, messages.CAMERA_INFO_TYPE))
    assert err.value.reason == 'unsupported_distortion_model'
    rational = type(info)(header=info.header, height=480, width=640,
                          distortion_model='rational_polynomial',
                          d=np.array([0.1, 0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0]), k=info.k,
                          r=info.r, p=info.p, binning_x=0, binning_y=0, roi=info.roi)
    camera = messages.camera_from_info(through_cdr(rational, messages.CAMERA_INFO_TYPE))
    assert camera.D.size == 8 and camera.D[5] == 0.02
    zero = type(info)(header=info.header, height=480, width=640,
                      distortion_model='equidistant', d=np.zeros(4), k=info.k, r=info.r,
                      p=info.p, binning_x=0, binning_y=0, roi=info.roi)
    assert not messages.camera_from_info(zero).has_prior  # no distortion in any model


@pytest.mark.parametrize('storage', bagio.STORAGES)
def test_a_bag_is_renamed_into_place_only_when_complete(tmp_path, storage):
    """
    A writer that fails part-way leaves nothing (no half bag to block the rerun).

    One that completes leaves the bag under its name, readable, and no temporary folder.
    """
    name = 'flight.bag' if storage == 'ros1' else 'flight'
    msg = bagio.image_msg(5, gray_image())
    with pytest.raises(RuntimeError):
        with bagio.BagWriter(tmp_path / name, storage) as writer:
            writer.write('/camera/image_raw', messages.IMAGE_TYPE, 5, msg)
            raise RuntimeError('the import failed part-way')
    assert list(tmp_path.iterdir()) == []
    with bagio.BagWriter(tmp_path / name, storage) as writer:
        writer.write('/camera/image_raw', messages.IMAGE_TYPE, 5, msg)
    assert [p.name for p in tmp_path.iterdir()] == [name]
    reader = bagio.open_reader([tmp_path / name])
    try:
        assert [c.topic for c in reader.connections] == ['/camera/image_raw']
    finally:
        reader.close()
