"""
Build msg_defs/ (radist_msgs) with colcon from the ros-jazzy-* PyPI wheels in this venv.

The wheels' exported CMake files name the interpreter of the machine that built them
(/opt/python/cp311-cp311/...); they are rewritten to this interpreter's include directory and
numpy's before configuring (docs/facts.md). Writes BUILD/env.sh, which puts the built interfaces on
PYTHONPATH, LD_LIBRARY_PATH and AMENT_PREFIX_PATH. On a real ROS 2 install use plain
`colcon build` instead.

    .venv/bin/python scripts/build_interfaces.py [--out build/ros]
"""

import argparse
import os
import re
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy

ROOT = Path(__file__).resolve().parent.parent
FOREIGN = re.compile(r'/opt/python/cp3\d+-cp3\d+'
                     r'(/lib/python3\.\d+/site-packages/numpy/_core/include'
                     r'|/include/python3\.\d+)')


def fix_cmake_paths(prefix: Path) -> int:
    """Point the wheels' exported include paths at this interpreter; return files changed."""
    local = {'include': sysconfig.get_paths()['include'], 'numpy': numpy.get_include()}
    changed = 0
    for path in (prefix / 'share').glob('*/cmake/*.cmake'):
        text = path.read_text()
        new = FOREIGN.sub(lambda m: local['numpy'] if 'numpy' in m.group(1) else local['include'],
                          text)
        if new != text:
            path.write_text(new)
            changed += 1
    return changed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default=str(ROOT / 'build' / 'ros'), help='install prefix')
    args = parser.parse_args()
    prefix = Path(sys.prefix)
    out = Path(args.out).resolve()
    fix_cmake_paths(prefix)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), CMAKE_PREFIX_PATH=str(prefix),
               PATH=f'{prefix / "bin"}{os.pathsep}{os.environ.get("PATH", "")}')
    cmd = [str(prefix / 'bin' / 'colcon'), '--log-base', str(out.parent / 'ros-log'), 'build',
           '--merge-install', '--base-paths', str(ROOT / 'msg_defs'),
           '--build-base', str(out.parent / 'ros-build'), '--install-base', str(out),
           '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF']
    result = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        sys.stderr.write(result.stdout[-4000:] + result.stderr[-4000:])
        print('build_interfaces: colcon build of msg_defs failed', file=sys.stderr)
        return 1
    site = out / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}' / \
        'site-packages'
    (out / 'env.sh').write_text(
        '# Source to use the radist_msgs interfaces built from the PyPI wheels.\n'
        f'export PYTHONPATH="{site}${{PYTHONPATH:+:$PYTHONPATH}}"\n'
        f'export LD_LIBRARY_PATH="{out / "lib"}${{LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}}"\n'
        f'export AMENT_PREFIX_PATH="{out}:{prefix}"\n')
    print(f'built radist_msgs into {out} (source {out / "env.sh"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
