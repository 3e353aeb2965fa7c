"""
Which estimate a flight publishes, the linear trends' or the adjustment's, and why.

The trends (:func:`~radist_ros.core.window.estimate_window`) are the fast path, every keyframe;
the self-calibrating adjustment (:func:`~radist_ros.core.window.refine_window`) is exact for
tilted frames and fits a lens with kappa2. The adjustment is published when it is **trusted** (it
converged, its priors hold, its corner does not rest on the phi prior), **agrees** with the
trends (its initial value: within three combined sigmas at the corner) **and is more
precise** at the corner than the trends from their data (their stated type-B terms aside);
otherwise the trends are, and the adjustment stays their cross-check. An adjustment that left
its initial value that far has found what the trends did not see, or a false minimum; over
farmland with few matches (33-223 a pair) it was the latter, trusted, at 19.7 px on a lens
without distortion (simulated, ``docs/benchmarks.md``): the images do not tell which. Both
are residuals to CameraInfo's calibration, in the paper's convention; corner values in px
(``r_ideal - r_dist`` at the image corner, + = barrel).

The rule was made when the adjustment was the less accurate of the two on simulated strips
(1.7 % median at the corner against the trends' 0.3 % on the realistic block). Since its
level-flight sigma is estimated from the images it is the more accurate there (0.1 % against
0.3 %), yet the trends' sigma from their data stays the smaller on 23 of 24 of those strips,
so the trends are still published on them (``docs/benchmarks.md``, eighteenth session).
"""

import math
from dataclasses import asdict, dataclass

import numpy as np

from .adjustment import MODELS
from .lens_models import Kappa
from .params import Params
from .records import Estimate


@dataclass(frozen=True)
class Published:
    """
    The estimate a flight publishes: its source (``trends`` or ``adjustment``) and why.

    ``model`` and ``coefficients`` are the correction's (:data:`~radist_ros.core.adjustment.
    MODELS`; the trends fit ``kappa1`` alone), ``detected`` the verdict on it (the trends'
    debounced flag, or :func:`refined_detected`).
    """

    source: str
    reason: str
    method: str
    model: str
    coefficients: tuple[float, ...]
    corner_distortion_px: float
    corner_distortion_std_px: float
    detected: bool

    def correction(self):
        """Return the residual correction as a :mod:`~radist_ros.core.lens_models` model."""
        return MODELS[self.model][0](*self.coefficients) if self.source == 'adjustment' \
            else Kappa(self.coefficients[0])

    def as_dict(self) -> dict:
        d = asdict(self)
        d['coefficients'] = list(self.coefficients)
        return d


def refined_p_value(refined) -> float:
    """Two-sided p-value of the refined corner correction against zero (normal)."""
    z = abs(refined.corner_distortion_px) / max(refined.corner_distortion_std_px, 1e-12)
    return float(math.erfc(z / math.sqrt(2.0)))


def refined_detected(refined, params: Params) -> bool:
    """Tell whether an adjustment flags the lens: trusted, significant and large enough."""
    return bool(refined.trusted
                and abs(refined.corner_distortion_px) >= params.detect_min_corner_px
                and refined_p_value(refined) < params.detect_p_value)


def trends_data_std_px(trends: Estimate, params: Params) -> float:
    """
    Return the trends' corner sigma from their data alone (px), without the type-B terms.

    ``kappa1_std`` holds ``model_error_rel`` x kappa1 and ``model_error_corner_px`` in
    quadrature (:func:`~radist_ros.core.estimation.combine_trends`): a stated allowance for what
    no scatter shows, sized on the accuracy benchmark, where the trends' errors are several
    times smaller than it. The adjustment carries no such term, so precision is compared
    without it.
    """
    corner = abs(trends.corner_distortion_px)
    stated = abs(trends.corner_distortion_std_px)
    return float(np.sqrt(max(stated**2 - (params.model_error_rel * corner)**2
                             - params.model_error_corner_px**2, 0.0)))


def choose_published(trends: Estimate, refined, params: Params) -> Published:
    """
    Publish the adjustment ``refined`` when it is trusted, agrees and is more precise.

    Agrees: with ``trends``, within
    :data:`~radist_ros.core.window.AGREEMENT_SIGMAS` combined sigmas at the corner
    (``refined.agrees``). More precise: its corner sigma from its data (without the fixed
    focal's part) is below the trends' from theirs (:func:`trends_data_std_px`). ``refined``
    is a :class:`~radist_ros.core.window.RefinedEstimate` or None (not run, or too few tie
    points); the reason says which rule decided.
    """
    trend_std = abs(trends.corner_distortion_std_px)
    data_std = trends_data_std_px(trends, params)
    refined_std = np.sqrt(max(refined.corner_distortion_std_px**2
                              - refined.corner_focal_std_px**2, 0.0)) if refined else 0.0
    if refined is not None and refined.trusted and refined.agrees and refined_std < data_std:
        return Published(
            'adjustment', f'the adjustment is trusted, agrees and is more precise at the '
            f'corner ({refined_std:.2f} px against the trends\' {data_std:.2f} px, both from '
            f'their data)', refined.method, refined.model,
            tuple(float(c) for c in refined.coefficients), refined.corner_distortion_px,
            refined.corner_distortion_std_px, refined_detected(refined, params))
    if refined is None:
        why = 'no adjustment'
    elif not refined.trusted:
        why = 'the adjustment is not trusted'
    elif not refined.agrees:
        why = (f'the adjustment disagrees with the trends at the corner '
               f'({refined.corner_distortion_px:.2f} +- {refined.corner_distortion_std_px:.2f} '
               f'px against {trends.corner_distortion_px:.2f} +- {trend_std:.2f} px)')
    else:
        why = (f'the trends are more precise at the corner ({data_std:.2f} px against the '
               f'adjustment\'s {refined_std:.2f} px, both from their data)')
    return Published('trends', why, trends.method, 'kappa1', (float(trends.kappa1),),
                     trends.corner_distortion_px, trend_std, bool(trends.detected))
