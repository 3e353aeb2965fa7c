"""
ament's flake8 check, run as ament_python packages (camera_calibration) run it under colcon test.

Its configuration (99 columns, its ignore list), on the package, its tests, the scripts and the
launch file.
"""

import pytest
from conftest import ROOT

ament_flake8 = pytest.importorskip(
    'ament_flake8.main', reason='ros-jazzy-ament-flake8 not installed (requirements-ros.txt)')

CHECKED = ('radist_ros', 'test', 'scripts', 'launch', 'setup.py')


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = ament_flake8.main_with_errors(argv=[str(ROOT / p) for p in CHECKED])
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)
