"""
The launch file, launch/monitor.launch.py.

Installed by setup.py, its arguments, and (where launch_ros is importable: a real Jazzy install,
not the PyPI wheels this repository tests with) its node.
"""

import ast
import importlib.util

import pytest
from conftest import ROOT

LAUNCH = ROOT / 'launch' / 'monitor.launch.py'


def test_the_launch_file_is_installed_and_declares_its_arguments():
    tree = ast.parse(LAUNCH.read_text())
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in names
    source = LAUNCH.read_text()
    for argument in ('params_file', 'namespace', 'node_name', "'image'", "'pose'",
                     "'camera_info'"):
        assert argument in source
    assert "glob('launch/*.launch.py')" in (ROOT / 'setup.py').read_text()


@pytest.mark.skipif(importlib.util.find_spec('launch_ros') is None,
                    reason='launch_ros is not importable here (no PyPI wheel of it for Jazzy); '
                           'a ROS 2 install runs this test')
def test_the_launch_description_names_the_monitor_with_its_remaps():
    spec = importlib.util.spec_from_file_location('monitor_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    declared = {a.name for a in description.entities if hasattr(a, 'default_value')}
    assert {'params_file', 'namespace', 'image', 'pose', 'camera_info'} <= declared
