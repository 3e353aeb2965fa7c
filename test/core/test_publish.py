"""Which estimate a flight publishes: the trends, or an adjustment trusted and agreeing."""

from dataclasses import replace

import numpy as np

from radist_ros.core.lens_models import Kappa
from radist_ros.core.params import make_params
from radist_ros.core.publish import choose_published, refined_detected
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


def test_a_trusted_adjustment_that_agrees_is_published():
    published = choose_published(TRENDS, REFINED, make_params())
    assert published.source == 'adjustment' and published.model == 'kappa1+kappa2'
    assert published.coefficients == (0.05, -0.01) and published.corner_distortion_px == 19.8
    assert published.correction() == Kappa(0.05, -0.01)
    assert published.detected and published.reason == (
        'the adjustment is trusted and agrees with the trends at the corner (19.80 +- 0.60 px '
        'against 6.30 +- 11.90 px)')


def test_otherwise_the_trends_are_published_and_the_reason_says_why():
    params = make_params()
    for refined, why in ((None, 'no adjustment'),
                         (replace(REFINED, trusted=False), 'the adjustment is not trusted'),
                         (replace(REFINED, agrees=False),
                          'the adjustment disagrees with the trends at the corner (19.80 +- '
                          '0.60 px against 6.30 +- 11.90 px)')):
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


def test_precision_does_not_decide_and_each_is_published_with_its_own_sigma():
    """
    A simulated strip: the trends' sigma from their data (0.01 px) is far below an adjustment's.

    The trends' errors were a median 3.5 of that sigma on the realistic block, the adjustment's
    0.5 of its own (docs/benchmarks.md): the adjustment is published, with its sigma, the fixed
    focal's part included.
    """
    corner = 15.0
    stated = float(np.hypot(0.25, 0.01 * corner) * 1.0001)  # type-B: 0.25 px and 1 %
    trends = replace(TRENDS, corner_distortion_px=corner, corner_distortion_std_px=stated,
                     detected=True)
    refined = replace(REFINED, corner_distortion_px=15.2,
                      corner_distortion_std_px=float(np.hypot(0.2, 0.5)), corner_focal_std_px=0.5)
    published = choose_published(trends, refined, make_params())
    assert published.source == 'adjustment'
    assert published.corner_distortion_std_px == refined.corner_distortion_std_px
    published = choose_published(trends, replace(refined, trusted=False), make_params())
    assert published.source == 'trends' and published.corner_distortion_std_px == stated
