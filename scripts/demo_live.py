"""
The live demo: monitor node + bag playback in real ROS 2 processes, estimates printed live.

Starts `radist monitor` (parameters from config/monitor.yaml) and `radist play BAG` as separate
processes on a private ROS domain, prints each ~/estimate as it arrives, then the truth beside
the last one. Needs the environment of build/ros/env.sh (`make demo` provides it).

    python scripts/demo_live.py BAG [--rate 2]
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from domain_coordinator import domain_id

from radist_msgs.msg import DistortionEstimate

ROOT = Path(__file__).resolve().parent.parent
REMAP = ['-r', 'image:=/camera/image_raw', '-r', 'camera_info:=/camera/camera_info',
         '-r', 'pose:=/camera/pose']  # default QoS: the subscriptions follow the publishers


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bag')
    parser.add_argument('--rate', type=float, default=2.0)
    args = parser.parse_args()
    radist = str(Path(sys.executable).parent / 'radist')
    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom))
        monitor = subprocess.Popen([radist, 'monitor', '--ros-args', '--params-file',
                                    str(ROOT / 'config' / 'monitor.yaml'), *REMAP], env=env)
        rclpy.init(domain_id=dom)
        node = rclpy.create_node('demo_echo')
        last = []

        def show(msg):
            last[:] = [msg]
            print(f'estimate: kappa1 = {msg.kappa1:.5f} +- {msg.kappa1_std:.5f}  '
                  f'({msg.frames_in_window} frames in window, corner '
                  f'{msg.corner_distortion_px:.1f} px, detected: {msg.detected})', flush=True)

        node.create_subscription(DistortionEstimate, '/monitor/estimate', show, 100)
        deadline = time.monotonic() + 60.0  # the monitor process starting and discovering
        while time.monotonic() < deadline and not all(
                node.count_subscribers(t) for t in ('/camera/image_raw', '/camera/pose')):
            rclpy.spin_once(node, timeout_sec=0.1)
        player = subprocess.Popen([radist, 'play', args.bag, '--rate', str(args.rate)], env=env)
        try:
            while player.poll() is None:
                rclpy.spin_once(node, timeout_sec=0.1)
            end = time.monotonic() + 3.0  # the last keyframe's estimate
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.1)
        finally:
            monitor.send_signal(subprocess.signal.SIGINT)
            monitor.wait(timeout=10)
            node.destroy_node()
            rclpy.try_shutdown()
    truth_path = Path(args.bag.rstrip('/') + '.truth.json')
    if not last:
        print('demo: no estimate arrived', file=sys.stderr)
        return 1
    if truth_path.exists():
        truth = json.loads(truth_path.read_text())['kappa1']
        print(f'last estimate kappa1 = {last[0].kappa1:.5f} +- {last[0].kappa1_std:.5f}; '
              f'truth {truth:.5f} ({100 * (last[0].kappa1 - truth) / truth:+.2f} %)')
    return 0 if player.returncode == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
