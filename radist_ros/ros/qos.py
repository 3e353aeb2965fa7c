"""
Subscriptions whose QoS follows the publishers on their topic, as ``ros2 bag record`` does.

A reliable subscription hears nothing from a best-effort publisher (MAVROS poses, most camera
drivers' sensor-data QoS); a best-effort subscription to a reliable publisher gets best-effort
delivery, which between processes loses most 1.2 MB camera frames with Fast DDS's default
shared-memory segment (measured: 3-6 of 12 frames; README, "Live"). So in ``auto`` mode the
subscription is made once a publisher of the right type is seen: reliable when every such
publisher offers reliable, best effort otherwise; transient local when every one is. It is
made again when the publishers change, so it never stays incompatible with them.
``reliable`` and ``best_effort`` force a reliability instead (durability volatile).

The middleware's incompatible-QoS and lost-sample events are counted, and publishers of
another type on the topic are named, so /diagnostics can say why nothing arrives.
"""

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_policy_name_from_kind,
)

MODES = ('auto', 'reliable', 'best_effort')


def following_profile(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """Choose the QoS compatible with every offered profile and as strong as they allow."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _name(policy) -> str:
    return policy.name.lower()


class FollowingSubscription:
    """
    One subscription of ``node`` on ``topic`` whose QoS follows ``mode`` (see module doc).

    Call :meth:`follow` periodically on the executor thread; it is cheap (one graph query).
    Counters are plain ints written by middleware-event callbacks on the executor thread.
    """

    def __init__(self, node, msg_type, topic: str, callback, depth: int, mode: str = 'auto'):
        if mode not in MODES:
            raise ValueError(f'QoS mode must be one of {", ".join(MODES)}, got {mode!r}')
        self._node, self._type, self._callback = node, msg_type, callback
        self._depth, self.mode = depth, mode
        self.topic = node.resolve_topic_name(topic)
        self._type_name = '{}/msg/{}'.format(msg_type.__module__.split('.')[0],
                                             msg_type.__name__)
        self.qos: QoSProfile | None = None
        self.publishers = 0
        self.other_types: list[str] = []
        self.incompatible = 0
        self.incompatible_policy = ''
        self.samples_lost = 0
        self._subscription = None
        if mode != 'auto':
            self._subscribe(QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=depth,
                reliability=ReliabilityPolicy.RELIABLE if mode == 'reliable'
                else ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE))

    def follow(self) -> None:
        """Look at the topic's publishers; in ``auto`` mode (re)subscribe to match them."""
        infos = self._node.get_publishers_info_by_topic(self.topic)
        ours = [i.qos_profile for i in infos if i.topic_type == self._type_name]
        self.publishers = len(ours)
        self.other_types = sorted({i.topic_type for i in infos} - {self._type_name})
        if self.mode != 'auto' or not ours:
            return  # no publisher: keep what there is, a camera driver may be restarting
        wanted = following_profile(ours, self._depth)
        if self.qos is None or (wanted.reliability, wanted.durability) != \
                (self.qos.reliability, self.qos.durability):
            if self._subscription is not None:
                self._node.destroy_subscription(self._subscription)
            self._subscribe(wanted)
            self._node.get_logger().info(f'{self.topic}: subscribed {self.describe_qos()} '
                                         f'to match {len(ours)} publisher(s)')

    def _subscribe(self, qos: QoSProfile) -> None:
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible,
                                            message_lost=self._on_lost)
        self.qos, self.incompatible, self.incompatible_policy = qos, 0, ''
        self._subscription = self._node.create_subscription(
            self._type, self.topic, self._callback, qos, event_callbacks=events)

    def _on_incompatible(self, status) -> None:
        self.incompatible = status.total_count
        self.incompatible_policy = qos_policy_name_from_kind(status.last_policy_kind)
        self._node.get_logger().warning(
            f'{self.topic}: a publisher offers a QoS incompatible with this subscription '
            f'({self.describe_qos()}): {self.incompatible_policy}',
            throttle_duration_sec=5.0)

    def _on_lost(self, status) -> None:
        self.samples_lost = status.total_count

    def describe_qos(self) -> str:
        """``reliable/volatile`` and the like, or ``waiting for a publisher``."""
        if self.qos is None:
            return 'waiting for a publisher'
        return f'{_name(self.qos.reliability)}/{_name(self.qos.durability)}'

    def problem(self) -> str:
        """Why this subscription may hear nothing, or ''."""
        if self.incompatible:
            return (f'{self.topic}: incompatible QoS ({self.incompatible_policy}) with a '
                    f'publisher, subscribed {self.describe_qos()} (mode {self.mode})')
        if self.other_types and not self.publishers:
            return f'{self.topic}: published as {", ".join(self.other_types)}, ' \
                   f'expected {self._type_name}'
        return ''
