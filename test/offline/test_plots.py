"""The report's plots (``radist_ros/offline/plots.py``): drawn here or by a worker process."""

import numpy as np
from conftest import svg_texts

from radist_ros.offline.plots import PLOTS, plot_workers, render_plots, submit_plots
from radist_ros.offline.report_data import Profile, ReportData, ResidualProfile, StripTrend

TITLES = {'phi_trend': 'Relative angle (phi)_n along the strip (Duan Fig. 8)',
          'bz_trend': 'Relative height (b_z)_n along the strip (Duan Fig. 9)',
          'kappa1_over_flight': 'kappa1 over the flight',
          'radial_profile': 'radial distortion profile',
          'residual_radius': 'tie-point residual against radius',
          'keyframe_map': 'image centres: keyframes and why other frames were not used'}


def _data() -> ReportData:
    """Make a small report: a strip's trends, three estimates, a profile, a map of four frames."""
    b_x = np.linspace(0.0, 1.2, 5)
    before = np.column_stack([b_x, 0 * b_x, 0.002 * b_x**2, 0.004 * b_x, 0 * b_x, 0 * b_x])
    after = before * [1.0, 1.0, 0.1, 0.1, 1.0, 1.0]
    radii = np.linspace(0.0, 800.0, 9)
    return ReportData(
        title='plots', summary={},
        estimate_times_s=np.array([1.0, 2.0, 3.0]),
        estimate_kappa1=np.array([0.03, 0.034, 0.035]),
        estimate_std=np.array([0.004, 0.002, 0.001]),
        estimate_detected=np.array([False, True, True]),
        kappa1_to_corner_px=430.0, truth_kappa1=0.035,
        trends=[StripTrend(1, before, after)],
        profiles=[Profile('estimate', radii, 2e-8 * radii**3, 1e-9 * radii**3)],
        frames_east_m=np.array([0.0, 10.0, 20.0, 30.0]), frames_north_m=np.zeros(4),
        frames_status=['keyframe', 'skipped', 'keyframe', 'tilt'],
        frames_name=['', '', '', ''],
        residuals=ResidualProfile(radii[1:] - 50.0, np.linspace(0.2, 2.0, 8),
                                  np.full(8, 0.2), np.full(8, 100)))


def test_a_plot_worker_draws_the_same_svgs_as_this_process():
    data = _data()
    here = render_plots(data)
    assert list(here) == list(PLOTS) == list(TITLES)
    for name, svg in here.items():  # text as text: the titles and labels searchable
        texts = svg_texts(svg)
        assert TITLES[name] in texts and len(texts) > 10, name
    with plot_workers(1) as workers:
        drawing = submit_plots(data, workers)
        there = {name: future.result(timeout=120) for name, future in drawing.items()}
    assert there == here  # no date, ids from a fixed salt: the same bytes, plot by plot
