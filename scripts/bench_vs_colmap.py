"""
The monitor beside what users would reach for: pycolmap's self-calibration, same strips.

On 12 seeded simulated strips (25 images 1280x960, 5 to 40 px at the corner, headings 0, 45,
90 deg) it times, in one run:
- ``radist replay BAG`` as a subprocess (start-up, reading, the pipeline, the per-strip and
  flight estimates, the self-calibrating cross-check and the report);
- pycolmap's SIFT extraction, exhaustive matching and incremental mapping of every image of
  the strip with one shared SIMPLE_RADIAL camera (distorted = ideal (1 + k r^2)), focal
  initialised at the true 1100 px and refined, principal point fixed, seeded
  (``scripts/colmap_strip.py``; pycolmap is a benchmark-only requirement).

kappa1 errors are relative to the simulator's truth. COLMAP's (f, k) is turned into the paper's
kappa1 by fitting r_ideal = s r_dist (1 + kappa1 (r_dist / f_true)^2) over the image: the free
scale s takes the refined focal length, which is not distortion. Writes
docs/benchmark_vs_colmap.json and the vs_colmap section of docs/benchmarks.md.

    python scripts/bench_vs_colmap.py [--strips 12]
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_accuracy import update_benchmarks_md  # noqa: E402
from bench_common import machine  # noqa: E402
from colmap_strip import colmap_strip  # noqa: E402

from radist_ros.offline.simulate import Flight, FlightSpec, write_flight_bag  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CORNERS = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0)
HEADINGS = (0.0, 45.0, 90.0)


def kappa1_from_simple_radial(f_px: float, k: float, spec: FlightSpec) -> float:
    """Convert COLMAP's (f, k) to the paper's kappa1 (normalized by the true focal)."""
    u, v = np.meshgrid(np.linspace(0, spec.width - 1, 41), np.linspace(0, spec.height - 1, 41))
    r_dist_px = np.hypot(u - (spec.width - 1) / 2, v - (spec.height - 1) / 2).ravel()
    d = r_dist_px / f_px
    ideal = d.copy()
    for _ in range(50):  # Newton on d = i (1 + k i^2)
        ideal -= (ideal * (1 + k * ideal**2) - d) / (1 + 3 * k * ideal**2)
    r_ideal_px = ideal * f_px
    design = np.column_stack([r_dist_px, r_dist_px**3 / spec.focal_px**2])
    (scale, scaled_kappa1), *_ = np.linalg.lstsq(design, r_ideal_px, rcond=None)
    return float(scaled_kappa1 / scale)


def radist(bag: Path, out: Path) -> tuple[float, float]:
    """kappa1 and wall seconds of ``radist replay``."""
    started = time.perf_counter()
    subprocess.run([sys.executable, '-m', 'radist_ros', 'replay', str(bag), '--out', str(out),
                    '--quiet'], check=True, stdout=subprocess.DEVNULL)
    seconds = time.perf_counter() - started
    return json.loads((out / 'summary.json').read_text())['kappa1'], seconds


def run_strip(index: int, work: Path) -> dict:
    spec = FlightSpec(corner_px=CORNERS[index % len(CORNERS)],
                      heading_deg=HEADINGS[index % len(HEADINGS)], seed=100 + index)
    flight = Flight(spec)
    bag = work / f'strip{index}'
    write_flight_bag(flight, bag)
    photos = work / f'photos{index}'
    photos.mkdir()
    for i, (_, gray) in enumerate(flight.images()):
        cv2.imwrite(str(photos / f'{i:03d}.png'), gray)
    kappa1, seconds = radist(bag, work / f'out{index}')
    colmap = colmap_strip(sorted(photos.iterdir()), spec.width, spec.focal_px, seed=index + 1,
                          camera_model='SIMPLE_RADIAL')
    colmap_kappa1 = kappa1_from_simple_radial(colmap['f_px'], colmap['k1'], spec) \
        if colmap['registered'] else float('nan')
    truth = flight.kappa1
    return {'strip': index, 'seed': spec.seed, 'corner_px': spec.corner_px,
            'heading_deg': spec.heading_deg, 'images': len(flight.image_times_s),
            'truth_kappa1': truth, 'radist_kappa1': kappa1, 'radist_s': seconds,
            'colmap_kappa1': colmap_kappa1, 'colmap_f_px': colmap.get('f_px'),
            'colmap_k': colmap.get('k1'), 'colmap_registered': colmap['registered'],
            'colmap_s': colmap['seconds'],
            'radist_error_rel': abs(kappa1 - truth) / truth,
            'colmap_error_rel': abs(colmap_kappa1 - truth) / truth}


def section(rows: list[dict]) -> str:
    lines = ['## Beside pycolmap (the self-calibration users reach for)', '',
             'Command: `python scripts/bench_vs_colmap.py` (raw numbers in '
             '`docs/benchmark_vs_colmap.json`). Simulated strips of 25 images, 1280x960, f = '
             '1100 px; `radist replay` (subprocess, wall time with start-up and report) against '
             "pycolmap 4 (SIFT, exhaustive matching, incremental mapping of every image, one "
             'SIMPLE_RADIAL camera, focal refined from the true 1100 px, seeded). |kappa1 '
             'error| / kappa1; COLMAP\'s (f, k) as the paper\'s kappa1 with the focal scale '
             'removed.', f'Machine: {machine()}.', '',
             '| strip | corner, px | heading, deg | radist error | radist, s | pycolmap error '
             '| pycolmap registered | pycolmap, s | time ratio | error ratio |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(
            f"| {r['strip']} | {r['corner_px']:.0f} | {r['heading_deg']:.0f} | "
            f"{100 * r['radist_error_rel']:.2f} % | {r['radist_s']:.1f} | "
            f"{100 * r['colmap_error_rel']:.1f} % | {r['colmap_registered']}/{r['images']} | "
            f"{r['colmap_s']:.1f} | {r['colmap_s'] / r['radist_s']:.1f} | "
            f"{r['colmap_error_rel'] / max(r['radist_error_rel'], 1e-6):.0f} |")
    med = {key: float(np.nanmedian([r[key] for r in rows]))
           for key in ('radist_error_rel', 'colmap_error_rel', 'radist_s', 'colmap_s')}
    ratio_t = np.median([r['colmap_s'] / r['radist_s'] for r in rows])
    ratio_e = np.nanmedian([r['colmap_error_rel'] / max(r['radist_error_rel'], 1e-6)
                            for r in rows])
    lines += [f"| **median** | | | {100 * med['radist_error_rel']:.2f} % | "
              f"{med['radist_s']:.1f} | {100 * med['colmap_error_rel']:.1f} % | | "
              f"{med['colmap_s']:.1f} | {ratio_t:.1f} | {ratio_e:.0f} |", '']
    return '\n'.join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--strips', type=int, default=12)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for index in range(args.strips):
            rows.append(run_strip(index, Path(tmp)))
            r = rows[-1]
            print(f"strip {index}: radist {100 * r['radist_error_rel']:.2f} % in "
                  f"{r['radist_s']:.1f} s, pycolmap {100 * r['colmap_error_rel']:.1f} % in "
                  f"{r['colmap_s']:.1f} s ({r['colmap_registered']}/{r['images']})", flush=True)
    (ROOT / 'docs' / 'benchmark_vs_colmap.json').write_text(json.dumps(rows, indent=1) + '\n')
    text = section(rows)
    update_benchmarks_md(text + '\n', 'vs_colmap')
    print(text)


if __name__ == '__main__':
    main()
