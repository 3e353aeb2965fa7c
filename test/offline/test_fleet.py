"""
Fleet scale: many bags on the local pool or a Dask cluster, resume, the fleet summary.

Six simulated flights of two cameras over three days (camera A's lens drifts 3 px a day,
camera B's holds still) are replayed on the local process pool and on a local Dask cluster
of two worker processes, one of which is killed mid-run: every bag's result must be the
same. A job that kills its own worker is retried once and then reported, on both engines.
"""

import json
import os
import signal
import time
from datetime import UTC, datetime
from pathlib import Path

import dask
import pytest
from conftest import TOL, svg_texts
from dask.distributed import Client, LocalCluster

from radist_ros.cli import main
from radist_ros.core.params import make_params
from radist_ros.offline.engines import CLUSTER_CONFIG, DIED_TWICE, run_jobs
from radist_ros.offline.fleet import camera_group, drift, fleet_rows
from radist_ros.offline.replay import replay_many
from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag

pytestmark = pytest.mark.slow

# (camera, day of May 2026, corner distortion px) of each flight
FLIGHTS = [('camA', 1, 10.0), ('camA', 2, 13.0), ('camA', 3, 16.0),
           ('camB', 1, -12.0), ('camB', 2, -12.0), ('camB', 3, -12.0)]
COMPARED = ('ok', 'error', 'kappa1', 'kappa1_std', 'detected', 'corner_distortion_px',
            'corner_distortion_std_px', 'frames', 'camera_frame', 'start_utc')


@pytest.fixture(scope='module')
def fleet(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp('fleet')
    bags = []
    for seed, (camera, day, corner_px) in enumerate(FLIGHTS):
        start = datetime(2026, 5, day, 9, 0, tzinfo=UTC)
        spec = FlightSpec(corner_px=corner_px, frames=10, seed=seed, camera_frame=camera,
                          start_ns=int(start.timestamp()) * 10**9)
        bags.append(write_flight_bag(Flight(spec), root / camera / f'may{day}'))
    return bags


@pytest.fixture(scope='module')
def local_entries(fleet, tmp_path_factory) -> list[dict]:
    return replay_many(fleet, make_params(), tmp_path_factory.mktemp('local'), jobs=2)


def _by_bag(entries):
    return {e['bag']: {k: e.get(k) for k in COMPARED} for e in entries}


def test_a_dask_cluster_with_a_worker_killed_mid_run_gives_the_local_pools_results(
        fleet, local_entries, tmp_path):
    assert all(e['ok'] for e in local_entries)
    killed = []
    with dask.config.set(CLUSTER_CONFIG), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster, Client(cluster) as client:
        def kill_a_busy_worker(entry):
            if killed:
                return
            deadline = time.monotonic() + 10.0  # the next task reaches a worker within ms
            while not (busy := [w for w, keys in client.processing().items() if keys]):
                assert time.monotonic() < deadline, 'no worker took the next bag'
                time.sleep(0.01)
            pids = client.run(os.getpid)
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(pids[busy[0]])

        entries = replay_many(fleet, make_params(), tmp_path, jobs=2, engine='dask',
                              address=cluster.scheduler_address, on_done=kill_a_busy_worker)
        assert killed and killed[0] not in client.run(os.getpid).values()  # a new worker
    assert _by_bag(entries) == _by_bag(local_entries)
    index = json.loads((tmp_path / 'index.json').read_text())['bags']
    assert _by_bag(index) == _by_bag(local_entries)


def _attempt(job):
    """Append to the job's log, then return, or kill the process (the engine tests' job)."""
    name, log = job
    with open(log, 'a') as f:
        f.write(f'{os.getpid()}\n')
    if name == 'crash':
        os._exit(3)
    return {'job': name}


@pytest.mark.parametrize('engine', ['local', 'dask'])
def test_a_job_that_kills_its_worker_is_retried_once_then_reported(tmp_path, engine):
    jobs = [(name, str(tmp_path / f'{name}.log')) for name in ('a', 'crash', 'b', 'c')]
    with dask.config.set(CLUSTER_CONFIG):
        results = dict(run_jobs(_attempt, jobs, lambda job, why: {'died': why}, engine, 2))
    assert results == {0: {'job': 'a'}, 1: {'died': DIED_TWICE}, 2: {'job': 'b'},
                       3: {'job': 'c'}}
    attempts = (tmp_path / 'crash.log').read_text().split()
    assert len(attempts) == 2 and attempts[0] != attempts[1]  # two processes, two tries


def test_a_resumed_run_skips_the_bags_it_has_and_replays_what_changed(fleet, tmp_path):
    bags, params = fleet[:2], make_params()
    first = replay_many(bags, params, tmp_path, jobs=2)
    summaries = [Path(e['out']) / 'summary.json' for e in first]
    stamps = [p.stat().st_mtime_ns for p in summaries]
    again = replay_many(bags, params, tmp_path, jobs=2)
    assert all(e['resumed'] for e in again)
    assert [p.stat().st_mtime_ns for p in summaries] == stamps
    assert _by_bag(again) == _by_bag(first)
    changed = replay_many(bags, make_params({'target_overlap': 0.6}), tmp_path, jobs=2)
    assert not any(e.get('resumed') for e in changed)
    forced = replay_many(bags, make_params({'target_overlap': 0.6}), tmp_path, force=True)
    assert not any(e.get('resumed') for e in forced)
    assert _by_bag(forced) == _by_bag(changed)


def test_the_fleet_summary_shows_the_drifting_lens(local_entries, tmp_path):
    drifts = drift(fleet_rows(local_entries, camera_group('frame_id')))
    a, b = drifts['camA'], drifts['camB']
    assert a['flights'] == b['flights'] == 3 and a['span_days'] == pytest.approx(2.0)
    assert abs(a['drift_px_per_day'] - 3.0) < TOL['sigma_cover'] * a['drift_std_px_per_day']
    assert abs(b['drift_px_per_day']) < TOL['sigma_cover'] * b['drift_std_px_per_day']
    assert a['drift_std_px_per_day'] < 0.5  # three flights of about 0.3 px each
    out = Path(local_entries[0]['out']).parent
    rows = (out / 'fleet.csv').read_text().splitlines()
    assert rows[0].startswith('camera,start_utc,bag,ok') and len(rows) == 1 + len(FLIGHTS)
    assert [r.split(',')[0] for r in rows[1:]] == ['camA'] * 3 + ['camB'] * 3
    page = (out / 'index.html').read_text()
    assert page.count('/report.html">report</a>') == len(FLIGHTS)
    assert 'Distortion per camera across flights' in svg_texts((out / 'fleet.svg').read_bytes())
    by_folder = fleet_rows(local_entries, camera_group('folder'))
    assert {r['camera'] for r in by_folder} == {'camA', 'camB'}  # the bags lie per camera
    by_day = fleet_rows(local_entries, camera_group(r'regex:may(\d)'))
    assert {r['camera'] for r in by_day} == {'1', '2', '3'}


def test_a_bag_given_as_a_url_is_read_by_its_worker(fleet, local_entries, tmp_path):
    url = fleet[0].resolve().as_uri()  # file://..., read through fsspec like s3://
    [entry] = replay_many([url], make_params(), tmp_path, engine='dask')
    assert entry['bag'] == url and entry['ok']
    local = next(e for e in local_entries if e['bag'] == str(fleet[0].resolve()))
    assert {k: entry[k] for k in COMPARED} == {k: local[k] for k in COMPARED}


def test_engine_mistakes_are_one_line_errors(fleet, tmp_path, capsys):
    bags = [str(b) for b in fleet[:2]]
    assert main(['replay', *bags, '--address', 'tcp://127.0.0.1:9', '--out',
                 str(tmp_path)]) == 1
    assert main(['replay', *bags, '--camera-key', 'serial', '--out', str(tmp_path)]) == 1
    assert main(['replay', *bags, '--engine', 'dask', '--address', 'tcp://127.0.0.1:9',
                 '--out', str(tmp_path)]) == 1
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 3 and all(e.startswith('radist: error: ') for e in errors)
    assert 'add --engine dask' in errors[0] and 'frame_id, folder' in errors[1]
    assert 'no Dask scheduler at tcp://127.0.0.1:9' in errors[2]
