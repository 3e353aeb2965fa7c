"""
Which estimate a flight publishes, the linear trends' or the adjustment's, and why.

The trends (:func:`~radist_ros.core.window.estimate_window`) are the fast path, every keyframe;
the self-calibrating adjustment (:func:`~radist_ros.core.window.refine_window`) is exact for
tilted frames and fits a lens with kappa2. The adjustment is published when it is **trusted** (it
converged, its priors hold, its corner does not rest on the phi prior) and **agrees** with the
trends (its initial value: within three combined sigmas at the corner); otherwise the trends
are, and the adjustment stays their cross-check. An adjustment that left its initial value
that far has found what the trends did not see, or a false minimum; over farmland with few
matches (33-223 a pair) it was the latter, trusted, at 19.7 px on a lens without distortion
(simulated, ``docs/benchmarks.md``): the images do not tell which. Both are residuals to
CameraInfo's calibration, in the paper's convention; corner values in px (``r_ideal -
r_dist`` at the image corner, + = barrel).

Until the nineteenth session the adjustment also had to be the more precise at the corner,
its sigma against the trends' from their data (their stated type-B terms aside). On the
simulated realistic block that published the trends on 23 of 24 strips, yet there their
errors were a median 3.5 of that sigma (the adjustment's 0.5 of its own), and the adjustment
was the more accurate (0.1 % against 0.3 % median): the trends' data sigma is not a measure
of their error, so it no longer decides (``docs/benchmarks.md``, nineteenth session).
"""

import math
from dataclasses import asdict, dataclass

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


def choose_published(trends: Estimate, refined, params: Params) -> Published:
    """
    Publish the adjustment ``refined`` when it is trusted and agrees, else the trends.

    Agrees: with ``trends``, within :data:`~radist_ros.core.window.AGREEMENT_SIGMAS` combined
    sigmas at the corner (``refined.agrees``). ``refined`` is a
    :class:`~radist_ros.core.window.RefinedEstimate` or None (not run, or too few tie points);
    the reason says which rule decided. Either is published with its own sigma: the
    adjustment's holds the fixed focal's uncertainty, the trends' their type-B terms.
    """
    trend_std = abs(trends.corner_distortion_std_px)
    corners = '' if refined is None else (
        f'({refined.corner_distortion_px:.2f} +- {refined.corner_distortion_std_px:.2f} px '
        f'against {trends.corner_distortion_px:.2f} +- {trend_std:.2f} px)')
    if refined is not None and refined.trusted and refined.agrees:
        return Published(
            'adjustment', f'the adjustment is trusted and agrees with the trends at the corner '
            f'{corners}', refined.method, refined.model,
            tuple(float(c) for c in refined.coefficients), refined.corner_distortion_px,
            refined.corner_distortion_std_px,
            refined_detected(refined, params))
    if refined is None:
        why = 'no adjustment'
    elif not refined.trusted:
        why = 'the adjustment is not trusted'
    else:
        why = f'the adjustment disagrees with the trends at the corner {corners}'
    return Published('trends', why, trends.method, 'kappa1', (float(trends.kappa1),),
                     trends.corner_distortion_px, trend_std, bool(trends.detected))
