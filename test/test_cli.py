"""The radist command line: help, argument errors and user errors as one line, exit codes."""

import argparse
import subprocess
import sys

import pytest

from radist_ros.cli import build_parser, main
from radist_ros.core.conventions import CONVENTIONS

COMMANDS = ('simulate', 'replay', 'inspect', 'from-orientation', 'import-images', 'monitor',
            'play')


def test_every_command_is_there_and_the_help_names_the_conventions(capsys):
    with pytest.raises(SystemExit) as done:
        main(['--help'])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert all(c in out for c in COMMANDS) and CONVENTIONS['kappa1'] in ' '.join(out.split())
    for command in ('simulate', 'replay', 'monitor'):
        with pytest.raises(SystemExit):
            main([command, '--help'])
        assert 'positive = barrel' in ' '.join(capsys.readouterr().out.split())


def test_arguments_after_ros_args_are_left_to_ros():
    args = build_parser().parse_args(['play', 'BAG', '--rate', '2'])
    assert args.rate == 2.0 and args.bag == 'BAG'


def test_user_errors_are_one_line_and_exit_1(tmp_path, capsys):
    assert main(['simulate', '--out', str(tmp_path / 'b'), '--kappa1', '0.01',
                 '--corner-px', '5']) == 1
    err = capsys.readouterr().err
    assert err == 'radist: error: give --kappa1 or --corner-px, not both\n'
    (tmp_path / 'exists').mkdir()
    assert main(['simulate', '--out', str(tmp_path / 'exists')]) == 1
    assert 'exists already' in capsys.readouterr().err
    assert main(['import-images', str(tmp_path), '--out', str(tmp_path / 'exists')]) == 1


def test_bad_arguments_exit_2_with_the_usage():
    proc = subprocess.run([sys.executable, '-m', 'radist_ros', 'from-orientation', 'x.csv',
                           '--focal', '-1', '--baseline', '1'], capture_output=True, text=True)
    assert proc.returncode == 2 and 'must be a positive number' in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_a_lens_change_needs_both_options(tmp_path, capsys):
    assert main(['simulate', '--out', str(tmp_path / 'b'), '--change-at-frame', '5']) == 1
    assert 'needs both --change-at-frame and --corner-px-after' in capsys.readouterr().err
    assert main(['simulate', '--out', str(tmp_path / 'b'), '--frames', '10',
                 '--change-at-frame', '10', '--corner-px-after', '5']) == 1
    assert 'past the last frame (9)' in capsys.readouterr().err
    assert not (tmp_path / 'b').exists()


def _ranged_options(parser):
    """(command, option, type) of every option with a stated range, found in the parser."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for command, child in sub.choices.items():
        for action in child._actions:
            if hasattr(action.type, 'range_text'):
                yield command, action.option_strings[0], action.type


BASE = {'simulate': ['--out', '{tmp}/bag'], 'replay': ['{tmp}/missing_bag', '--out', '{tmp}/o'],
        'import-images': ['{tmp}', '--out', '{tmp}/bag'], 'play': ['{tmp}/missing_bag'],
        'from-orientation': ['{tmp}/t.csv', '--focal', '1', '--baseline', '1']}


def test_every_numeric_option_refuses_bad_values_in_one_line(tmp_path, capsys):
    """
    Fuzz every numeric option of every command with bad values.

    Out of range, NaN, infinite, negative and huge values of every ranged option of every command:
    exit 2, one line on stderr naming the option and its range, no output.
    """
    options = list(_ranged_options(build_parser()))
    assert {c for c, _, _ in options} >= {'simulate', 'replay', 'import-images', 'play'}
    for command, option, kind in options:
        base = [a.format(tmp=tmp_path) for a in BASE[command]]
        for value in ('nan', 'inf', '-1e9', '1e12', 'x'):
            with pytest.raises(SystemExit) as done:
                main([command, *base, f'{option}={value}'])
            lines = capsys.readouterr().err.strip().splitlines()
            assert done.value.code == 2 and len(lines) == 1, (command, option, value, lines)
            assert option in lines[0] and kind.range_text in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written anywhere


def test_the_monitor_without_the_ros_environment_is_one_line():
    """
    `radist monitor` before `. build/ros/env.sh`: what is missing and how to get it.

    The first module missing is rclpy before the ROS wheels are installed (a fresh clone's
    ``make check``), else the interfaces that ``build/ros/env.sh`` puts on the path.
    """
    import os

    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    proc = subprocess.run([sys.executable, '-m', 'radist_ros', 'monitor'], env=env,
                          capture_output=True, text=True, timeout=60)
    has_rclpy = subprocess.run([sys.executable, '-c', 'import rclpy'], env=env,
                               capture_output=True).returncode == 0
    missing = 'radist_msgs' if has_rclpy else 'rclpy'
    assert proc.returncode == 1 and 'Traceback' not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f'radist: error: {missing} is not importable: source build/ros/env.sh after '
        '`make build/ros/.built` (or install/setup.bash of a ROS 2 workspace)']
