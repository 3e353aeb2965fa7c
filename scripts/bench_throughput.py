"""
Benchmark the replay throughput, the engines and the start-up.

Frames per second of ``radist replay`` on a 300-frame simulated bag, with one job and with two jobs
(two bags in parallel processes), on the local pool and on a local Dask cluster of two workers
(``--engine dask``: the engine's overhead on one machine, also over eight 25-frame bags); and what
a short bag costs: a 10-frame strip end to end, and the start-up (importing the replay module).

The bag is a 10-strip lawnmower (25 images per strip, 301 images in all with the turns),
1280x960 mono8 at 85 % forward overlap, in mcap. Each run is the real command line in a
subprocess (``python -m radist_ros replay ... --quiet``), timed from start to exit, so it
includes reading, decoding, the pipeline, the per-strip and flight estimates and the report.
The runs keep Python's default bytecode cache (``__pycache__``), as a user's ``radist`` does:
without ``PYTHONDONTWRITEBYTECODE``, which this machine's shells set (it made every run compile
radist_ros again: 0.1-0.15 s of a short replay).

    python scripts/bench_throughput.py

Writes the throughput section of docs/benchmarks.md.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402

from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag  # noqa: E402

SPEC = FlightSpec(corner_px=15.0, seed=3, strips=10, frames=25)
SHORT = FlightSpec(corner_px=15.0, seed=3, frames=10)
STRIP = FlightSpec(corner_px=15.0, frames=25)  # the fleet rows: one strip per bag
FLEET_BAGS = 8
REPEATS = 3  # the short runs: the fastest of three (start-up is mostly disk cache)
ENV = {k: v for k, v in os.environ.items() if k != 'PYTHONDONTWRITEBYTECODE'}


def replay(bags: list[Path], out: Path, jobs: int, engine: str = 'local') -> float:
    """Wall time (s) of one ``radist replay`` over ``bags``."""
    started = time.perf_counter()
    subprocess.run([sys.executable, '-m', 'radist_ros', 'replay', *map(str, bags),
                    '--jobs', str(jobs), '--engine', engine, '--out', str(out), '--quiet'],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    return time.perf_counter() - started


def start_up() -> float:
    """Wall time (s) of a Python that imports the replay module and exits."""
    started = time.perf_counter()
    subprocess.run([sys.executable, '-c', 'import radist_ros.offline.replay'], check=True, env=ENV)
    return time.perf_counter() - started


def main():
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        short = root / 'short'
        write_flight_bag(Flight(SHORT), short)
        short_s = min(replay([short], root / 'short_out', 1) for _ in range(REPEATS))
        import_s = min(start_up() for _ in range(REPEATS))
        flight = Flight(SPEC)
        frames = len(flight.image_times_s)
        bag = root / 'survey'
        write_flight_bag(flight, bag)
        shutil.copytree(bag, root / 'survey_copy')
        size_mb = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
        strips = []
        for seed in range(FLEET_BAGS):
            strips.append(write_flight_bag(Flight(replace(STRIP, seed=seed)), root / f's{seed}'))
        pair = [bag, root / 'survey_copy']
        runs = [('1 bag, --jobs 1', [bag], 1, 'local', frames),
                ('2 bags, --jobs 1', pair, 1, 'local', frames),
                ('2 bags, --jobs 2', pair, 2, 'local', frames),
                ('2 bags, --jobs 2 --engine dask', pair, 2, 'dask', frames),
                (f'{FLEET_BAGS} strips, --jobs 2', strips, 2, 'local', STRIP.frames),
                (f'{FLEET_BAGS} strips, --jobs 2 --engine dask', strips, 2, 'dask',
                 STRIP.frames)]
        rows = ['| run | frames | wall time, s | frames / s |', '|---|---|---|---|',
                f'| start-up: `import radist_ros.offline.replay` | | {import_s:.2f} | |',
                f'| a 10-frame strip, --jobs 1 | 10 | {short_s:.2f} | {10 / short_s:.1f} |']
        seconds = {}
        for i, (label, bags, jobs, engine, per_bag) in enumerate(runs):
            seconds[label] = replay(bags, root / f'out{i}', jobs, engine)
            total = per_bag * len(bags)
            rows.append(f'| {label} | {total} | {seconds[label]:.1f} | '
                        f'{total / seconds[label]:.1f} |')
            print(rows[-1], flush=True)
    overheads = [100 * (seconds[f'{label} --engine dask'] / seconds[label] - 1)
                 for label in ('2 bags, --jobs 2', f'{FLEET_BAGS} strips, --jobs 2')]
    section = '\n'.join([
        '## Replay throughput', '',
        'Command: `python scripts/bench_throughput.py`. A simulated 10-strip lawnmower, '
        f'{frames} images 1280x960 mono8 ({size_mb:.0f} MB mcap), 85 % forward overlap (the '
        'monitor keeps about every other image); `radist replay` as a subprocess, wall time '
        'including start-up, the per-strip and whole-flight estimates and the report. OpenCV '
        'threads left at their default, Python\'s bytecode cache kept (as for a user; this '
        'machine\'s shells set PYTHONDONTWRITEBYTECODE=1). The short runs are the fastest of '
        'three. '
        f'The strips: {FLEET_BAGS} bags of one {STRIP.frames}-image strip each. The Dask engine '
        'starts a local cluster of --jobs single-threaded worker processes; its wall time '
        f'against the local pool: {overheads[0]:+.0f} % (2 bags), {overheads[1]:+.0f} % '
        f'({FLEET_BAGS} strips).',
        f'Machine: {machine()}.', '', *rows, ''])
    update_benchmarks_md(section + '\n', 'throughput')
    print(section)


if __name__ == '__main__':
    main()
