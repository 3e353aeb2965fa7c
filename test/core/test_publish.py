"""Which estimate a flight publishes: the trends, or an adjustment trusted, agreeing, precise."""

from dataclasses import replace

import numpy as np

from radist_ros.core.lens_models import Kappa
from radist_ros.core.params import make_params
from radist_ros.core.publish import choose_published, refined_detected, trends_data_std_px
from radist_ros.core.records import Estimate
from radist_ros.core.window import RefinedEstimate

TRENDS = Estimate(
    stamp_ns=1, kappa1=0.01, kappa1_std=0.02, kappa1_phi=0.01, kappa1_phi_std=0.03,
    kappa1_bz=0.01, kappa1_bz_std=0.03, k1_opencv=-0.01, corner_distortion_px=6.3,
    corner_distortion_std_px=11.9, method='phi_trend+bz_trend/straight_flight/level_flight',
    attitude_reason='', pairs_in_window=6, frames_in_window=7, phi_slope=-0.02, p_value=0.6,
    trend_r2=0.1, bz_agrees=True, test_passed=False, test_failed=('p 0.6 >= 0.01',),
    detected=False, prior_kappa1=0.0, kappa1_total=0.01)
REFINED = RefinedEstimate(
    kappa1=0.05, kappa1_std=0.002, model='kappa1+kappa2', coefficients=(0.05, -0.01),
    corner_distortion_px=19.8, corner_distortion_std_px=0.6, corner_focal_std_px=0.0,
    method='refined/kappa1+kappa2/straight_flight', tracks=900, observations=2000, rms_px=0.8,
    phi_prior_rms=1.0, height_prior_rms=1.0, phi_sigma_deg=5.5, height_sigma_rel=0.01,
    focal_px=1150.0, trusted=True, reason='priors hold', agrees=True, seconds=3.0)


def test_a_trusted_adjustment_more_precise_than_the_trends_is_published():
    published = choose_published(TRENDS, REFINED, make_params())
    assert published.source == 'adjustment' and published.model == 'kappa1+kappa2'
    assert published.coefficients == (0.05, -0.01) and published.corner_distortion_px == 19.8
    assert published.correction() == Kappa(0.05, -0.01)
    assert published.detected and published.reason.startswith(
        'the adjustment is trusted, agrees and is more precise')


def test_otherwise_the_trends_are_published_and_the_reason_says_why():
    params = make_params()
    for refined, why in ((None, 'no adjustment'),
                         (replace(REFINED, trusted=False), 'the adjustment is not trusted'),
                         (replace(REFINED, agrees=False),
                          'the adjustment disagrees with the trends at the corner (19.80 +- '
                          '0.60 px against 6.30 +- 11.90 px)'),
                         (replace(REFINED, corner_distortion_std_px=12.0),
                          'the trends are more precise at the corner (11.90 px against the '
                          "adjustment's 12.00 px, both from their data)")):
        published = choose_published(TRENDS, refined, params)
        assert (published.source, published.reason) == ('trends', why)
        assert published.coefficients == (0.01,) and published.correction() == Kappa(0.01)
        assert published.detected == TRENDS.detected and published.method == TRENDS.method


def test_an_adjustment_flags_the_lens_when_trusted_significant_and_large():
    params = make_params()
    assert refined_detected(REFINED, params)
    assert not refined_detected(replace(REFINED, trusted=False), params)
    assert not refined_detected(replace(REFINED, corner_distortion_px=2.0), params)  # < 2.5 px
    assert not refined_detected(replace(REFINED, corner_distortion_std_px=8.0), params)  # p 0.01


def test_the_trends_type_b_terms_do_not_count_as_imprecision():
    """
    A simulated strip: the trends' stated sigma is almost all type-B (0.25 px + 1 %).

    Their errors are several times smaller than it (docs/benchmarks.md), so an adjustment of
    0.2 px does not beat them: precision is compared on the data alone.
    """
    corner = 15.0
    stated = float(np.hypot(0.25, 0.01 * corner) * 1.0001)
    trends = replace(TRENDS, corner_distortion_px=corner, corner_distortion_std_px=stated,
                     detected=True)
    params = make_params()
    assert trends_data_std_px(trends, params) < 0.01
    published = choose_published(trends, replace(REFINED, corner_distortion_std_px=0.2), params)
    assert published.source == 'trends' and published.corner_distortion_std_px == stated


def test_the_fixed_focals_part_of_the_adjusted_sigma_does_not_count_as_imprecision():
    """Both are compared on their data: the focal's part is published, not compared."""
    refined = replace(REFINED, corner_distortion_std_px=float(np.hypot(0.6, 12.0)),
                      corner_focal_std_px=12.0)
    published = choose_published(TRENDS, refined, make_params())
    assert published.source == 'adjustment'
    assert published.corner_distortion_std_px == refined.corner_distortion_std_px
    assert '(0.60 px against' in published.reason
    assert choose_published(TRENDS, replace(refined, corner_focal_std_px=0.0),
                            make_params()).source == 'trends'
