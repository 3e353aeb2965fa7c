"""
The fleet summary of a multi-bag replay: each camera's distortion over time, across flights.

A lens that drifts (a loosening mount, a lens knocked a little more on every landing) moves
less within one flight than the monitor can tell, but shows as a trend over many. Every bag
of a replay is one flight; the bags are grouped by camera (:func:`camera_group`) and put in
the order of their first message's time. Per camera, a straight line through the corner
distortion (px, ``kappa1 r^3 f`` at the farthest corner, + barrel) against time, weighted
by each flight's stated standard deviation, gives the drift in px per day with its standard
deviation (scaled by the Birge ratio sqrt(chi2 / dof) when the flights scatter more than
their sigmas say; at least three successful flights).

Outputs in the replay's folder: ``fleet.csv`` (a row per bag), ``fleet.svg`` (corner
distortion per camera against time) and ``index.html`` (the bags, the drift per camera, the
plot, links to each bag's report).
"""

import csv
import html
import io
import re
from collections.abc import Callable
from concurrent.futures import Executor
from datetime import datetime
from pathlib import Path

import numpy as np

from ..core.conventions import CONVENTIONS
from .plots import svg_bytes

FLEET_COLUMNS = ('camera', 'start_utc', 'bag', 'ok', 'detected', 'corner_distortion_px',
                 'corner_distortion_std_px', 'kappa1', 'kappa1_std', 'error')
CAMERA_KEYS = "frame_id, folder or regex:PATTERN"
NO_FRAME_ID = '(no CameraInfo frame id)'


def camera_group(key: str) -> Callable[[dict], str]:
    """
    ``entry -> camera name`` for ``--camera-key``.

    ``frame_id`` (CameraInfo's ``header.frame_id``), ``folder`` (the folder the bag lies in, for
    archives kept per aircraft) or ``regex:PATTERN`` (its first group, or the whole match, in the
    bag's path).

    Raises ValueError for any other key or a pattern that does not compile.
    """
    if key == 'frame_id':
        return lambda entry: entry.get('camera_frame') or NO_FRAME_ID
    if key == 'folder':
        return lambda entry: Path(entry['bag'].rstrip('/')).parent.name or '.'
    if key.startswith('regex:'):
        try:
            pattern = re.compile(key.removeprefix('regex:'))
        except re.error as err:
            raise ValueError(f'camera key {key!r}: {err}') from None

        def by_pattern(entry):
            match = pattern.search(entry['bag'])
            return (match.group(1) if pattern.groups else match.group(0)) if match else \
                '(no match)'
        return by_pattern
    raise ValueError(f'camera key {key!r}: use {CAMERA_KEYS}')


def fleet_rows(entries: list[dict], group: Callable[[dict], str]) -> list[dict]:
    """Make a row per bag (:data:`FLEET_COLUMNS`), by camera and then by time."""
    rows = [{'camera': group(e), 'start_utc': e.get('start_utc', ''), 'bag': e['bag'],
             'ok': bool(e.get('ok')), 'detected': bool(e.get('detected')),
             'corner_distortion_px': e.get('corner_distortion_px', float('nan')),
             'corner_distortion_std_px': e.get('corner_distortion_std_px', float('nan')),
             'kappa1': e.get('kappa1', float('nan')), 'kappa1_std': e.get('kappa1_std',
                                                                          float('nan')),
             'error': e.get('error', ''), 'out': e['out']} for e in entries if e]
    return sorted(rows, key=lambda r: (r['camera'], r['start_utc'], r['bag']))


def _days(start_utc: str) -> float:
    return datetime.fromisoformat(start_utc).timestamp() / 86400.0


def _usable(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r['ok'] and r['start_utc']
            and np.isfinite(r['corner_distortion_px'])
            and np.isfinite(r['corner_distortion_std_px']) and r['corner_distortion_std_px'] > 0]


def drift(rows: list[dict]) -> dict[str, dict]:
    """
    Fit each camera's drift across its flights.

    Flights, the weighted line's slope in px per day and its standard deviation (None with fewer
    than three usable flights), and the time span in days.
    """
    out = {}
    for camera in sorted({r['camera'] for r in rows}):
        usable = _usable([r for r in rows if r['camera'] == camera])
        result = {'flights': len(usable), 'drift_px_per_day': None,
                  'drift_std_px_per_day': None, 'span_days': 0.0}
        if usable:
            t = np.array([_days(r['start_utc']) for r in usable])
            result['span_days'] = float(t.max() - t.min())
        if len(usable) >= 3 and result['span_days'] > 0:
            y = np.array([r['corner_distortion_px'] for r in usable])
            w = 1.0 / np.array([r['corner_distortion_std_px'] for r in usable]) ** 2
            A = np.column_stack([t - t.min(), np.ones_like(t)])
            cov = np.linalg.inv(A.T @ (A * w[:, None]))
            coef = cov @ (A.T @ (w * y))
            chi2 = float(np.sum(w * (y - A @ coef) ** 2))
            birge = max(1.0, chi2 / (len(y) - 2)) if len(y) > 2 else 1.0
            result['drift_px_per_day'] = float(coef[0])
            result['drift_std_px_per_day'] = float(np.sqrt(cov[0, 0] * birge))
        out[camera] = result
    return out


def fleet_csv(rows: list[dict]) -> str:
    """Write the rows as CSV, :data:`FLEET_COLUMNS`; NaN where a bag has no estimate."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, FLEET_COLUMNS, lineterminator='\n', extrasaction='ignore')
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def fleet_plot(rows: list[dict], drifts: dict[str, dict]) -> bytes:
    """
    Plot the corner distortion per camera against the flight's start time.

    Corner distortion (px, +-1 sigma) per camera against the flight's start time, the
    camera's drift in its label.
    """
    from matplotlib.figure import Figure  # here: 0.7 s to import, and only a report needs it

    fig = Figure(figsize=(7.5, 4.2))
    fig.subplots_adjust(left=0.1, right=0.66, bottom=0.2, top=0.91)
    ax = fig.add_subplot()
    for camera in sorted({r['camera'] for r in rows}):
        usable = _usable([r for r in rows if r['camera'] == camera])
        if not usable:
            continue
        t = [datetime.fromisoformat(r['start_utc']) for r in usable]
        rate = drifts[camera]
        label = camera if rate['drift_px_per_day'] is None else (
            f'{camera}: {rate["drift_px_per_day"]:+.2f} ± {rate["drift_std_px_per_day"]:.2f} '
            'px/day')
        ax.errorbar(t, [r['corner_distortion_px'] for r in usable],
                    yerr=[r['corner_distortion_std_px'] for r in usable], marker='o',
                    capsize=3, label=label)
    ax.axhline(0.0, color='0.6', lw=0.8)
    ax.set_xlabel('flight start (UTC)')
    ax.set_ylabel('corner distortion (px, + barrel)')
    ax.set_title('Distortion per camera across flights')
    ax.tick_params(axis='x', labelrotation=25)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize='small')
    return svg_bytes(fig)


def _num(value, digits: int = 2) -> str:
    return f'{value:.{digits}f}' if isinstance(value, float) and np.isfinite(value) else '-'


def index_html(rows: list[dict], drifts: dict[str, dict], out_root: Path) -> str:
    """Write the replay's index page: the drift per camera, the plot, a row per bag."""
    def report_link(row):
        folder = Path(row['out']).name
        return (f'<a href="{html.escape(folder)}/report.html">report</a>'
                if (out_root / folder / 'report.html').exists() else '')
    cameras = ''.join(
        f'<tr><td>{html.escape(c)}</td><td>{d["flights"]}</td><td>{d["span_days"]:.1f}</td>'
        f'<td>{_num(d["drift_px_per_day"], 3)} &plusmn; {_num(d["drift_std_px_per_day"], 3)}'
        f'</td></tr>' for c, d in drifts.items())
    bags = ''.join(
        f'<tr><td>{html.escape(r["camera"])}</td><td>{html.escape(r["start_utc"])}</td>'
        f'<td>{html.escape(Path(r["bag"]).name)}</td><td>{"yes" if r["ok"] else "no"}</td>'
        f'<td>{_num(r["corner_distortion_px"])} &plusmn; {_num(r["corner_distortion_std_px"])}'
        f'</td><td>{"yes" if r["detected"] else "no"}</td><td>{html.escape(r["error"])}</td>'
        f'<td>{report_link(r)}</td></tr>' for r in rows)
    return f'''<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>radist fleet summary</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:auto;padding:1em}}
table{{border-collapse:collapse}}th,td{{border:1px solid #ccc;padding:2px 6px;text-align:left}}
img{{max-width:100%}}</style></head><body>
<h1>radist fleet summary</h1>
<p>Corner distortion: {html.escape(CONVENTIONS['corner_distortion_px'])}, &plusmn; one
standard deviation; flight start: the bag's first message (UTC).</p>
<h2>Drift per camera</h2>
<table><tr><th>camera</th><th>flights</th><th>span (days)</th>
<th>drift (px/day)</th></tr>{cameras}</table>
<h2>Across flights</h2><img src="fleet.svg" alt="fleet">
<h2>Bags</h2>
<table><tr><th>camera</th><th>start (UTC)</th><th>bag</th><th>ok</th><th>corner (px)</th>
<th>detected</th><th>error</th><th></th></tr>{bags}</table>
<p>The same rows: fleet.csv; every bag's line: index.json.</p>
</body></html>
'''


def write_fleet(out_root: Path, entries: list[dict], group: Callable[[dict], str],
                write, plot_workers: Executor | None = None) -> None:
    """
    Write ``fleet.csv``, ``fleet.svg`` and ``index.html`` into ``out_root``.

    Write them with ``write(path, data)``; the plot drawn by ``plot_workers`` when given
    (:func:`~radist_ros.offline.plots.plot_workers`, matplotlib imported while the bags ran).
    """
    rows = fleet_rows(entries, group)
    drifts = drift(rows)
    write(out_root / 'fleet.csv', fleet_csv(rows))
    write(out_root / 'fleet.svg', fleet_plot(rows, drifts) if plot_workers is None else
          plot_workers.submit(fleet_plot, rows, drifts).result())
    write(out_root / 'index.html', index_html(rows, drifts, out_root).encode())
