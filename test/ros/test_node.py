"""The live monitor node over real rclpy and Fast DDS, fed by `radist play` from real bags."""

import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy', reason='ROS 2 wheels not installed (make test installs them)')
pytest.importorskip('radist_msgs.msg', reason='radist_msgs not built (make test builds it)')

from conftest import ROOT, TOL  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from domain_coordinator import domain_id  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CompressedImage, Image  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from radist_msgs.msg import DistortionEstimate  # noqa: E402
from radist_ros.bags import io as bagio  # noqa: E402
from radist_ros.bags.messages import corrected_distortion, stamp_ns  # noqa: E402
from radist_ros.core.conventions import opencv_k1_from_kappa1  # noqa: E402
from radist_ros.core.lens_models import Kappa  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.core.records import Camera  # noqa: E402
from radist_ros.offline.replay import replay_bag  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag  # noqa: E402
from radist_ros.ros.node import MonitorNode  # noqa: E402
from radist_ros.ros.play import play  # noqa: E402

CONFIG = ROOT / 'config' / 'monitor.yaml'
REMAP = ['--ros-args', '-r', 'image:=/camera/image_raw', '-r', 'pose:=/camera/pose',
         '-r', 'camera_info:=/camera/camera_info',
         '-r', 'image/compressed:=/camera/image_raw/compressed']


class Probe:
    """A test-side node that records what the monitor publishes."""

    def __init__(self, ctx):
        self.node = rclpy.create_node('probe', context=ctx)
        self.estimates, self.diagnostics, self.detected = [], [], []
        self.node.create_subscription(DistortionEstimate, '/monitor/estimate',
                                      self.estimates.append, 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      self.diagnostics.append, 100)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(Bool, '/monitor/detected',
                                      lambda m: self.detected.append(m.data), latched)

    def last_diag_values(self) -> dict:
        status = self.diagnostics[-1].status[0]
        return {kv.key: kv.value for kv in status.values}


@contextmanager
def monitor_graph(**parameters):
    """Monitor + probe on a private context and ROS domain, spun in a thread."""
    with domain_id() as dom:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=dom)
        node = MonitorNode(context=ctx, cli_args=REMAP,
                           parameter_overrides=[Parameter(k, value=v)
                                                for k, v in parameters.items()])
        probe = Probe(ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(probe.node)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        try:
            yield node, probe
        finally:
            executor.shutdown()
            thread.join(timeout=30)  # a busy CPU: destroying nodes under a spin raises
            node.destroy_node()
            probe.node.destroy_node()
            ctx.try_shutdown()


def wait_until(predicate, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return False


def play_and_settle(node, probe, bag, rate=3.0, frames=25, reliability='reliable'):
    """
    Play the bag and wait until the probe holds the node's latest estimate.

    Play the bag, wait until the worker has taken every frame and the probe holds the
    node's latest estimate.
    """
    play(probe.node, bag, rate=rate, wait_for_subscribers_s=5.0, reliability=reliability)
    assert wait_until(lambda: node._pipeline.frames_received >= frames and not node._images)
    time.sleep(0.5)  # the bag's trailing poses
    with node._lock:  # the worker has finished the frame it held
        latest = node._estimate
    if latest is not None:
        assert wait_until(lambda: probe.estimates and stamp_ns(probe.estimates[-1].header) ==
                          latest.stamp_ns, 20)


# PX4/MAVROS: base_link is FLU; a nadir camera with the image top towards the nose
BODY_FROM_OPTICAL = np.array([[0.0, -1, 0], [-1, 0, 0], [0, 0, -1]])
MOUNT_XYZW = [0.70710678, -0.70710678, 0.0, 0.0]


def odometry_msg(stamp, position, map_from_optical):
    """nav_msgs/Odometry of base_link, for a camera mounted at BODY_FROM_OPTICAL."""
    t = bagio.ros2_typestore().types
    pose = bagio.pose_msg(stamp, position, map_from_optical @ BODY_FROM_OPTICAL.T)
    zero = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    return t['nav_msgs/msg/Odometry'](
        header=pose.header, child_frame_id='base_link',
        pose=t['geometry_msgs/msg/PoseWithCovariance'](pose=pose.pose, covariance=np.zeros(36)),
        twist=t['geometry_msgs/msg/TwistWithCovariance'](
            twist=t['geometry_msgs/msg/Twist'](linear=zero, angular=zero),
            covariance=np.zeros(36)))


def write_odometry_bag(path, flight):
    return write_flight_bag(flight, path, pose_type='nav_msgs/msg/Odometry',
                            pose_msg=lambda i, stamp, position, rot:
                            odometry_msg(stamp, position, rot))


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('node_bags')
    out = {}
    for name, corner, encoding in (('raw15', 15.0, 'mono8'), ('jpeg15', 15.0, 'jpeg'),
                                   ('raw0', 0.0, 'mono8')):
        flight = Flight(FlightSpec(corner_px=corner, seed=31))
        write_flight_bag(flight, root / name, encoding=encoding)
        out[name] = (root / name, flight.kappa1)
    flight = Flight(FlightSpec(corner_px=15.0, seed=32))
    out['odom15'] = (write_odometry_bag(root / 'odom15', flight), flight.kappa1)
    spec = flight.spec
    k1 = opencv_k1_from_kappa1(flight.kappa1, spec.width, spec.height, spec.K)
    for name, k1_prior in (('calib_ok', k1), ('calib_bad', 0.4 * k1)):
        write_flight_bag(flight, root / name, D=(k1_prior, 0.0, 0.0, 0.0, 0.0))
        out[name] = (root / name, flight.kappa1)
    return out


@pytest.mark.parametrize('bag,params', [
    ('raw15', {'feature_method': 'sift'}),
    ('jpeg15', {'feature_method': 'orb', 'image_transport': 'compressed'}),
    ('odom15', {'pose_type': 'odometry', 'mount_xyzw': MOUNT_XYZW}),
])
def test_live_estimate_within_5_percent(bags, bag, params):
    path, truth = bags[bag]
    with monitor_graph(**params) as (node, probe):
        play_and_settle(node, probe, path)
        assert probe.estimates, 'no estimate published'
        last = probe.estimates[-1]
        assert last.kappa1 == pytest.approx(truth, rel=TOL['strip_rel'])
        assert last.detected and probe.detected[-1] is True
        assert 'paper' not in last.method and last.k1_opencv < 0
        assert wait_until(lambda: probe.diagnostics)
        values = probe.last_diag_values()
        assert values['detected'] == 'True' and int(values['frames_in_window']) >= 10


def test_distortion_free_strip_stays_undetected(bags):
    path, _ = bags['raw0']
    with monitor_graph() as (node, probe):
        play_and_settle(node, probe, path)
        assert probe.estimates and not any(e.detected for e in probe.estimates)
        assert wait_until(lambda: probe.detected) and probe.detected[-1] is False


@pytest.mark.parametrize('bag,detected', [('calib_ok', False), ('calib_bad', True)])
def test_calibration_in_camera_info(bags, bag, detected):
    """A plumb_bob calibration in CameraInfo is removed first; the residual is monitored."""
    path, truth = bags[bag]
    with monitor_graph() as (node, probe):
        play_and_settle(node, probe, path)
        last = probe.estimates[-1]
        assert last.detected is detected
        assert any(e.detected for e in probe.estimates) is detected
        assert last.kappa1_total == pytest.approx(truth, rel=TOL['strip_rel'])  # prior + residual


def test_live_and_replay_agree(bags, tmp_path):
    path, _ = bags['raw15']
    summary = replay_bag(path, make_params({'window_pairs': 16}), tmp_path / 'replay')
    with monitor_graph(queue_size=50) as (node, probe):
        play_and_settle(node, probe, path, rate=3.0)
        pipe = node._pipeline
        assert pipe.frames_dropped == 0 and node._dropped == 0, dict(pipe.frames_rejected)
        assert dict(pipe.frames_rejected) == summary['frames_rejected']
        assert probe.estimates[-1].kappa1 == pytest.approx(summary['kappa1'],
                                                           rel=TOL['live_vs_replay'])


def test_bad_input_is_reported_and_node_keeps_answering():
    with monitor_graph(image_transport='compressed', diagnostics_period_s=0.2) as (node, probe):
        pub_c = probe.node.create_publisher(CompressedImage, '/camera/image_raw/compressed', 10)
        pub_p = probe.node.create_publisher(PoseStamped, '/camera/pose', 10)
        assert wait_until(lambda: pub_c.get_subscription_count() and
                          pub_p.get_subscription_count(), 10)
        garbage = CompressedImage(format='jpeg', data=b'\xff\xd8 not a jpeg')
        garbage.header.stamp.sec = 1
        pub_c.publish(garbage)
        pose = PoseStamped()
        pose.pose.position.x = float('nan')
        pub_p.publish(pose)
        assert wait_until(lambda: probe.diagnostics and
                          'rejected.bad_compressed' in probe.last_diag_values() and
                          'poses_rejected.bad_pose' in probe.last_diag_values(), 20)
        client = probe.node.create_client(Trigger, '/monitor/reset')
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(Trigger.Request())
        assert wait_until(future.done, 10) and future.result().success


def test_unsupported_encoding_and_step_mismatch_on_diagnostics():
    with monitor_graph(diagnostics_period_s=0.2) as (node, probe):
        pub = probe.node.create_publisher(Image, '/camera/image_raw', 10)
        assert wait_until(lambda: pub.get_subscription_count(), 10)
        bad = Image(height=4, width=4, encoding='nv24', step=8, data=bytes(32))
        short = Image(height=4, width=4, encoding='mono8', step=8, data=bytes(16))
        for i, msg in enumerate((bad, short)):
            msg.header.stamp.sec = i + 1
            pub.publish(msg)
            time.sleep(0.2)
        for sec in (5, 3):  # decodable frames whose stamps go backwards
            ok = Image(height=4, width=4, encoding='mono8', step=4, data=bytes(16))
            ok.header.stamp.sec = sec
            pub.publish(ok)
            time.sleep(0.2)
        assert wait_until(lambda: probe.diagnostics and
                          {'rejected.unsupported_encoding', 'rejected.size_mismatch',
                           'rejected.out_of_order'} <= set(probe.last_diag_values()), 20)
        status, values = probe.diagnostics[-1].status[0], probe.last_diag_values()
        # no pose was ever published: an ERROR naming it, whatever the frames did
        assert status.level == DiagnosticStatus.ERROR and 'pose' in status.message
        assert values['frames_received'] == '4'  # every frame published was counted
        assert [values[f'rejected.{k}'] for k in ('unsupported_encoding', 'size_mismatch',
                                                  'out_of_order')] == ['1', '1', '1']


def test_runtime_parameters_and_corrected_camera_info(bags):
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import CameraInfo

    path, _ = bags['raw15']
    with monitor_graph() as (node, probe):
        infos = []
        probe.node.create_subscription(CameraInfo, '/monitor/camera_info', infos.append, 10)
        client = probe.node.create_client(SetParameters, '/monitor/set_parameters')
        assert client.wait_for_service(timeout_sec=10)

        def set_param(name, value):
            future = client.call_async(SetParameters.Request(
                parameters=[Parameter(name, value=value).to_parameter_msg()]))
            assert wait_until(future.done, 10)
            return future.result().results[0]

        assert not set_param('max_tilt_deg', 99.0).successful  # outside the declared range
        assert not set_param('image_transport', 'compressed').successful  # read-only
        assert set_param('detect_min_corner_px', 3.0).successful
        assert node.get_parameter('detect_min_corner_px').value == 3.0
        play_and_settle(node, probe, path)
        assert node._pipeline.params.detect_min_corner_px == 3.0
        assert wait_until(lambda: infos, 10)
        assert infos[-1].distortion_model == 'plumb_bob'
        # the estimate as a calibration: k1 k2 k3 fitted to kappa1 (no prior in this bag)
        camera = Camera(infos[-1].width, infos[-1].height, np.array(infos[-1].k).reshape(3, 3))
        assert list(infos[-1].d) == pytest.approx(corrected_distortion(
            camera, Kappa(probe.estimates[-1].kappa1)))


def test_overload_drops_oldest_and_counts(bags):
    path, _ = bags['raw15']
    with monitor_graph(queue_size=1, diagnostics_period_s=0.2) as (node, probe):
        errors, done = [], threading.Event()

        def read_diagnostics():  # as a second executor thread would, while the worker writes
            while not done.is_set():
                try:
                    node.diagnostics()
                except Exception as err:  # noqa: BLE001 - any error is the finding
                    errors.append(repr(err))

        reader = threading.Thread(target=read_diagnostics, daemon=True)
        reader.start()
        play(probe.node, path, rate=40.0, wait_for_subscribers_s=5.0)
        done.set()
        reader.join(timeout=10)
        assert not errors, errors[:3]
        assert wait_until(lambda: not node._images, 30)
        time.sleep(0.5)
        assert wait_until(lambda: int(probe.last_diag_values()['frames_dropped']) > 0, 10)
        # nothing silently lost: every frame published is processed, dropped by the worker's
        # queue or, at 40x the camera's rate, lost before the callback (the image reader's
        # history of IMAGE_DEPTH overflows while the executor waits) and counted from the
        # gaps in the stamps; all three are on /diagnostics
        lost = int(probe.last_diag_values()['frames_lost_upstream'])
        assert node._dropped + node._pipeline.frames_received + lost >= 20


def test_monitor_subprocess_takes_ros_args():
    import os
    import signal
    import subprocess
    import sys

    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom))
        proc = subprocess.Popen(
            [sys.executable, '-m', 'radist_ros', 'monitor', '--ros-args', '-r',
             '__node:=watcher', '-r', '__ns:=/uav1', '-p', 'diagnostics_period_s:=0.2',
             '--params-file', str(CONFIG)], env=env, stderr=subprocess.PIPE, text=True)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=dom)
        node = rclpy.create_node('listener', context=ctx)
        got = []
        node.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    assert got and got[-1].status[0].name == '/uav1/watcher: radial distortion'
    assert got[-1].status[0].level == DiagnosticStatus.ERROR  # no images, no poses yet
    assert proc.returncode == 0 and 'Traceback' not in err


def test_play_topic_filter_and_unknown_topic(bags):
    from radist_ros.bags.io import BagError

    path, _ = bags['raw0']
    with monitor_graph() as (node, probe):
        sent = play(probe.node, path, rate=50.0, topics=['/camera/camera_info'],
                    wait_for_subscribers_s=5.0)
        assert sent == 25  # one CameraInfo per image, nothing else
        with pytest.raises(BagError, match='not in bag'):
            play(probe.node, path, topics=['/nope'])


def test_best_effort_publishers_connect_and_a_forced_mismatch_is_named(bags):
    """
    MAVROS-style best-effort poses and camera: the default (auto) subscriptions follow them.

    Forcing a reliable image subscription hears nothing and /diagnostics says why.
    """
    path, truth = bags['raw15']
    with monitor_graph() as (node, probe):
        play_and_settle(node, probe, path, reliability='best_effort')
        assert probe.estimates[-1].kappa1 == pytest.approx(truth, rel=TOL['strip_rel'])
        values = probe.last_diag_values()
        assert 'best_effort/volatile (auto), 1 publisher' in values['qos.pose']
        assert 'best_effort/volatile (auto), 1 publisher' in values['qos.image']
    with monitor_graph(image_reliability='reliable', diagnostics_period_s=0.2) as (node, probe):
        pub = probe.node.create_publisher(Image, '/camera/image_raw', qos_profile_sensor_data)
        assert wait_until(lambda: probe.diagnostics and
                          'incompatible QoS (RELIABILITY)' in
                          probe.diagnostics[-1].status[0].message,
                          20)
        assert pub.get_subscription_count() == 0 and node._pipeline.frames_received == 0


def test_counters_survive_a_parameter_change(bags):
    path, _ = bags['raw0']
    with monitor_graph(diagnostics_period_s=0.2) as (node, probe):
        play_and_settle(node, probe, path)
        received = node._pipeline.frames_received
        node.set_parameters([Parameter('detect_min_corner_px', value=4.0)])
        assert wait_until(lambda: node._pipeline.params.detect_min_corner_px == 4.0, 10)
        assert node._pipeline.frames_received == received == 25
        time.sleep(0.5)
        assert probe.last_diag_values()['frames_received'] == '25'


def test_frames_wait_for_the_first_camera_info():
    """
    Hold a frame ahead of the first CameraInfo instead of rejecting it.

    A frame ahead of the first CameraInfo waits for it (camera_info_wait_s) instead of being
    rejected; without any CameraInfo it goes on to the pipeline once the wait is over (to be
    rejected there as no_camera_info when its poses come).
    """
    from sensor_msgs.msg import CameraInfo

    frame = Image(height=4, width=4, encoding='mono8', step=4, data=bytes(16))
    frame.header.stamp.sec = 1
    with monitor_graph(diagnostics_period_s=0.2, camera_info_wait_s=5.0) as (node, probe):
        pub = probe.node.create_publisher(Image, '/camera/image_raw', 10)
        pub_info = probe.node.create_publisher(CameraInfo, '/camera/camera_info', 10)
        assert wait_until(lambda: pub.get_subscription_count() and
                          pub_info.get_subscription_count(), 10)
        pub.publish(frame)
        time.sleep(1.0)
        assert node._pipeline.frames_received == 0  # held, not rejected
        pub_info.publish(CameraInfo(height=4, width=4, k=[4.0, 0, 2, 0, 4.0, 2, 0, 0, 1]))
        assert wait_until(lambda: node._pipeline.frames_received == 1, 10)
        assert 'no_camera_info' not in node._pipeline.frames_rejected
    with monitor_graph(diagnostics_period_s=0.2, camera_info_wait_s=0.5) as (node, probe):
        pub = probe.node.create_publisher(Image, '/camera/image_raw', 10)
        assert wait_until(lambda: pub.get_subscription_count(), 10)
        pub.publish(frame)
        time.sleep(0.2)
        assert node._pipeline.frames_received == 0
        assert wait_until(lambda: node._pipeline.frames_received == 1, 10)


def test_a_lens_change_in_flight_is_published(tmp_path):
    """
    10 px, then 15 px from frame 26 of 50.

    /diagnostics counts the change and says WARN with it, the estimates after it say since_change
    and are of the new lens.
    """
    from conftest import SMALL

    flight = Flight(FlightSpec(**{**SMALL, 'frames': 50}, corner_px=10.0, seed=5,
                               change_at_frame=26, corner_px_after=15.0))
    bag = write_flight_bag(flight, tmp_path / 'knock')
    with monitor_graph(diagnostics_period_s=0.2) as (node, probe):
        play_and_settle(node, probe, bag, rate=5.0, frames=50)
        assert wait_until(lambda: probe.last_diag_values().get('lens_changes') == '1', 10)
        status = probe.diagnostics[-1].status[0]
        assert status.level == DiagnosticStatus.WARN and 'lens changed in flight' in \
            status.message
        assert probe.last_diag_values()['last_lens_change'].startswith('corner 10.')
        last = probe.estimates[-1]
        assert last.method.endswith('/since_change')
        assert last.kappa1 == pytest.approx(flight.truth()['change']['kappa1_after'],
                                            rel=TOL['strip_rel'])


def test_two_cameras_in_two_namespaces_are_told_apart(bags):
    """
    Two monitors (/uav1 on the played camera, /uav2 on a silent one).

    Each status on /diagnostics carries its node's full name and its camera's frame id, and only
    /uav1 counts frames.
    """
    path, _ = bags['raw0']

    def remaps(ns, prefix):
        return ['--ros-args', '-r', f'__ns:={ns}', '-r', f'image:={prefix}/camera/image_raw',
                '-r', f'pose:={prefix}/camera/pose', '-r',
                f'camera_info:={prefix}/camera/camera_info']

    with domain_id() as dom:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=dom)
        over = [Parameter('diagnostics_period_s', value=0.2)]
        nodes = [MonitorNode(context=ctx, cli_args=remaps('/uav1', ''), parameter_overrides=over),
                 MonitorNode(context=ctx, cli_args=remaps('/uav2', '/uav2'),
                             parameter_overrides=over)]
        probe = Probe(ctx)
        executor = SingleThreadedExecutor(context=ctx)
        for node in (*nodes, probe.node):
            executor.add_node(node)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        try:
            play(probe.node, path, rate=5.0, wait_for_subscribers_s=5.0)
            assert wait_until(lambda: nodes[0]._pipeline.frames_received == 25, 60)
            time.sleep(0.5)
            latest = {}
            for array in list(probe.diagnostics):
                for status in array.status:
                    latest[status.name] = status
            one, two = (latest[f'/uav{i}/monitor: radial distortion'] for i in (1, 2))
            values = [{kv.key: kv.value for kv in s.values} for s in (one, two)]
            assert one.hardware_id == 'camera_optical' and two.hardware_id == 'camera'
            assert values[0]['frames_received'] == '25' and values[1]['frames_received'] == '0'
            assert values[1]['qos.image'].startswith('/uav2/camera/image_raw')
        finally:
            executor.shutdown()
            thread.join(timeout=30)
            for node in (*nodes, probe.node):
                node.destroy_node()
            ctx.try_shutdown()


def test_an_out_of_range_parameter_at_start_is_one_line():
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, '-m', 'radist_ros', 'monitor', '--ros-args', '-p',
                           'max_tilt_deg:=1.0e3'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and 'Traceback' not in proc.stderr
    assert 'max_tilt_deg out of range' in proc.stderr.strip().splitlines()[-1]


def test_a_full_window_is_refined_while_the_estimates_go_on(bags):
    """
    The window's adjustment runs in a process of its own, beside the per-keyframe path.

    With a window of 6 pairs it starts once the window is full. While it runs, estimates of
    keyframes after the window it took keep arriving (the per-keyframe path does not wait);
    its result on ~/refined_estimate names the model and is within 5 % of the truth.
    """
    path, truth = bags['raw15']
    refined, arrivals = [], []
    with monitor_graph(window_pairs=6) as (node, probe):
        probe.node.create_subscription(
            DistortionEstimate, '/monitor/refined_estimate',
            lambda m: refined.append((time.monotonic(), m)), 10)
        probe.node.create_subscription(
            DistortionEstimate, '/monitor/estimate',
            lambda m: arrivals.append((time.monotonic(), stamp_ns(m.header))), 100)
        play_and_settle(node, probe, path)
        assert wait_until(lambda: refined, 60), 'no refinement published'
        first_at, first = refined[0]
        assert first.method.startswith('refined/kappa1') and first.detected
        assert first.kappa1 == pytest.approx(truth, rel=TOL['strip_rel'])
        # keyframes newer than the window it adjusted were estimated before it finished
        assert any(stamp > stamp_ns(first.header) and at < first_at for at, stamp in arrivals)
        assert wait_until(lambda: probe.diagnostics and
                          int(probe.last_diag_values()['refinements']) >= 1)
        assert probe.last_diag_values()['refined'].startswith('refined/kappa1')
