"""
Reading and writing bags with rosbags (ROS 1 .bag, ROS 2 sqlite3 and mcap), no ROS needed.

Errors from the storage layers are translated into :class:`BagError` with what and where.
"""

import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import cv2
import numpy as np
from rosbags.convert.converter import default_message, migrate_message
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..core.conventions import quaternion_xyzw_from_matrix
from .messages import (
    CAMERA_INFO_TYPE,
    COMPRESSED_TYPE,
    IMAGE_ENCODINGS,
    IMAGE_TYPE,
    POSE_TYPES,
    fill_estimate_msg,
    fill_refined_msg,
    fill_relative_orientation_msg,
    sec_nanosec,
)

STORAGES = ('mcap', 'sqlite3', 'ros1')
# what rosbags says of a bag that carries no message definitions (rosbag2 before Iron: Humble's
# sqlite3 recordings), read with Jazzy's then
NO_DEFINITIONS = 'no type definitions'


@cache
def ros2_typestore():
    """
    Return ROS 2 Jazzy's typestore, built when first needed (80 ms of a replay's start-up).

    Messages are written with it; bags are read with the definitions they carry, with it
    only when they carry none (:func:`open_reader`).
    """
    return get_typestore(Stores.ROS2_JAZZY)


@cache
def ros1_typestore():
    """Return ROS 1 Noetic's typestore, built when a ROS 1 bag is first written (80 ms)."""
    return get_typestore(Stores.ROS1_NOETIC)


class BagError(Exception):
    """A bag that cannot be read (missing, corrupt, truncated) or lacks what is needed."""


@dataclass(frozen=True)
class Topics:
    """The topics a replay reads and their message types."""

    image: str
    image_type: str
    pose: str
    pose_type: str
    camera_info: str | None


def header_msg(stamp_ns: int, frame_id: str):
    """std_msgs/Header with an int-nanosecond stamp."""
    t = ros2_typestore().types
    sec, nanosec = sec_nanosec(stamp_ns)
    stamp = t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)
    return t['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)


def _pixels(gray: np.ndarray, encoding: str) -> tuple[np.ndarray, int]:
    """
    ``gray`` laid out in ``encoding`` (uint8 rows), and the bytes per pixel.

    mono16 / 16UC1 scale by 257 (full range); colour encodings repeat the grey value; the
    Bayer encodings sample the grey image through the mosaic (every site carries the grey
    value); the 4:2:2 encodings carry it as Y with neutral chroma (128).
    """
    enc = encoding.lower()
    if enc in ('mono16', '16uc1'):
        return (gray.astype('<u2') * 257).view(np.uint8).reshape(gray.shape[0], -1), 2
    if enc in ('mono8', '8uc1') or enc.startswith('bayer_'):
        return gray, 1
    if enc in ('yuv422', 'uyvy', 'yuv422_yuy2', 'yuyv'):
        packed = np.full((gray.shape[0], gray.shape[1], 2), 128, np.uint8)
        packed[:, :, 1 if enc in ('yuv422', 'uyvy') else 0] = gray
        return packed.reshape(gray.shape[0], -1), 2
    channels = 4 if enc.endswith('a8') else 3
    return np.repeat(gray[:, :, None], channels, axis=2).reshape(gray.shape[0], -1), channels


def image_msg(stamp_ns: int, gray: np.ndarray, frame_id: str = 'camera_optical',
              encoding: str = 'mono8'):
    """sensor_msgs/Image of a grey image in any of :data:`IMAGE_ENCODINGS` (little endian)."""
    if encoding not in IMAGE_ENCODINGS:
        raise ValueError(f'encoding {encoding!r} not one of {", ".join(IMAGE_ENCODINGS)}')
    h, w = gray.shape
    rows, bytes_per_px = _pixels(gray, encoding)
    return ros2_typestore().types[IMAGE_TYPE](
        header=header_msg(stamp_ns, frame_id), height=h, width=w, encoding=encoding,
        is_bigendian=0, step=w * bytes_per_px, data=np.ascontiguousarray(rows).reshape(-1))


def compressed_msg(stamp_ns: int, gray: np.ndarray, frame_id: str = 'camera_optical',
                   quality: int = 95, image_format: str = 'jpeg'):
    """sensor_msgs/CompressedImage, jpeg (``quality`` 0-100) or png."""
    ext, options = {'jpeg': ('.jpg', [cv2.IMWRITE_JPEG_QUALITY, quality]),
                    'png': ('.png', [])}[image_format]
    ok, buf = cv2.imencode(ext, gray, options)
    if not ok:
        raise ValueError(f'{image_format} encoding failed')
    return encoded_image_msg(stamp_ns, buf.tobytes(), image_format, frame_id)


def encoded_image_msg(stamp_ns: int, data: bytes, image_format: str = 'jpeg',
                      frame_id: str = 'camera_optical'):
    """sensor_msgs/CompressedImage around already encoded bytes (e.g. a camera's JPEG file)."""
    return ros2_typestore().types[COMPRESSED_TYPE](header=header_msg(stamp_ns, frame_id),
                                                   format=image_format,
                                                   data=np.frombuffer(data, np.uint8))


def camera_info_msg(stamp_ns: int, width: int, height: int, K: np.ndarray,
                    D=(0.0, 0.0, 0.0, 0.0, 0.0), frame_id: str = 'camera_optical'):
    """sensor_msgs/CameraInfo, plumb_bob, P = [K | 0]."""
    t = ros2_typestore().types
    P = np.hstack([K, np.zeros((3, 1))])
    roi = t['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return t[CAMERA_INFO_TYPE](header=header_msg(stamp_ns, frame_id), height=height, width=width,
                               distortion_model='plumb_bob', d=np.asarray(D, float),
                               k=K.reshape(-1).astype(float), r=np.eye(3).reshape(-1),
                               p=P.reshape(-1).astype(float), binning_x=0, binning_y=0, roi=roi)


def pose_msg(stamp_ns: int, position_m: np.ndarray, map_from_optical: np.ndarray,
             frame_id: str = 'map', attitude_known: bool | None = None,
             attitude_sigma_deg: float | None = None):
    """
    geometry_msgs/PoseStamped of the camera optical frame in ``frame_id``.

    With ``attitude_known`` given, a PoseWithCovarianceStamped whose rotation variances are -1 when
    it is false (orientation not measured, :func:`~radist_ros.bags.messages.attitude_unknown`),
    else ``attitude_sigma_deg`` squared (rad^2) when given, else zero (not stated).
    """
    t = ros2_typestore().types
    q = quaternion_xyzw_from_matrix(map_from_optical)
    pose = t['geometry_msgs/msg/Pose'](
        position=t['geometry_msgs/msg/Point'](x=float(position_m[0]), y=float(position_m[1]),
                                              z=float(position_m[2])),
        orientation=t['geometry_msgs/msg/Quaternion'](x=float(q[0]), y=float(q[1]),
                                                      z=float(q[2]), w=float(q[3])))
    if attitude_known is None:
        return t[POSE_TYPES[0]](header=header_msg(stamp_ns, frame_id), pose=pose)
    covariance = np.zeros((6, 6))
    if not attitude_known:
        covariance[3:, 3:] = -np.eye(3)
    elif attitude_sigma_deg is not None:
        covariance[3:, 3:] = np.radians(attitude_sigma_deg)**2 * np.eye(3)
    return t[POSE_TYPES[1]](header=header_msg(stamp_ns, frame_id),
                            pose=t['geometry_msgs/msg/PoseWithCovariance'](
                                pose=pose, covariance=covariance.reshape(-1)))


class BagWriter:
    """
    A bag writer for a few topics.

    ``write(topic, msgtype, stamp_ns, msg)`` with ROS 2 (rosbags Jazzy) messages. ``storage`` is
    ``mcap`` or ``sqlite3`` (rosbag2 folder) or ``ros1`` (a ROS 1 ``.bag`` file; messages are
    migrated to the Noetic definitions, e.g. CameraInfo ``d``/``k`` become ``D``/``K`` and headers
    get ``seq``).

    The bag is written under a hidden folder beside ``path`` and renamed into place when the
    ``with`` block ends without an error; after an error nothing is left, so a failed or
    interrupted run never leaves half a bag that blocks the next one.
    """

    def __init__(self, path: str | Path, storage: str = 'mcap', typestore=None):
        if storage not in STORAGES:
            raise BagError(f'unknown storage {storage!r} ({", ".join(STORAGES)})')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{path} exists already')
        self._ros1 = storage == 'ros1'
        self._storage = storage
        self._typestore = typestore or ros2_typestore()  # the messages' own
        self._partial_dir: Path | None = None
        self._writer = None
        self._connections = {}
        self._migration_cache: dict = {}

    def __enter__(self) -> 'BagWriter':
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._partial_dir = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.', suffix='.partial',
                                                  dir=self.path.parent))
        partial = self._partial_dir / self.path.name  # the bag's own name inside
        if self._ros1:
            self._writer = Writer1(partial)
        else:
            plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[self._storage]
            self._writer = Writer(partial, version=9, storage_plugin=plugin)
        try:
            self._writer.open()
        except BaseException:
            shutil.rmtree(self._partial_dir, ignore_errors=True)
            raise
        return self

    def __exit__(self, exc_type, *exc) -> None:
        try:
            self._writer.close()
            if exc_type is None:
                if self.path.exists():
                    raise BagError(f'{self.path} appeared while it was written')
                os.replace(self._partial_dir / self.path.name, self.path)
        finally:
            shutil.rmtree(self._partial_dir, ignore_errors=True)

    def set_custom_data(self, key: str, value: str) -> None:
        """Set a key of rosbag2 ``metadata.yaml`` ``custom_data`` (ROS 1 bags: ignored)."""
        if not self._ros1:
            self._writer.set_custom_data(key, value)

    def write(self, topic: str, msgtype: str, stamp_ns: int, msg) -> None:
        store = ros1_typestore() if self._ros1 else self._typestore
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                   typestore=store)
        if self._ros1:
            msg = migrate_message(self._typestore, store, msgtype, msgtype,
                                  self._migration_cache, msg)
            raw = store.serialize_ros1(msg, msgtype)
        else:
            raw = store.serialize_cdr(msg, msgtype)
        self._writer.write(self._connections[topic], stamp_ns, raw)


def _pick(reader: AnyReader, types: tuple[str, ...], wanted: str | None, what: str) -> str | None:
    by_topic = {c.topic: c.msgtype for c in reader.connections}
    if wanted is not None:
        if wanted not in by_topic:
            raise BagError(f'topic {wanted} not in bag (topics: {", ".join(sorted(by_topic))})')
        if by_topic[wanted] not in types:
            raise BagError(f'topic {wanted} has type {by_topic[wanted]}, expected {what}')
        return wanted
    found = sorted(t for t, m in by_topic.items() if m in types)
    if len(found) > 1:
        raise BagError(f'several {what} topics ({", ".join(found)}): choose one with an option')
    return found[0] if found else None


def find_topics(reader: AnyReader, image: str | None = None, pose: str | None = None,
                camera_info: str | None = None) -> Topics:
    """Resolve the image, pose and camera_info topics, automatically when unambiguous."""
    image_topic = _pick(reader, (IMAGE_TYPE, COMPRESSED_TYPE), image, 'image')
    if image_topic is None:
        raise BagError('no sensor_msgs/Image or CompressedImage topic in bag')
    pose_topic = _pick(reader, POSE_TYPES, pose, 'pose')
    if pose_topic is None:
        raise BagError('no pose topic (PoseStamped, PoseWithCovarianceStamped, Odometry) in bag')
    info_topic = _pick(reader, (CAMERA_INFO_TYPE,), camera_info, 'camera_info')
    types = {c.topic: c.msgtype for c in reader.connections}
    return Topics(image_topic, types[image_topic], pose_topic, types[pose_topic], info_topic)


BAG_SUFFIXES = ('.bag', '.mcap', '.db3')
PHOTO_SUFFIXES = ('.jpg', '.jpeg')


def not_a_bag(path: Path) -> str:
    """
    Say why ``path`` cannot be a bag at all, or '' when it may be one.

    Why ``path`` cannot be a bag at all (no bag file in a folder, a file of another kind),
    naming what it is instead; '' when it may be one (damaged or not).
    """
    path = Path(path)
    if path.is_dir():
        if (path / 'metadata.yaml').exists() or any(
                p.suffix in BAG_SUFFIXES[1:] for p in path.iterdir()):
            return ''
        photos = sum(1 for p in path.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES)
        hint = (f'; it holds {photos} photos: make a bag of them with `radist import-images '
                f'{path} --out BAG`' if photos else '')
        return f'not a bag: no metadata.yaml, .mcap or .db3 in {path}{hint}'
    if path.suffix not in BAG_SUFFIXES:
        return f'not a bag: {path} is neither a .bag, .mcap or .db3 file nor a rosbag2 folder'
    return ''


def open_reader(paths: list[Path]) -> AnyReader:
    """Open a bag with AnyReader; raise :class:`BagError` saying why it cannot be opened."""
    for path in paths:
        if not path.exists():
            raise BagError(f'{path}: no such bag')
        if not_a_bag(path):
            raise BagError(not_a_bag(path))
    try:
        try:
            reader = AnyReader(paths)
            reader.open()
        except AnyReaderError as err:
            if NO_DEFINITIONS not in str(err):
                raise
            reader = AnyReader(paths, default_typestore=ros2_typestore())
            reader.open()
    except Exception as err:  # rosbags raises many kinds for damaged files
        raise BagError(f'{paths[0]}: cannot open bag: {err}') from err
    return reader


def read_messages(reader: AnyReader, topics: Topics):
    """
    Yield (topic, msgtype, receive_time_ns, message) in time order.

    :class:`BagError` with the last good timestamp when the bag turns out damaged part-way.
    """
    wanted = {topics.image, topics.pose} | ({topics.camera_info} if topics.camera_info else set())
    connections = [c for c in reader.connections if c.topic in wanted]
    first_ns = last_ns = None
    try:
        for connection, time_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            first_ns = time_ns if first_ns is None else first_ns
            last_ns = time_ns
            yield connection.topic, connection.msgtype, time_ns, msg
    except Exception as err:  # truncated chunk, bad CDR, sqlite or mcap damage
        where = f'{(last_ns - first_ns) / 1e9:.3f} s after the first message' \
            if last_ns is not None else 'before the first message'
        kind = '' if isinstance(err, BagError) else f'{type(err).__name__}: '
        raise BagError(f'bag damaged {where}: {kind}{err}') from err


def describe(reader: AnyReader) -> list[dict]:
    """Per topic: type, message count and mean rate (Hz) over the bag's duration."""
    duration_s = max((reader.end_time - reader.start_time) / 1e9, 1e-9)
    counts: dict[str, dict] = {}
    for c in reader.connections:
        row = counts.setdefault(c.topic, {'topic': c.topic, 'type': c.msgtype, 'count': 0})
        row['count'] += c.msgcount
    for row in counts.values():
        row['rate_hz'] = row['count'] / duration_s
    return sorted(counts.values(), key=lambda r: r['topic'])


RESULT_TOPICS = {
    'estimate': ('/radist/estimate', 'radist_msgs/msg/DistortionEstimate'),
    'relative_orientation': ('/radist/relative_orientation',
                             'radist_msgs/msg/RelativeOrientation'),
    'detected': ('/radist/detected', 'std_msgs/msg/Bool'),
    'refined_estimate': ('/radist/refined_estimate', 'radist_msgs/msg/DistortionEstimate'),
}


def msg_defs_dir() -> Path:
    """
    Return the folder of radist_msgs' ``.msg`` files.

    The source tree's ``msg_defs/msg`` or, installed, ``share/radist_ros/msg_defs/msg`` (setup.py
    data_files).
    """
    candidates = [Path(__file__).resolve().parents[2] / 'msg_defs' / 'msg',
                  Path(sys.prefix) / 'share' / 'radist_ros' / 'msg_defs' / 'msg']
    for path in candidates:
        if any(path.glob('*.msg')):
            return path
    raise BagError('radist_msgs .msg files not found (looked in '
                   + ', '.join(str(p) for p in candidates) + ')')


def results_typestore():
    """
    Return the Jazzy typestore with the radist_msgs types registered.

    The Jazzy typestore with the radist_msgs types registered from the ``.msg`` files
    (one source of truth: the same files colcon builds the interface package from).
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(msg_defs_dir().glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'radist_msgs/msg/{path.stem}'))
    store.register(types)
    return store


def write_results_bag(path: Path, pairs, estimates, refined=None, storage: str = 'mcap'
                      ) -> None:
    """
    Write the replay's results as a bag.

    ``/radist/estimate`` (DistortionEstimate), ``/radist/relative_orientation``
    (RelativeOrientation) and ``/radist/detected`` (std_msgs/Bool, on every change), each stamped
    with its keyframe's image stamp; with ``refined``, a tuple (RefinedEstimate, stamp_ns,
    prior_kappa1, detected), the flight's adjustment on ``/radist/refined_estimate`` as the
    node publishes it (:func:`~radist_ros.bags.messages.fill_refined_msg`).
    """
    store = results_typestore()
    messages = []
    for rec in pairs:
        msg = default_message(store, RESULT_TOPICS['relative_orientation'][1])
        fill_relative_orientation_msg(msg, rec)
        messages.append((rec.stamp_right_ns, 0, 'relative_orientation', msg))
    detected = None
    for est in estimates:
        msg = default_message(store, RESULT_TOPICS['estimate'][1])
        fill_estimate_msg(msg, est)
        messages.append((est.stamp_ns, 1, 'estimate', msg))
        if est.detected != detected:
            detected = est.detected
            messages.append((est.stamp_ns, 2, 'detected',
                             store.types['std_msgs/msg/Bool'](data=bool(detected))))
    if refined is not None:
        msg = default_message(store, RESULT_TOPICS['refined_estimate'][1])
        fill_refined_msg(msg, *refined)
        messages.append((refined[1], 3, 'refined_estimate', msg))
    with BagWriter(path, storage, typestore=store) as writer:
        for stamp, _, key, msg in sorted(messages, key=lambda m: (m[0], m[1])):
            topic, msgtype = RESULT_TOPICS[key]
            writer.write(topic, msgtype, stamp, msg)
