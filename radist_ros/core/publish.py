"""
Which estimate a flight publishes, the linear trends' or the adjustment's, and why.

The trends (:func:`~radist_ros.core.window.estimate_window`) are the fast path, every keyframe;
the self-calibrating adjustment (:func:`~radist_ros.core.window.refine_window`) is exact for
tilted frames and fits a lens with kappa2, but on near-vertical simulated strips it is the less
precise of the two (its corner sigma 0.4-0.8 px against the trends' 0.25-0.32, and its error
larger: ``docs/benchmarks.md``). So the adjustment is published when it is **trusted** (it
converged, its priors hold, its corner does not rest on the phi prior) **and more precise** at
the corner than the trends; otherwise the trends are, and the adjustment stays their
cross-check. Both are residuals to CameraInfo's calibration, in the paper's convention; corner
values in px (``r_ideal - r_dist`` at the image corner, + = barrel).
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

    @property
    def kappa1(self) -> float:
        return self.coefficients[0]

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
    Publish the adjustment ``refined`` when it is trusted and more precise than ``trends``.

    ``refined`` is a :class:`~radist_ros.core.window.RefinedEstimate` or None (not run, or too
    few tie points); the reason says which rule decided.
    """
    trend_std = abs(trends.corner_distortion_std_px)
    if refined is not None and refined.trusted and \
            refined.corner_distortion_std_px < trend_std:
        return Published(
            'adjustment', f'the adjustment is trusted and more precise at the corner '
            f'({refined.corner_distortion_std_px:.2f} px against the trends\' '
            f'{trend_std:.2f} px)', refined.method, refined.model,
            tuple(float(c) for c in refined.coefficients), refined.corner_distortion_px,
            refined.corner_distortion_std_px, refined_detected(refined, params))
    why = 'no adjustment' if refined is None else \
        'the adjustment is not trusted' if not refined.trusted else \
        (f'the trends are more precise at the corner ({trend_std:.2f} px against the '
         f'adjustment\'s {refined.corner_distortion_std_px:.2f} px)')
    return Published('trends', why, trends.method, 'kappa1', (float(trends.kappa1),),
                     trends.corner_distortion_px, trend_std, bool(trends.detected))
