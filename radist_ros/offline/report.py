"""
The flight report: one self-contained ``report.html`` (plots embedded) and the plots' SVGs.

Rendering only: :mod:`radist_ros.offline.analysis` assembles the
:class:`~radist_ros.offline.report_data.ReportData` from what the pipeline produced and
:mod:`radist_ros.offline.plots` draws the plots. The HTML says the answer first (the verdict),
then the numbers, the model comparison, the plots and the conventions.
"""

import base64
import html
from pathlib import Path

from ..core.window import COMPARED_KEYFRAMES
from .plots import render_plots
from .report_data import ReportData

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
        f'<figure><img id="{name}" alt="{name}" src="data:image/svg+xml;base64,'
        f'{base64.b64encode(svg).decode()}"><figcaption>{html.escape(CAPTIONS.get(name, ""))}'
        f' <small>({name}.svg)</small></figcaption></figure>'
        for name, svg in plots.items())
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


def write_report(data: ReportData, out_dir: Path, write,
                 plots: dict[str, bytes] | None = None) -> Path:
    """
    Write the SVGs and ``report.html`` into ``out_dir`` with ``write(path, bytes)``.

    ``plots`` are the SVGs drawn already (:func:`~radist_ros.offline.plots.submit_plots`); without
    them they are drawn here.
    """
    plots = render_plots(data) if plots is None else plots
    for name, svg in plots.items():
        write(out_dir / f'{name}.svg', svg)
    path = out_dir / 'report.html'
    write(path, report_html(data, plots).encode())
    return path
