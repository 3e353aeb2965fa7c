"""
Plain `colcon build` at the repository root builds both packages (radist_msgs, radist_ros).

colcon stops crawling at a directory that is a package, so msg_defs/ under the root
package.xml is only found through colcon_defaults.yaml. This builds a copy of the tracked files
with the colcon and ROS 2 Jazzy wheels of this venv, no --base-paths given; the only extra
argument names the interpreter, which a real install finds by itself.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT


def tracked_copy(dest: Path) -> None:
    files = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True)
    if files.returncode != 0:
        pytest.skip('not a git checkout')
    for name in files.stdout.decode().split('\0'):
        if name and (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)


def test_plain_colcon_build_finds_both_packages(tmp_path):
    colcon = Path(sys.prefix) / 'bin' / 'colcon'
    if not colcon.exists():
        pytest.skip('colcon is installed with the ROS wheels (make)')
    tracked_copy(tmp_path)
    prefix = sys.prefix
    env = dict(os.environ, AMENT_PREFIX_PATH=prefix, CMAKE_PREFIX_PATH=prefix,
               PATH=f'{prefix}/bin{os.pathsep}{os.environ.get("PATH", "")}')
    listed = subprocess.run([str(colcon), 'list', '--names-only'], cwd=tmp_path, env=env,
                            capture_output=True, text=True)
    assert sorted(listed.stdout.split()) == ['radist_msgs', 'radist_ros'], listed.stderr
    built = subprocess.run([str(colcon), 'build', '--merge-install', '--cmake-args',
                            f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF'],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    install = tmp_path / 'install'
    assert (install / 'share' / 'radist_msgs' / 'msg' / 'DistortionEstimate.msg').exists()
    assert (install / 'lib' / 'radist_ros' / 'monitor').exists()  # what ros2 run finds
    assert (install / 'share' / 'radist_ros' / 'config' / 'monitor.yaml').exists()
