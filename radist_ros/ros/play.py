"""
Publish a recorded bag onto live ROS 2 topics with its original timing (``ros2 bag play``).

rosbags reads the bag, rclpy publishes the serialized CDR as it is (ROS 1 bags are converted
to CDR first), so no message is decoded on the way. Message classes come from the installed
interface packages (``<pkg>.msg.<Name>``).
"""

import importlib
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy

from ..bags.io import BagError, open_reader


def message_class(msgtype: str):
    """Return the rclpy message class of ``pkg/msg/Name``."""
    package, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as err:
        raise BagError(f'message type {msgtype} is not installed: {err}') from err


ACK_WAIT_S = 10.0  # at the end, how long reliable samples may take to be acknowledged


def play(node, bag: Path, rate: float = 1.0, topics: list[str] | None = None,
         loop: bool = False, should_stop=lambda: False, wait_for_subscribers_s: float = 1.0,
         reliability: str = 'reliable') -> int:
    """
    Publish ``bag`` through ``node``'s publishers; return the number of messages sent.

    :param rate: playback speed factor (2 = twice as fast as recorded).
    :param topics: only these topics (default: all).
    :param should_stop: polled between messages; True ends playback.
    :param wait_for_subscribers_s: how long to wait for every topic to have a subscriber
        (DDS discovery), so the first messages are not sent into the void.
    :param reliability: ``reliable`` (as ``ros2 bag play``) or ``best_effort`` (as most camera
        drivers and MAVROS publish). Reliable playback waits at the end until every sample is
        acknowledged, so the last frame is not lost with the process.
    """
    if rate <= 0:
        raise BagError(f'rate must be positive, got {rate}')
    reader = open_reader([Path(bag)])
    try:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        missing = set(topics or ()) - {c.topic for c in reader.connections}
        if missing:
            raise BagError(f'topics not in bag: {", ".join(sorted(missing))}')
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE
                         if reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT)
        publishers = {c.topic: node.create_publisher(message_class(c.msgtype), c.topic, qos)
                      for c in connections}
        deadline = time.monotonic() + wait_for_subscribers_s
        while time.monotonic() < deadline and \
                not all(p.get_subscription_count() for p in publishers.values()):
            time.sleep(0.05)
        sent = 0
        while True:
            start_wall, first_ns = time.monotonic(), None
            try:
                for connection, time_ns, raw in reader.messages(connections=connections):
                    if should_stop():
                        return sent
                    first_ns = time_ns if first_ns is None else first_ns
                    delay = start_wall + (time_ns - first_ns) / 1e9 / rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    if not reader.is2:
                        raw = reader.typestore.ros1_to_cdr(raw, connection.msgtype)
                    publishers[connection.topic].publish(bytes(raw))
                    sent += 1
            except BagError:
                raise
            except Exception as err:  # damaged chunk or database part-way
                raise BagError(f'bag damaged after {sent} messages: {err}') from err
            if not loop or should_stop():
                if reliability == 'reliable':
                    for publisher in publishers.values():
                        publisher.wait_for_all_acked(Duration(seconds=ACK_WAIT_S))
                return sent
    finally:
        reader.close()


def main(bag: Path, rate: float, topics: list[str] | None, loop: bool, wait_s: float,
         reliability: str, ros_args: list[str]) -> int:
    """``radist play``: a node ``radist_play`` that plays ``bag`` once (or ``loop``s)."""
    rclpy.init(args=['radist_play', *ros_args])
    node = rclpy.create_node('radist_play')
    try:
        sent = play(node, bag, rate, topics, loop, should_stop=lambda: not rclpy.ok(),
                    wait_for_subscribers_s=wait_s, reliability=reliability)
        print(f'played {sent} messages from {bag}')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
