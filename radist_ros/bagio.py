"""Reading and writing bags with rosbags (ROS 1 .bag, ROS 2 sqlite3 and mcap), no ROS needed.

Errors from the storage layers are translated into :class:`BagError` with what and where.
"""

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .conventions import quaternion_xyzw_from_matrix
from .rosconv import CAMERA_INFO_TYPE, COMPRESSED_TYPE, IMAGE_TYPE, POSE_TYPES

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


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


def _header(stamp_ns: int, frame_id: str):
    t = TYPESTORE.types
    return t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id)


def image_msg(stamp_ns: int, gray: np.ndarray, frame_id: str = 'camera_optical'):
    """sensor_msgs/Image, mono8."""
    h, w = gray.shape
    return TYPESTORE.types[IMAGE_TYPE](header=_header(stamp_ns, frame_id), height=h, width=w,
                                       encoding='mono8', is_bigendian=0, step=w,
                                       data=np.ascontiguousarray(gray).reshape(-1))


def compressed_msg(stamp_ns: int, gray: np.ndarray, frame_id: str = 'camera_optical',
                   quality: int = 95):
    """sensor_msgs/CompressedImage, jpeg."""
    ok, buf = cv2.imencode('.jpg', gray, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError('JPEG encoding failed')
    return TYPESTORE.types[COMPRESSED_TYPE](header=_header(stamp_ns, frame_id), format='jpeg',
                                            data=buf.reshape(-1))


def camera_info_msg(stamp_ns: int, width: int, height: int, K: np.ndarray,
                    D=(0.0, 0.0, 0.0, 0.0, 0.0), frame_id: str = 'camera_optical'):
    """sensor_msgs/CameraInfo, plumb_bob, P = [K | 0]."""
    t = TYPESTORE.types
    P = np.hstack([K, np.zeros((3, 1))])
    roi = t['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return t[CAMERA_INFO_TYPE](header=_header(stamp_ns, frame_id), height=height, width=width,
                               distortion_model='plumb_bob', d=np.asarray(D, float),
                               k=K.reshape(-1).astype(float), r=np.eye(3).reshape(-1),
                               p=P.reshape(-1).astype(float), binning_x=0, binning_y=0, roi=roi)


def pose_msg(stamp_ns: int, position_m: np.ndarray, map_from_optical: np.ndarray,
             frame_id: str = 'map'):
    """geometry_msgs/PoseStamped of the camera optical frame in ``frame_id``."""
    t = TYPESTORE.types
    q = quaternion_xyzw_from_matrix(map_from_optical)
    pose = t['geometry_msgs/msg/Pose'](
        position=t['geometry_msgs/msg/Point'](x=float(position_m[0]), y=float(position_m[1]),
                                              z=float(position_m[2])),
        orientation=t['geometry_msgs/msg/Quaternion'](x=float(q[0]), y=float(q[1]),
                                                      z=float(q[2]), w=float(q[3])))
    return t[POSE_TYPES[0]](header=_header(stamp_ns, frame_id), pose=pose)


class BagWriter:
    """A rosbag2 writer for a few topics: ``write(topic, msgtype, stamp_ns, msg)``."""

    def __init__(self, path: str | Path, storage: str = 'mcap'):
        plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}.get(storage)
        if plugin is None:
            raise BagError(f'unknown storage {storage!r} (mcap or sqlite3)')
        if Path(path).exists():
            raise BagError(f'{path} exists already')
        self._writer = Writer(Path(path), version=9, storage_plugin=plugin)
        self._connections = {}

    def __enter__(self) -> 'BagWriter':
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def write(self, topic: str, msgtype: str, stamp_ns: int, msg) -> None:
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                   typestore=TYPESTORE)
        self._writer.write(self._connections[topic], stamp_ns,
                           TYPESTORE.serialize_cdr(msg, msgtype))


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


def open_reader(paths: list[Path]) -> AnyReader:
    """An opened AnyReader, or :class:`BagError` saying why the bag cannot be opened."""
    for path in paths:
        if not path.exists():
            raise BagError(f'{path}: no such bag')
    reader = AnyReader(paths, default_typestore=TYPESTORE)
    try:
        reader.open()
    except Exception as err:  # rosbags raises many kinds for damaged files
        raise BagError(f'{paths[0]}: cannot open bag: {err}') from err
    return reader


def read_messages(reader: AnyReader, topics: Topics):
    """Yield (topic, msgtype, receive_time_ns, message) in time order; :class:`BagError` with
    the last good timestamp when the bag turns out damaged part-way."""
    wanted = {topics.image, topics.pose} | ({topics.camera_info} if topics.camera_info else set())
    connections = [c for c in reader.connections if c.topic in wanted]
    last_ns = None
    try:
        for connection, time_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            last_ns = time_ns
            yield connection.topic, connection.msgtype, time_ns, msg
    except BagError:
        raise
    except Exception as err:  # truncated chunk, bad CDR, sqlite or mcap damage
        where = f'after t={last_ns} ns' if last_ns is not None else 'before the first message'
        raise BagError(f'bag damaged {where}: {type(err).__name__}: {err}') from err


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
