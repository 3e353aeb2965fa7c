"""
The flight report's plots: SVG bytes of each, drawn from a ReportData with matplotlib.

Every axis names its unit and convention; kappa1 is the paper's (correction model, normalized,
positive = barrel) and the radial profile is ``r_ideal - r_dist`` in pixels, signed the same
way. :mod:`radist_ros.offline.report` puts them in the HTML.

Drawing is much of a short replay's time: importing matplotlib costs 0.3-0.7 s and each plot
0.05-0.1 s. The plots need only the trends, not the flight's adjustment, so ``radist replay``
starts :func:`plot_workers` before it imports the pipeline (matplotlib is imported while this
process starts and reads the bag) and a replay of one bag hands them the plots before the
adjustment, which then runs beside the drawing. A replay of many bags draws in each bag's own
worker process, whose cores are busy with the other bags anyway, and only the fleet plot in
the plot worker.
"""

import atexit
import io
import os
import sys
from collections.abc import Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

import numpy as np

from .report_data import ReportData

MAP_NAMES_MAX = 40  # frames named on the map; beyond, every n-th keyframe
# axes margins (figure fractions), fixed: a layout engine (tight or constrained) draws every
# figure twice, and the report's five plots took 1 s of a 10-frame replay's 2.7 s
MARGINS = {'left': 0.12, 'right': 0.89, 'bottom': 0.13, 'top': 0.91}
# SVG with its text as text (the browser draws the glyphs; sans-serif where DejaVu Sans is
# missing) and ids from a fixed salt (the same data, the same bytes): the six plots of a
# 10-frame replay in 0.42 s against 0.67 s as 110 dpi PNGs rasterized by Agg, and a third of
# their size (20 against 50 kB each), sharp at any zoom
SVG_SETTINGS = {'svg.fonttype': 'none', 'svg.hashsalt': 'radist'}
PLOT_WORKERS = 1  # drawing beside the adjustment: the two cores of a companion or a laptop


def _figure(height_in: float = 4.2):
    """Make a figure (Agg, no pyplot state: nothing to close, safe in any thread) and its axes."""
    from matplotlib.figure import Figure  # here: 0.7 s to import, and only a report needs it

    fig = Figure(figsize=(7.5, height_in))
    fig.subplots_adjust(**MARGINS)
    return fig, fig.add_subplot()


def svg_bytes(fig) -> bytes:
    """Render a figure as SVG bytes (:data:`SVG_SETTINGS`, no date: reproducible)."""
    from matplotlib import rc_context

    buf = io.BytesIO()
    with rc_context(SVG_SETTINGS):
        fig.savefig(buf, format='svg', metadata={'Date': None})
    return buf.getvalue()


def _finish(fig, ax, xlabel: str, ylabel: str, title: str, zero_line: bool = True) -> bytes:
    """Label the axes, draw y = 0 when asked, and return the figure as SVG bytes."""
    if zero_line:
        ax.axhline(0.0, color='grey', linewidth=0.6)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, y=1.0)  # placed, not fitted above the axes: a tenth of the drawing
    return svg_bytes(fig)


def _empty(fig, ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha='center', va='center', transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _trend_fit(rows: np.ndarray, column: int, degree: int) -> np.ndarray | None:
    """
    Fit the polynomial trend of (phi)_n or (b_z)_n over (b_x)_n through the first image.

    Polynomial coefficients (highest first, through the strip's first image, where the
    chain is zero by definition) of a trend over (b_x)_n: the line of (phi)_n, the parabola
    of (b_z)_n (Duan eq. 9); None with too few images.
    """
    if len(rows) <= degree:
        return None
    x = rows[:, 0]
    design = np.column_stack([x**k for k in range(degree, 0, -1)])
    coefficients, *_ = np.linalg.lstsq(design, rows[:, column], rcond=None)
    return np.append(coefficients, 0.0)


def _trend_plot(data: ReportData, column: int, scale: float, ylabel: str, title: str,
                degree: int) -> bytes:
    """
    Plot (phi)_n or (b_z)_n against (b_x)_n, before and after correction, with the fits.

    (phi)_n or (b_z)_n against (b_x)_n, before (open, dashed) and after (filled) correction,
    each with its fitted line (phi) or parabola (b_z), dotted. Beside each strip's last image,
    what is left after correction: the slope of (phi)_n (the real attitude change along the
    strip) or, for (b_z)_n, the slope as the camera's tilt from the baseline (a nuisance the
    b_z trend fits away).
    """
    fig, ax = _figure()
    if not data.trends:
        _empty(fig, ax, 'no strip was oriented')
    for i, trend in enumerate(data.trends):
        colour = f'C{i % 10}'
        for rows, marker, fill, style in ((trend.before, 'o', 'none', '--'),
                                          (trend.after, 's', colour, '-')):
            after = style == '-'
            ax.plot(rows[:, 0], rows[:, column] * scale, marker=marker, color=colour,
                    markerfacecolor=fill, linestyle=style,
                    label=f'strip {trend.strip_id}' if after else None)
            fit = _trend_fit(rows, column, degree)
            if fit is None:
                continue
            x = np.linspace(rows[0, 0], rows[-1, 0], 50)
            ax.plot(x, np.polyval(fit, x) * scale, ':', color=colour, linewidth=1.0)
            if after:
                note = f'{fit[0] * scale:.3g} mrad / b_x' if degree == 1 else \
                    f'tilt {np.degrees(np.arctan(fit[1])):.2f} deg'
                ax.annotate(note, (rows[-1, 0], rows[-1, column] * scale), fontsize=6,
                            color=colour, xytext=(4, 0), textcoords='offset points')
    if data.trends:  # what the line styles mean
        ax.plot([], [], 'o--', color='0.4', markerfacecolor='none', label='before correction')
        ax.plot([], [], 's-', color='0.4', label='after correction')
        shape = 'line' if degree == 1 else 'parabola'
        ax.plot([], [], ':', color='0.4', label=f'fit ({shape})')
    if data.trends:
        ax.legend(fontsize=7, ncol=2 if len(data.trends) > 3 else 1)
    return _finish(fig, ax, 'cumulative baseline (b_x)_n, image scale (base / height of the '
                   'first pair)', ylabel, title)


def _kappa_plot(data: ReportData) -> bytes:
    """kappa1 at every keyframe with its one-sigma band; detected keyframes marked."""
    fig, ax = _figure()
    t, k, s = data.estimate_times_s, data.estimate_kappa1, data.estimate_std
    if len(t) == 0:
        _empty(fig, ax, 'no estimate')
    else:
        ax.fill_between(t, k - s, k + s, color='C0', alpha=0.25, label='estimate +- 1 sigma')
        ax.plot(t, k, color='C0', marker='.', label='kappa1 (window estimate)')
        detected = np.asarray(data.estimate_detected, bool)
        ax.plot(t[detected], k[detected], 'o', color='C3', markerfacecolor='none',
                label='distortion detected')
        if data.truth_kappa1 is not None:
            ax.axhline(data.truth_kappa1, color='k', linestyle=':', label='truth')
        for i, t_change in enumerate(data.lens_change_times_s):
            ax.axvline(t_change, color='C1', linestyle='--',
                       label='lens change: window restarted' if i == 0 else None)
        if np.isfinite(data.kappa1_to_corner_px) and data.kappa1_to_corner_px != 0:
            factor = data.kappa1_to_corner_px
            second = ax.secondary_yaxis('right', functions=(lambda x: x * factor,
                                                            lambda y: y / factor))
            second.set_ylabel('corner correction, px (+ = barrel)')
        ax.legend(fontsize=7)
    return _finish(fig, ax, 'time since the first message, s',
                   'kappa1 (paper convention, normalized)', 'kappa1 over the flight',
                   zero_line=len(t) > 0)


def _profile_plot(data: ReportData) -> bytes:
    fig, ax = _figure()
    for i, prof in enumerate(data.profiles):
        ax.plot(prof.radii_px, prof.correction_px, prof.style, color=f'C{i}', label=prof.label)
        if prof.std_px is not None:
            ax.fill_between(prof.radii_px, prof.correction_px - prof.std_px,
                            prof.correction_px + prof.std_px, color=f'C{i}', alpha=0.2)
    if not data.profiles:
        _empty(fig, ax, 'no estimate')
    else:
        ax.legend(fontsize=7)
    return _finish(fig, ax, 'distorted radius from the principal point, px',
                   'radial correction r_ideal - r_dist, px\n(+ = barrel, - = pincushion)',
                   'radial distortion profile')


def _residual_plot(data: ReportData) -> bytes:
    fig, ax = _figure()
    res = data.residuals
    if res is None or not np.any(res.points):
        _empty(fig, ax, 'no oriented pair')
    else:
        ax.plot(res.radii_px, res.before_px, 'o--', color='C3', mfc='none',
                label='before: points as imaged')
        ax.plot(res.radii_px, res.after_px, 'o-', color='C2',
                label='after: corrected with the estimate')
        ax.set_ylim(bottom=0.0)
        ax.legend(fontsize=7)
    return _finish(fig, ax, 'image radius of the tie point, px',
                   'coplanarity residual RMS, px', 'tie-point residual against radius',
                   zero_line=False)


def _map_plot(data: ReportData) -> bytes:
    fig, ax = _figure(5.0)
    statuses = np.array(data.frames_status)
    east, north = np.asarray(data.frames_east_m), np.asarray(data.frames_north_m)
    kinds = sorted(set(data.frames_status), key=lambda k: (k != 'keyframe', k))
    ax.plot(east, north, '-', color='0.8', linewidth=0.8, zorder=0, label='flight order')
    keyframes = np.flatnonzero((statuses == 'keyframe') & np.isfinite(east))
    names = data.frames_name or [''] * len(statuses)
    labelled = np.flatnonzero(np.isfinite(east)) if len(statuses) <= MAP_NAMES_MAX else \
        keyframes[::max(1, len(keyframes) // MAP_NAMES_MAX)]
    for n, i in enumerate(labelled):  # the file name of a photo, else the frame's number
        ax.annotate(names[i] or str(i + 1), (east[i], north[i]), fontsize=5,
                    xytext=(3, 3 if n % 2 else -7), textcoords='offset points', color='0.3')
    for i, kind in enumerate(kinds):
        sel = (statuses == kind) & np.isfinite(east)
        ax.scatter(east[sel], north[sel], s=28 if kind == 'keyframe' else 14,
                   marker='o' if kind == 'keyframe' else 'x', color=f'C{i % 10}',
                   label=f'{kind} ({int((statuses == kind).sum())})')
    if not kinds:
        _empty(fig, ax, 'no frame')
    else:
        ax.legend(fontsize=7)
        ax.set_aspect('equal', adjustable='datalim')
    return _finish(fig, ax, 'east, m (pose frame)', 'north, m (pose frame)',
                   'image centres: keyframes and why other frames were not used',
                   zero_line=False)


PLOTS = {
    'phi_trend': lambda data: _trend_plot(
        data, 3, 1e3, '(phi)_n, mrad', 'Relative angle (phi)_n along the strip (Duan Fig. 8)', 1),
    'bz_trend': lambda data: _trend_plot(
        data, 2, 1e3, '(b_z)_n, 1e-3 image scale',
        'Relative height (b_z)_n along the strip (Duan Fig. 9)', 2),
    'kappa1_over_flight': _kappa_plot,
    'radial_profile': _profile_plot,
    'residual_radius': _residual_plot,
    'keyframe_map': _map_plot,
}  # the SVG file names and the figure ids, in the report's order


def render_plot(name: str, data: ReportData) -> bytes:
    """Draw the plot ``name`` of :data:`PLOTS`: SVG bytes."""
    return PLOTS[name](data)


def render_plots(data: ReportData) -> dict[str, bytes]:
    """SVG bytes of every plot, by name, drawn here."""
    return {name: draw(data) for name, draw in PLOTS.items()}


def submit_plots(data: ReportData, workers: Executor) -> dict[str, Future]:
    """Hand every plot to ``workers`` (:func:`plot_workers`): futures of the SVG bytes, by name."""
    return {name: workers.submit(render_plot, name, data) for name in PLOTS}


def _start_plot_worker() -> None:
    """
    Ready a plot worker while the replay reads its bag; make its exit fast.

    It imports matplotlib (0.4 s, the slow part of its start) and draws a small plot (the SVG
    backend's import, the font and text caches: the first of a report's plots took 0.03 to
    0.3 s longer than the same plot drawn again). Its interpreter then took 0.1 s to tear its
    modules down after its last plot, time the replay spends waiting for it at exit: its exit
    skips that (:func:`_exit_now`).
    """
    fig, ax = _figure()
    ax.plot([0.0, 1.0], [0.0, 1.0], 'o-', label='line')
    ax.legend(fontsize=7)
    _finish(fig, ax, 'x', 'y', 'warm-up')
    atexit.register(_exit_now)


def _exit_now() -> None:
    """Flush this process's output and leave at once (a plot worker: nothing else to keep)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _started() -> None:
    """Do nothing: a task that makes the pool start one more worker."""


@contextmanager
def plot_workers(processes: int = PLOT_WORKERS) -> Iterator[Executor]:
    """
    Start ``processes`` spawned processes that import matplotlib now and draw plots later.

    Spawned, not forked (see :mod:`radist_ros.offline.engines`); started at once, not at the
    first plot, so that matplotlib's import runs while the bag is read. A pool that breaks (a
    worker killed) fails the plots with ``BrokenProcessPool``, which the replay reports as a
    failed report, the summary kept.
    """
    pool = ProcessPoolExecutor(processes, mp_context=get_context('spawn'),
                               initializer=_start_plot_worker)
    try:
        for _ in range(processes):  # the pool spawns a worker per task no idle one can take
            pool.submit(_started)
        yield pool
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
