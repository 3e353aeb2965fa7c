"""
The replay's outputs beyond the summary.

Report.html in a real browser, results bags, several bags in parallel, a two-strip lawnmower with a
banked turn.
"""

import json
import re
import shutil
import subprocess
import sys
from html import escape as html_escape

import numpy as np
import pytest
from conftest import SMALL, TOL, svg_texts
from rosbags.highlevel import AnyReader

from radist_ros.bags import io as bagio
from radist_ros.cli import main
from radist_ros.core.params import make_params
from radist_ros.offline.report import write_report
from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag

pytestmark = pytest.mark.slow  # every test here replays a rendered strip

CHROMIUM_FLAGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic',
                  '--no-first-run', '--disable-background-networking',
                  '--disable-component-update', '--disable-sync']


@pytest.fixture(scope='module')
def replayed(tmp_path_factory):
    """Replay a small strip with a results bag: (bag, output folder)."""
    root = tmp_path_factory.mktemp('report')
    flight = Flight(FlightSpec(corner_px=8.0, seed=21, **SMALL))
    write_flight_bag(flight, root / 'flight')
    assert main(['replay', str(root / 'flight'), '--out', str(root / 'out'), '--quiet',
                 '--write-bag', str(root / 'results')]) == 0
    return root, flight


def _chromium(*args, cwd):
    exe = shutil.which('chromium') or shutil.which('chromium-browser')
    if exe is None:
        pytest.skip('no chromium on PATH (make test installs it as root: apt-get install '
                    'chromium)')
    return subprocess.run([exe, *CHROMIUM_FLAGS, f'--user-data-dir={cwd / "profile"}', *args],
                          capture_output=True, text=True, timeout=120, cwd=cwd)


@pytest.mark.browser
def test_report_renders_in_headless_chromium(replayed, tmp_path):
    root, _ = replayed
    report = root / 'out' / 'report.html'
    html = report.read_text()
    assert 'src="http' not in html and 'href="http' not in html  # self-contained
    dom = _chromium('--virtual-time-budget=10000', '--dump-dom', report.as_uri(), cwd=tmp_path)
    assert dom.returncode == 0, dom.stderr[-2000:]
    status = re.search(r'id="plots-status"[^>]*>([^<]*)<', dom.stdout).group(1)
    assert status.startswith('6 of 6 plots displayed'), status
    for name in ('phi_trend', 'bz_trend', 'kappa1_over_flight', 'radial_profile',
                 'residual_radius', 'keyframe_map'):
        width, height = status.split(f'{name} ')[1].split(',')[0].split('x')
        assert int(width) > 400 and int(height) > 300
        assert len(svg_texts((root / 'out' / f'{name}.svg').read_bytes())) > 10
    shot = tmp_path / 'report.png'
    _chromium('--window-size=1300,2400', f'--screenshot={shot}', report.as_uri(), cwd=tmp_path)
    import cv2

    image = cv2.imread(str(shot), cv2.IMREAD_GRAYSCALE)
    assert image is not None and image.shape == (2400, 1300)
    assert (image < 128).mean() > 0.01  # text and plot lines drawn, not a blank page


def test_results_bag_has_the_replay_estimates(replayed):
    root, _ = replayed
    summary = json.loads((root / 'out' / 'summary.json').read_text())
    store = bagio.results_typestore()
    with AnyReader([root / 'results'], default_typestore=store) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        last = refined = None
        for conn, _, raw in reader.messages():
            if conn.topic == '/radist/estimate':
                last = reader.deserialize(raw, conn.msgtype)
            elif conn.topic == '/radist/refined_estimate':
                refined = reader.deserialize(raw, conn.msgtype)
    assert counts['/radist/relative_orientation'] == summary['pairs']
    assert counts['/radist/estimate'] == summary['pairs']
    assert counts['/radist/detected'] >= 1
    assert last.kappa1 == pytest.approx(summary['kappa1'], rel=TOL['bag_round_trip'])
    assert last.detected == summary['detected']
    assert list(last.test_failed) == summary['last_estimate']['test_failed']
    assert last.altitude_reason == summary['last_estimate']['altitude_reason'] != ''
    # the flight's adjustment, once, as the node publishes it on ~/refined_estimate
    assert counts['/radist/refined_estimate'] == 1
    assert refined.method == summary['refined_estimate']['method']
    assert refined.corner_distortion_px == pytest.approx(
        summary['refined_estimate']['corner_distortion_px'], rel=TOL['bag_round_trip'])


def test_results_bag_reads_with_generated_message_classes(replayed):
    """The .msg files are the one source of truth: colcon's generated classes read the CDR."""
    msgs = pytest.importorskip('radist_msgs.msg', reason='needs the built radist_msgs (make)')
    from rclpy.serialization import deserialize_message

    root, _ = replayed
    summary = json.loads((root / 'out' / 'summary.json').read_text())
    with AnyReader([root / 'results'], default_typestore=bagio.results_typestore()) as reader:
        raws = [raw for conn, _, raw in reader.messages() if conn.topic == '/radist/estimate']
    msg = deserialize_message(bytes(raws[-1]), msgs.DistortionEstimate)
    assert msg.kappa1 == pytest.approx(summary['kappa1'], rel=TOL['bag_round_trip'])
    assert msg.method == summary['method']


def test_several_bags_in_parallel_one_bad(tmp_path, replayed, capsys):
    root, _ = replayed
    good = tmp_path / 'good'
    shutil.copytree(root / 'flight', good)
    garbage = tmp_path / 'garbage.bag'
    garbage.write_bytes(b'not a bag at all' * 100)
    out = tmp_path / 'out'
    code = main(['replay', str(root / 'flight'), str(garbage), str(good), '--jobs', '2',
                 '--out', str(out), '--write-bag', 'results'])
    assert code == 1
    index = json.loads((out / 'index.json').read_text())['bags']
    assert [e['ok'] for e in index] == [True, False, True]
    assert 'cannot open bag' in index[1]['error']
    assert index[0]['kappa1'] == index[2]['kappa1']  # same bag, same answer in any worker
    for name in ('flight', 'good'):
        assert (out / name / 'summary.json').exists() and (out / name / 'report.html').exists()
        assert (out / name / 'results').is_dir()
    printed = capsys.readouterr().out
    assert 'FAILED' in printed and '2 of 3 bags replayed' in printed


def _replay_stderr(bag, out, *extra, tty=False):
    """Return the stderr of a real ``radist replay``; on a pseudo-terminal when ``tty``."""
    import os
    import pty

    args = [sys.executable, '-m', 'radist_ros', 'replay', str(bag), '--out', str(out),
            *extra]
    if not tty:
        run = subprocess.run(args, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        return run.stderr
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    # a pseudo-terminal starts 0 columns wide, where tqdm draws nothing: give it 24 x 100
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack('HHHH', 24, 100, 0, 0))
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO once the child has closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(master)
    assert proc.wait() == 0
    return b''.join(chunks).decode(errors='replace')


def test_progress_bar_on_a_terminal_only(replayed, tmp_path):
    root, flight = replayed
    bar = _replay_stderr(root / 'flight', tmp_path / 'a', tty=True)
    # the bar is drawn (its frames / strips postfix shows from the first refresh, 0.5 s in,
    # which a run this short may not reach) and cleared at the end
    messages = len(list(flight.poses())) + 2 * len(flight.image_times_s)  # + camera_info
    assert 'flight:' in bar and f'/{messages}' in bar and 'msg/s' in bar
    assert _replay_stderr(root / 'flight', tmp_path / 'b', '--quiet', tty=True) == ''
    assert _replay_stderr(root / 'flight', tmp_path / 'c') == ''  # stderr not a terminal


def test_failing_report_keeps_the_summary(replayed, tmp_path, monkeypatch):
    from radist_ros.core.params import make_params
    from radist_ros.offline import replay

    def broken(*args):
        raise RuntimeError('no fonts')

    monkeypatch.setattr(replay, 'write_report', broken)
    root, flight = replayed
    out = tmp_path / 'out'
    with pytest.raises(bagio.BagError, match='writing the outputs failed: RuntimeError'):
        replay.replay_bag(root / 'flight', make_params(), out)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['partial'] is True
    assert summary['kappa1'] == pytest.approx(flight.kappa1, rel=TOL['strip_rel'])
    assert (out / 'estimates.csv').exists() and not (out / 'report.html').exists()


def test_a_plot_worker_that_dies_costs_the_report_not_the_summary(replayed, tmp_path):
    import os

    from radist_ros.offline import replay
    from radist_ros.offline.plots import plot_workers

    root, flight = replayed
    out = tmp_path / 'out'
    with plot_workers(1) as workers:
        workers.submit(os._exit, 1)  # the worker dies, as one the OOM killer takes would
        with pytest.raises(bagio.BagError, match='writing the outputs failed: BrokenProcessPool'):
            replay.replay_bag(root / 'flight', make_params(), out, plot_workers=workers)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['partial'] is True and 'BrokenProcessPool' in summary['error']
    assert summary['kappa1'] == pytest.approx(flight.kappa1, rel=TOL['strip_rel'])
    assert summary['refined_estimate'] is not None  # the adjustment ran all the same
    assert (out / 'estimates.csv').exists() and not (out / 'report.html').exists()


def test_plots_drawn_by_a_worker_beside_the_adjustment_change_no_number(replayed, tmp_path):
    from radist_ros.offline import replay
    from radist_ros.offline.plots import PLOTS, plot_workers

    root, _ = replayed
    with plot_workers(1) as workers:
        beside = replay.replay_bag(root / 'flight', make_params(), tmp_path / 'beside',
                                   plot_workers=workers)
    here = replay.replay_bag(root / 'flight', make_params(), tmp_path / 'here')
    for key in ('last_estimate', 'flight_estimate', 'strip_estimates', 'frames_used'):
        assert beside[key] == here[key]
    # the adjustment ran on one BLAS thread beside the drawing: its sums in another order
    refined_beside, refined_here = beside['refined_estimate'], here['refined_estimate']
    assert refined_beside['corner_distortion_px'] == pytest.approx(
        refined_here['corner_distortion_px'], rel=1e-6)
    for name in PLOTS:  # the plots need only the trends: the same bytes
        assert (tmp_path / 'beside' / f'{name}.svg').read_bytes() == \
            (tmp_path / 'here' / f'{name}.svg').read_bytes()
    assert (tmp_path / 'beside' / 'report.html').exists()


def test_interrupted_write_leaves_the_old_file(tmp_path, monkeypatch):
    from radist_ros.offline import replay

    path = tmp_path / 'summary.json'
    replay.write_atomic(path, '{"old": 1}')

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(replay.os, 'replace', interrupted)
    with pytest.raises(KeyboardInterrupt):
        replay.write_atomic(path, '{"new": 2}')
    assert path.read_text() == '{"old": 1}'
    assert [p.name for p in tmp_path.iterdir()] == ['summary.json']  # no temp file left


def test_lawnmower_turn_rejected_strips_combined(tmp_path, monkeypatch):
    from radist_ros.offline import replay

    drawn = []  # what the report is given to draw
    monkeypatch.setattr(replay, 'write_report',
                        lambda data, *args: drawn.append(data) or write_report(data, *args))
    flight = Flight(FlightSpec(corner_px=15.0, seed=31, strips=2, frames=16, turn_bank_deg=35.0))
    bag = tmp_path / 'lawnmower'
    write_flight_bag(flight, bag)
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out'), '--quiet']) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    from radist_ros.core.conventions import tilt_from_nadir_rad

    gate_deg = make_params().max_tilt_deg + 1.0  # the gate, and the wander and error on top
    banked = [i for i in flight.turn_frames()
              if np.degrees(tilt_from_nadir_rad(flight.true_rotation(
                  flight.image_times_s[i], np.zeros(3)))) > gate_deg]
    assert len(banked) >= 4
    assert summary['frames_rejected'].get('tilt', 0) >= len(banked)
    assert summary['strips'] == 2
    strips = summary['strip_estimates']
    assert [s['strip'] for s in strips] == [1, 2]
    for strip in strips:
        assert strip['kappa1'] == pytest.approx(flight.kappa1, rel=TOL['lawnmower_strip_rel'])
    combined = summary['flight_estimate']
    assert combined['pairs_in_window'] == sum(s['pairs'] for s in strips) == summary['pairs']
    assert combined['kappa1'] == pytest.approx(flight.kappa1, rel=TOL['strip_rel'])
    # pooled, the b_z trend's own error lies between the two strips' combined (GLS) and the
    # larger strip's: it is scaled by the scatter, which a disagreement between the strips
    # (each within 0.3 % of the truth, but several of their tiny b_z sigmas apart with KLT
    # tracks) raises. kappa1_std also holds the stated model error, the same for every window
    bz_std = np.array([s['kappa1_bz_std'] for s in strips])
    assert np.sum(bz_std**-2)**-0.5 <= combined['kappa1_bz_std'] <= bz_std.max()
    assert combined['kappa1_std'] <= max(s['kappa1_std'] for s in strips)
    # the report's map marks the banked turn frames with their reason, where they were taken
    (data,) = drawn
    assert len(data.frames_status) == len(flight.image_times_s)  # one per image, in order
    assert all(data.frames_status[i] == 'tilt' for i in banked)
    east = np.asarray(data.frames_east_m)
    true_east = flight.position(flight.image_times_s)[:, 0]
    assert east[banked] == pytest.approx(true_east[banked], abs=TOL['map_m'])
    assert (tmp_path / 'out' / 'keyframe_map.svg').exists()


def test_the_report_opens_with_the_verdict(replayed):
    """
    Open the report with the verdict, the truth beside it.

    Detected or not, kappa1 and the corner with their sigmas, why, and the truth, before
    the tables and plots.
    """
    root, flight = replayed
    html = (root / 'out' / 'report.html').read_text()
    summary = json.loads((root / 'out' / 'summary.json').read_text())
    verdict = html.split('<h2>Verdict</h2>')[1].split('<h2>Numbers</h2>')[0]
    assert html.index('<h2>Verdict</h2>') < html.index('<h2>Plots</h2>')
    assert ('Radial distortion detected' in verdict) is summary['detected']
    assert f'{summary["kappa1"]:.5g}' in verdict and 'corner' in verdict
    assert 'p = ' in verdict and 'trend R²' in verdict and 'Truth (simulation)' in verdict
    # µm at the sensor where the pixel pitch is known (imported photos), not for this video
    from radist_ros.offline.report import _verdict
    last = summary['last_estimate']
    assert summary['pixel_size_um'] is None and 'µm' not in verdict
    corner_um = last['corner_distortion_px'] * 2.5
    std_um = last['corner_distortion_std_px'] * 2.5
    assert (f'{corner_um:.1f} ± {std_um:.1f} µm at the sensor (pixel 2.50 µm)'
            in _verdict({**summary, 'pixel_size_um': 2.5}))
    # figures say what they show, not only their file names; the plot check is not displayed
    from radist_ros.offline.report import CAPTIONS

    assert all(html_escape(text) in html for text in CAPTIONS.values())
    assert '<p id="plots-status" hidden>' in html
