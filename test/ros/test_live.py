"""
The live path between processes, as a user runs it.

`radist monitor` and `radist play` (or a camera driver) in separate processes over Fast DDS, on a
loaded CPU.
"""

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip('rclpy', reason='ROS 2 wheels not installed (make test installs them)')
pytest.importorskip('radist_msgs.msg', reason='radist_msgs not built (make test builds it)')

from conftest import TOL  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from domain_coordinator import domain_id  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from radist_msgs.msg import DistortionEstimate  # noqa: E402
from radist_ros.bags.messages import stamp_ns  # noqa: E402
from radist_ros.core.params import make_params  # noqa: E402
from radist_ros.offline.replay import replay_bag  # noqa: E402
from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag  # noqa: E402

pytestmark = pytest.mark.slow
FRAMES = 12
REMAP = ['-r', 'image:=/camera/image_raw', '-r', 'pose:=/camera/pose',
         '-r', 'camera_info:=/camera/camera_info']
BUSY_S = 120  # each busy process ends by itself after this long, whatever the test does
BUSY = f'import time\nend = time.monotonic() + {BUSY_S}\nwhile time.monotonic() < end: pass'


def _radist(*args):
    return [sys.executable, '-m', 'radist_ros', *args]


def test_every_frame_of_a_full_size_strip_arrives_on_a_loaded_cpu(tmp_path):
    """
    Receive every frame of a full-size strip on a loaded CPU.

    12 frames of 1280 x 960 mono8 at 1 Hz (the issue's case: 3-6 of 12 arrived best effort)
    with both cores kept busy: every frame is received and every estimate is the replay's of
    the same keyframe (the replay may add one: at the end of a bag the last frame skipped for
    its overlap becomes a keyframe, which a live stream cannot know).
    """
    flight = Flight(FlightSpec(frames=FRAMES, frame_overlap=0.7, corner_px=15.0, seed=3))
    bag = write_flight_bag(flight, tmp_path / 'strip')
    replay_bag(bag, make_params({}), tmp_path / 'replay')
    with open(tmp_path / 'replay' / 'estimates.csv') as f:
        replayed = {int(row['stamp_ns']): float(row['kappa1']) for row in csv.DictReader(f)}
    busy = [subprocess.Popen([sys.executable, '-c', BUSY]) for _ in range(os.cpu_count() or 2)]
    try:
        with domain_id() as dom:
            env = dict(os.environ, ROS_DOMAIN_ID=str(dom))
            monitor = subprocess.Popen(_radist('monitor', '--ros-args', *REMAP, '-p',
                                               'diagnostics_period_s:=0.2'),
                                       env=env, stderr=subprocess.PIPE, text=True)
            ctx = rclpy.Context()
            rclpy.init(context=ctx, domain_id=dom)
            node = rclpy.create_node('live_probe', context=ctx)
            estimates, diagnostics = [], []
            node.create_subscription(DistortionEstimate, '/monitor/estimate',
                                     estimates.append, 100)
            node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 100)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)

            def spin_until(predicate, timeout_s):
                deadline = time.monotonic() + timeout_s
                while time.monotonic() < deadline and not predicate():
                    executor.spin_once(timeout_sec=0.1)
                return predicate()

            def diag():
                return {kv.key: kv.value for kv in diagnostics[-1].status[0].values} \
                    if diagnostics else {}

            try:
                assert spin_until(lambda: diagnostics, 60), 'the monitor did not start'
                player = subprocess.Popen(_radist('play', str(bag), '--wait-s', '20'), env=env)
                assert spin_until(lambda: player.poll() is not None, 120)
                assert player.returncode == 0
                assert spin_until(lambda: diag().get('frames_received') == str(FRAMES) and
                                  len(estimates) >= len(replayed) - 1, 60), \
                    f'{len(estimates)} of {len(replayed)} estimates; diagnostics {diag()}'
                spin_until(lambda: False, 2.0)  # nothing more should come
                values = diag()
                assert values['frames_lost_upstream'] == '0'
                assert values['dds_samples_lost.image'] == '0'
                assert values['frames_dropped'] == '0'
                assert 'reliable/volatile (auto)' in values['qos.image']
                live = {stamp_ns(e.header): e.kappa1 for e in estimates}
                assert len(live) == len(estimates) >= len(replayed) - 1
                for stamp, kappa1 in live.items():
                    assert kappa1 == pytest.approx(replayed[stamp], rel=TOL['live_vs_replay'])
            finally:
                executor.shutdown()
                node.destroy_node()
                ctx.try_shutdown()
                monitor.send_signal(signal.SIGINT)
                _, err = monitor.communicate(timeout=20)
            assert monitor.returncode == 0 and 'Traceback' not in err
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
