"""
The flight report: PNG plots and one self-contained ``report.html`` (images embedded).

Rendering only: :mod:`radist_ros.offline.analysis` assembles the
:class:`~radist_ros.offline.analysis.ReportData` from what the pipeline produced. Plots are drawn
with matplotlib's Agg backend (no display needed). Every axis names its unit and convention;
kappa1 is the paper's (correction model, normalized, positive = barrel) and the radial profile
is ``r_ideal - r_dist`` in pixels, signed the same way.
"""

import base64
import html
import io
from pathlib import Path

import numpy as np

from ..core.window import COMPARED_KEYFRAMES
from .analysis import ReportData

# axes margins (figure fractions), fixed: a layout engine (tight or constrained) draws every
# figure twice, and the report's five plots took 1 s of a 10-frame replay's 2.7 s
MAP_NAMES_MAX = 40  # frames named on the map; beyond, every n-th keyframe
MARGINS = {'left': 0.12, 'right': 0.89, 'bottom': 0.13, 'top': 0.91}


def _figure(height_in: float = 4.2):
    """Make a figure (Agg, no pyplot state: nothing to close, safe in any thread) and its axes."""
    from matplotlib.figure import Figure  # here: 0.7 s to import, and only a report needs it

    fig = Figure(figsize=(7.5, height_in))
    fig.subplots_adjust(**MARGINS)
    return fig, fig.add_subplot()


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=110)
    return buf.getvalue()


def _finish(fig, ax, xlabel: str, ylabel: str, title: str, zero_line: bool = True) -> bytes:
    """Label the axes, draw y = 0 when asked, and return the figure as PNG bytes."""
    if zero_line:
        ax.axhline(0.0, color='grey', linewidth=0.6)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return _png(fig)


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


CAPTIONS = {
    'phi_trend': 'The relative angle (φ)_n of each image against the strip\'s first, over the '
                 'cumulative baseline, before (open) and after (filled) the points are corrected '
                 'with the estimate: radial distortion makes it a straight slope (Duan eq. 9); '
                 'after correction what remains is the real attitude change of the flight. '
                 'Dotted: the fitted lines; beside each strip\'s last image, the slope left '
                 'after correction.',
    'bz_trend': 'The relative flight height (b_z)_n over the cumulative baseline: distortion '
                'bends it into a parabola (Duan eq. 9). Dotted: the fitted parabolas. The tilt '
                'beside a strip\'s last image is the straight slope left after correction: '
                'the camera\'s tilt from the baseline (pitch along the strip), which the b_z '
                'trend fits as a nuisance; only the curvature is distortion.',
    'residual_radius': 'The tie points\' coplanarity residual (vertical parallax, px) in bands '
                       'of image radius, every pair re-oriented with the points as imaged and '
                       'corrected with the estimate: an uncorrected lens leaves residuals that '
                       'grow towards the corners (relative orientation absorbs most of it, the '
                       'rest shows here); after a good correction the curve is flat at the '
                       'matching noise.',
    'kappa1_over_flight': 'κ1 of the sliding window at every keyframe with its 1σ band; circles '
                          'where the flag was up; a dashed line where a lens change restarted '
                          'the window; the right axis gives the corner correction in px.',
    'radial_profile': 'Radial correction r_ideal − r_dist over the image radius: the estimate '
                      '(with its 1σ band) against the calibration in CameraInfo (and the truth '
                      'of a simulated flight).',
    'keyframe_map': 'Image centres on the ground (ENU, m) joined in flight order, coloured by '
                    'what became of each frame: keyframe, skipped for its overlap, or the reason '
                    'it was rejected; each labelled with its photo file name, or its number in '
                    'the bag for video (every n-th keyframe on long flights).',
}


def render_plots(data: ReportData) -> dict[str, bytes]:
    """PNG bytes of every plot, by name (the PNG file names and the figure ids)."""
    return {
        'phi_trend': _trend_plot(data, 3, 1e3, '(phi)_n, mrad',
                                 'Relative angle (phi)_n along the strip (Duan Fig. 8)', 1),
        'bz_trend': _trend_plot(data, 2, 1e3, '(b_z)_n, 1e-3 image scale',
                                'Relative height (b_z)_n along the strip (Duan Fig. 9)', 2),
        'kappa1_over_flight': _kappa_plot(data),
        'radial_profile': _profile_plot(data),
        'residual_radius': _residual_plot(data),
        'keyframe_map': _map_plot(data),
    }


def _table(summary: dict) -> str:
    keys = ('bag', 'partial', 'error', 'duration_s', 'kappa1', 'kappa1_std', 'kappa1_phi',
            'kappa1_phi_std', 'kappa1_bz', 'kappa1_bz_std', 'k1_opencv', 'corner_distortion_px',
            'detected', 'method',
            'frames_received', 'frames_used', 'frames_skipped_overlap', 'frames_rejected',
            'poses_rejected', 'pairs', 'strips')
    rows = ''.join(f'<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(summary.get(k)))}</td>'
                   f'</tr>' for k in keys if k in summary)
    for est in summary.get('strip_estimates', []):
        rows += (f'<tr><th>strip {est["strip"]}</th><td>kappa1 {_fmt(est["kappa1"])} +- '
                 f'{_fmt(est["kappa1_std"])}, {est["pairs"]} pairs, corner '
                 f'{_fmt(est["corner_distortion_px"])} px, test passed {est["test_passed"]}'
                 f'</td></tr>')
    rejected = summary.get('rejected_frames', [])
    if rejected:
        shown = ', '.join(f'{r["file"] or format(r["time_s"], ".1f") + " s"} ({r["reason"]})'
                          for r in rejected[:40])
        more = f' and {len(rejected) - 40} more (summary.json)' if len(rejected) > 40 else ''
        rows += (f'<tr><th>frames rejected</th><td>{html.escape(shown + more)}</td></tr>')
    for change in summary.get('lens_changes', []):
        rows += (f'<tr><th>lens change</th><td>corner {_fmt(change["corner_before_px"])} px '
                 f'-> {_fmt(change["corner_after_px"])} px (kappa1 '
                 f'{_fmt(change["kappa1_before"])} -> {_fmt(change["kappa1_after"])}), between '
                 f'the keyframes at {change["before_s"]:.2f} s and {change["after_s"]:.2f} s; '
                 f'found at {change["found_s"]:.2f} s (CUSUM {_fmt(change["statistic"])}); the '
                 f'estimates after it use the new lens only</td></tr>')
    flight = summary.get('flight_estimate')
    if flight:
        rows += (f'<tr><th>all strips combined</th><td>kappa1 {_fmt(flight["kappa1"])} +- '
                 f'{_fmt(flight["kappa1_std"])} ({flight["pairs_in_window"]} pairs), corner '
                 f'{_fmt(flight["corner_distortion_px"])} px, k1_opencv '
                 f'{_fmt(flight["k1_opencv"])}</td></tr>')
    return f'<table>{rows}</table>'


def _model_table(summary: dict) -> str:
    """
    Render the model comparison as the hyperbolic paper's Table 1 has it, '' without one.

    Per model: its coefficients, the reprojection RMS, BIC and its difference to the best,
    and the correction at the corner (the profile's end); the chosen row in bold.
    """
    comparison = summary.get('model_comparison')
    if not comparison:
        return ''
    best = min(f['bic'] for f in comparison['fits'])
    rows = ''
    for fit in comparison['fits']:
        chosen = fit['model'] == comparison['chosen']
        cells = [fit['model'], ', '.join(f'{c:.5g}' for c in fit['coefficients']),
                 f'{fit["rms_px"]:.4f}', f'{fit["bic"]:.1f}', f'{fit["bic"] - best:+.1f}',
                 f'{fit["corner_px"]:.2f}']
        tag = 'th' if chosen else 'td'
        rows += '<tr>' + ''.join(f'<{tag}>{html.escape(c)}</{tag}>' for c in cells) + '</tr>'
    tied = [m for m in comparison.get('tied', []) if m != comparison['chosen']]
    tie = (' Tied with it (a BIC within 2, which does not tell two models apart): '
           f'{html.escape(", ".join(tied))}.' if tied else ' No other model is within 2 of '
           'its BIC (a difference below 2 does not tell two models apart).')
    return ('<h2>Correction models</h2><p>The longest strip (at most '
            f'{COMPARED_KEYFRAMES} keyframes) adjusted '
            'with each model on the same observations and sigmas (those of the richest '
            'model); the smallest BIC (chi-square + ln N per coefficient) is chosen, in bold: '
            f'<b>{html.escape(comparison["chosen"])}</b>.{tie}</p><table><tr><th>model</th>'
            '<th>coefficients</th>'
            '<th>RMS (px)</th><th>BIC</th><th>ΔBIC</th><th>corner (px, + = barrel)</th></tr>'
            f'{rows}</table>')


def _verdict(summary: dict) -> str:
    """
    Say the answer first: detected or not, kappa1 and the corner distortion, and why.

    The detection test's terms and the references used or dropped.
    """
    last = summary.get('last_estimate')
    if not last:
        return ('<div class="verdict"><p><b>No estimate</b>: '
                f'{html.escape(str(summary.get("method", "")))}; frames rejected '
                f'{html.escape(_fmt(summary.get("frames_rejected", {})))}.</p></div>')
    published = summary.get('published')
    detected = bool(published['detected'] if published else summary.get('detected'))
    why = [f'p = {last["p_value"]:.2g} (flag below the detection p-value)',
           f'trend R² = {last["trend_r2"]:.2f}',
           'b_z curvature agrees with the φ trend' if last['bz_agrees']
           else 'b_z curvature contradicts the φ trend',
           f'{last["pairs_in_window"]} pairs in the window',
           f'method {last["method"]}']
    if last.get('attitude_reason'):
        why.append(f'attitude reference: {last["attitude_reason"]}')
    if last.get('altitude_reason'):
        why.append(f'altitude reference: {last["altitude_reason"]}')
    if last.get('test_failed'):
        why.append('failed: ' + '; '.join(last['test_failed']))
    truth = summary.get('truth_kappa1')
    truth_text = ''
    if truth is not None and last['kappa1']:
        corner_truth = last['corner_distortion_px'] * truth / last['kappa1']
        error = last['kappa1'] - truth
        relative = f' ({100 * error / truth:+.2f} %)' if truth else ''
        truth_text = (f'<p>Truth (simulation): κ1 = {truth:.5g}, corner {corner_truth:.2f} px; '
                      f'error {error:+.3g}{relative}'
                      + (f', {abs(error) / last["kappa1_std"]:.1f} σ' if last['kappa1_std'] > 0
                         else '') + '.</p>')
    changes = ''.join(f'<p>Lens change between {c["before_s"]:.1f} s and {c["after_s"]:.1f} s: '
                      f'corner {c["corner_before_px"]:.2f} → {c["corner_after_px"]:.2f} px.</p>'
                      for c in summary.get('lens_changes', []))
    pixel_um = summary.get('pixel_size_um')
    at_sensor = (f' = {last["corner_distortion_px"] * pixel_um:.1f} ± '
                 f'{last["corner_distortion_std_px"] * pixel_um:.1f} µm at the sensor (pixel '
                 f'{pixel_um:.2f} µm)' if pixel_um else '')
    items = ''.join(f'<li>{html.escape(w)}</li>' for w in why)
    chosen = ''
    if published:
        coefficients = ', '.join(f'{c:.5g}' for c in published['coefficients'])
        chosen = (f'<p><b>Published: the {html.escape(published["source"])}</b>, '
                  f'{html.escape(published["model"])} ({coefficients}), corner '
                  f'{published["corner_distortion_px"]:.2f} ± '
                  f'{published["corner_distortion_std_px"]:.2f} px: '
                  f'{html.escape(published["reason"])}; the calibration files hold it.</p>')
    headline = ('Radial distortion detected: the calibration no longer holds' if detected
                else 'No radial distortion detected beyond the calibration')
    return (f'<div class="verdict"><p class="{"warn" if detected else "ok"}"><b>{headline}'
            f'</b></p><p>κ1 = {last["kappa1"]:.5g} ± {last["kappa1_std"]:.2g} (paper '
            f'convention), corner {last["corner_distortion_px"]:.2f} ± '
            f'{last["corner_distortion_std_px"]:.2f} px{at_sensor} (+ = barrel), k1 (OpenCV) = '
            f'{last["k1_opencv"]:.5g}.</p>{chosen}{truth_text}{changes}<p>Why (the '
            f'trends):</p><ul>{items}</ul></div>')


def _fmt(value) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, dict):
        return ', '.join(f'{k} {v}' for k, v in sorted(value.items())) or 'none'
    return str(value)


def report_html(data: ReportData, plots: dict[str, bytes]) -> str:
    """Render the report as one HTML string, plots embedded as data: URIs (readable offline)."""
    conventions = ''.join(f'<li><b>{html.escape(k)}</b>: {html.escape(v)}</li>'
                          for k, v in data.summary.get('conventions', {}).items())
    figures = ''.join(
        f'<figure><img id="{name}" alt="{name}" src="data:image/png;base64,'
        f'{base64.b64encode(png).decode()}"><figcaption>{html.escape(CAPTIONS.get(name, ""))}'
        f' <small>({name}.png)</small></figcaption></figure>'
        for name, png in plots.items())
    partial = ('<p class="warn">Partial result: ' + html.escape(data.summary.get('error', ''))
               + '</p>') if data.summary.get('partial') else ''
    return f'''<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>radist report: {html.escape(data.title)}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:auto;padding:1em}}
table{{border-collapse:collapse}}th,td{{border:1px solid #ccc;padding:2px 6px;text-align:left}}
figure{{display:inline-block;margin:0.5em}}img{{max-width:100%}}.warn{{color:#b00}}
.ok{{color:#070}}.verdict{{border:1px solid #999;padding:0 1em;margin-bottom:1em}}</style>
</head><body>
<h1>radist flight report: {html.escape(data.title)}</h1>
{partial}
<h2>Verdict</h2>
{_verdict(data.summary)}
<h2>Numbers</h2>
{_table(data.summary)}
{_model_table(data.summary)}
<h2>Plots</h2>
{figures}
<h2>Conventions</h2><ul>{conventions}</ul>
<p id="plots-status" hidden>{len(plots)} plots</p>
<script>/* says how many plots the browser decoded: a check for readers and for the tests */
window.addEventListener('load', function () {{
  var imgs = Array.from(document.images);
  var ok = imgs.filter(function (i) {{ return i.complete && i.naturalWidth > 0; }});
  document.getElementById('plots-status').textContent =
    ok.length + ' of ' + imgs.length + ' plots displayed: ' +
    ok.map(function (i) {{ return i.id + ' ' + i.naturalWidth + 'x' + i.naturalHeight; }})
      .join(', ');
}});</script>
</body></html>
'''


def write_report(data: ReportData, out_dir: Path, write) -> Path:
    """Write the PNGs and ``report.html`` into ``out_dir`` with ``write(path, bytes)``."""
    plots = render_plots(data)
    for name, png in plots.items():
        write(out_dir / f'{name}.png', png)
    path = out_dir / 'report.html'
    write(path, report_html(data, plots).encode())
    return path
