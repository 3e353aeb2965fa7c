"""
Lens distortion models behind one interface: distort, undistort, fit, convert.

Every model maps between *distorted* points (as imaged) and *ideal* points (pinhole), both in
normalized coordinates about the principal point (``x = (u - cx) / fx``, OpenCV's frame: x
right, y down; r the radius). Two families, by which direction has the closed form:

- **forward** models give the distorted point from the ideal one (OpenCV, ROS CameraInfo):
  :class:`Polynomial` (Brown-Conrady, ``plumb_bob``: ``x_d = x_i (1 + k1 r^2 + k2 r^4 + k3
  r^6) + tangential(p1, p2)``, r ideal) and :class:`Rational` (``rational_polynomial``: the
  radial factor ``(1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)``);
- **inverse** models give the ideal point from the distorted one: :class:`Kappa` (Duan et al.
  2017 eq. 2, the monitor's own: ``x_i = x_d (1 + kappa1 r^2 + kappa2 r^4)``, r distorted),
  :class:`Division` (Fitzgibbon 2001 with one coefficient, Wang et al. 2009 with two: ``x_i =
  x_d / (1 + l1 r^2 + l2 r^4)``) and :class:`Hyperbolic` (Ikokou & Smit: ``r_i = r_d exp(k1
  r^2 + k2 r^4)``, fitted log-linearly, their eq. 23).

The other direction is solved by Newton's method on each point (2x2 Jacobian by central
differences), to ``CONVERGED_NORM`` (1e-12, a nanopixel at f = 1000 px); points that do not
converge (past the fold of a model that is not monotonic out there) raise
:class:`DistortionError` naming how many and where. Every model also fits itself to pairs of
distorted and ideal points (linear least squares, the hyperbolic model on the logarithm of the
radius ratio), so :func:`convert` turns any model into any other over an image and states the
fit's residual in pixels.
"""

from dataclasses import astuple, dataclass, fields

import numpy as np

CONVERGED_NORM = 1e-12  # |model(x) - target|, normalized units
MAX_NEWTON_STEPS = 50
DERIVATIVE_STEP = 1e-7  # central differences of the 2x2 Jacobian, normalized units


class DistortionError(ValueError):
    """A model that cannot be applied: no convergence, or a form it does not have."""


def _as_points(points) -> np.ndarray:
    points = np.asarray(points, float)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f'points must be (N, 2), got {points.shape}')
    return points


def _jacobian(apply, x: np.ndarray) -> np.ndarray:
    """Per point, the 2x2 Jacobian of ``apply`` at ``x`` (central differences)."""
    jac = np.empty((len(x), 2, 2))
    for k in range(2):
        step = np.zeros(2)
        step[k] = DERIVATIVE_STEP
        jac[:, :, k] = (apply(x + step) - apply(x - step)) / (2 * DERIVATIVE_STEP)
    return jac


def _newton(apply, target: np.ndarray, start: np.ndarray, what: str) -> np.ndarray:
    """
    Solve ``apply(x) = target`` point by point, from ``start``.

    A solution counts only where the model is still a lens there: the mapping keeps its
    orientation (positive Jacobian determinant) and the point stays on its side of the centre
    (past a fold, a radial polynomial has further roots on the far side).
    """
    x = start.copy()
    for _ in range(MAX_NEWTON_STEPS):
        error = apply(x) - target
        if np.all(np.abs(error) < CONVERGED_NORM):
            break
        jac = _jacobian(apply, x)
        det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
        safe = np.abs(det) > 1e-12
        dx = np.zeros_like(x)
        dx[safe, 0] = (jac[safe, 1, 1] * error[safe, 0] - jac[safe, 0, 1] * error[safe, 1]) \
            / det[safe]
        dx[safe, 1] = (jac[safe, 0, 0] * error[safe, 1] - jac[safe, 1, 0] * error[safe, 0]) \
            / det[safe]
        x = x - dx
    with np.errstate(invalid='ignore'):
        jac = _jacobian(apply, x)
        det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
        solved = np.all(np.abs(apply(x) - target) < CONVERGED_NORM, axis=1)
        bad = ~solved | ~(det > 0) | (np.sum(x * target, axis=1) < 0)
    if bad.any():
        radius = np.linalg.norm(target[bad], axis=1)
        raise DistortionError(
            f'{what} did not converge for {int(bad.sum())} of {len(x)} points (radius '
            f'{radius.min():.3g} to {radius.max():.3g}, normalized): the model is not '
            'invertible out there')
    return x


def _r2(points: np.ndarray) -> np.ndarray:
    return np.sum(points**2, axis=1)


@dataclass(frozen=True)
class _Model:
    """Shared behaviour; a subclass gives its closed-form direction and its linear fit."""

    forward = True  # closed form from ideal to distorted (else from distorted to ideal)

    @property
    def params(self) -> np.ndarray:
        return np.array(astuple(self), float)

    @property
    def radial(self) -> bool:
        """Tell whether the model is symmetric about the principal point (no tangential terms)."""
        return getattr(self, 'p1', 0.0) == 0.0 and getattr(self, 'p2', 0.0) == 0.0

    def distort(self, points_ideal_norm) -> np.ndarray:
        """Map ideal points (N, 2, normalized) to where the lens images them."""
        ideal = _as_points(points_ideal_norm)
        if self.forward:
            return self._closed(ideal)
        return _newton(self._closed, ideal, ideal, f'{type(self).__name__}.distort')

    def undistort(self, points_dist_norm) -> np.ndarray:
        """Map imaged points (N, 2, normalized) to their ideal, pinhole positions."""
        dist = _as_points(points_dist_norm)
        if not self.forward:
            return self._closed(dist)
        return _newton(self._closed, dist, dist, f'{type(self).__name__}.undistort')

    def _closed(self, points: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def fit(cls, points_dist_norm, points_ideal_norm, **fixed) -> '_Model':
        """Fit the coefficients (those not given in ``fixed``) to pairs of points."""
        dist, ideal = _as_points(points_dist_norm), _as_points(points_ideal_norm)
        names = [f.name for f in fields(cls)]
        columns, rhs = cls._design(dist, ideal)
        free = [i for i, n in enumerate(names) if n not in fixed]
        for i, n in enumerate(names):
            if n in fixed:
                rhs = rhs - columns[:, i] * fixed[n]
        solution, *_ = np.linalg.lstsq(columns[:, free], rhs, rcond=None)
        values = dict(fixed)
        values.update({names[i]: float(v) for i, v in zip(free, solution)})
        return cls(**values)

    @staticmethod
    def _design(dist: np.ndarray, ideal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


def _tangential(points: np.ndarray, r2: np.ndarray, p1: float, p2: float) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    return np.column_stack([2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                            p1 * (r2 + 2 * y * y) + 2 * p2 * x * y])


def _tangential_columns(ideal: np.ndarray, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return d(tangential)/d(p1, p2), the x rows then the y rows, as the fits stack them."""
    x, y = ideal[:, 0], ideal[:, 1]
    p1 = np.concatenate([2 * x * y, r2 + 2 * y * y])
    p2 = np.concatenate([r2 + 2 * x * x, 2 * x * y])
    return p1, p2


@dataclass(frozen=True)
class Polynomial(_Model):
    """Brown-Conrady as OpenCV and ROS ``plumb_bob`` have it (forward, r of the ideal point)."""

    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    def _closed(self, ideal):
        r2 = _r2(ideal)
        radial = 1 + self.k1 * r2 + self.k2 * r2**2 + self.k3 * r2**3
        return ideal * radial[:, None] + _tangential(ideal, r2, self.p1, self.p2)

    @staticmethod
    def _design(dist, ideal):
        r2 = _r2(ideal)
        stacked = np.concatenate([ideal[:, 0], ideal[:, 1]])
        r2s = np.concatenate([r2, r2])
        p1, p2 = _tangential_columns(ideal, r2)
        columns = np.column_stack([stacked * r2s, stacked * r2s**2, stacked * r2s**3, p1, p2])
        return columns, np.concatenate([dist[:, 0], dist[:, 1]]) - stacked

    def opencv(self) -> np.ndarray:
        """Return the D of OpenCV and CameraInfo ``plumb_bob``: (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])


@dataclass(frozen=True)
class Rational(_Model):
    """OpenCV's rational model, ROS ``rational_polynomial`` (forward, r of the ideal point)."""

    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    k4: float = 0.0
    k5: float = 0.0
    k6: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    def _closed(self, ideal):
        r2 = _r2(ideal)
        radial = (1 + self.k1 * r2 + self.k2 * r2**2 + self.k3 * r2**3) / \
            (1 + self.k4 * r2 + self.k5 * r2**2 + self.k6 * r2**3)
        return ideal * radial[:, None] + _tangential(ideal, r2, self.p1, self.p2)

    @staticmethod
    def _design(dist, ideal):
        # x_d D(r) = x_i N(r) + t D(r), linearised as x_d D(r) = x_i N(r) + t (the tangential
        # part is a small correction): algebraic, exact for exact data without tangential terms
        r2 = _r2(ideal)
        xi = np.concatenate([ideal[:, 0], ideal[:, 1]])
        xd = np.concatenate([dist[:, 0], dist[:, 1]])
        r2s = np.concatenate([r2, r2])
        p1, p2 = _tangential_columns(ideal, r2)
        columns = np.column_stack([xi * r2s, xi * r2s**2, xi * r2s**3, -xd * r2s,
                                   -xd * r2s**2, -xd * r2s**3, p1, p2])
        return columns, xd - xi

    def opencv(self) -> np.ndarray:
        """Return the D of OpenCV (8 values) and CameraInfo ``rational_polynomial``."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3, self.k4, self.k5,
                         self.k6])


@dataclass(frozen=True)
class _InverseRadial(_Model):
    """An inverse radial model: ``x_i = x_d s(r_d)``, ``s`` and its derivative by :meth:`scale`."""

    forward = False

    def _closed(self, dist):
        return dist * self.scale(_r2(dist))[0][:, None]

    def scale(self, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


@dataclass(frozen=True)
class Kappa(_InverseRadial):
    """The paper's correction model, Duan eq. (2) (inverse, r of the distorted point)."""

    kappa1: float = 0.0
    kappa2: float = 0.0

    def scale(self, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``r_i / r_d`` and ``d r_i / d r_d`` at distorted squared radii ``r2``."""
        return (1 + self.kappa1 * r2 + self.kappa2 * r2**2,
                1 + 3 * self.kappa1 * r2 + 5 * self.kappa2 * r2**2)

    @staticmethod
    def _design(dist, ideal):
        r2 = np.concatenate([_r2(dist)] * 2)
        xd = np.concatenate([dist[:, 0], dist[:, 1]])
        return np.column_stack([xd * r2, xd * r2**2]), \
            np.concatenate([ideal[:, 0], ideal[:, 1]]) - xd


@dataclass(frozen=True)
class Division(_InverseRadial):
    """Fitzgibbon's division model (``l2 = 0``), Wang et al.'s with two (inverse, r distorted)."""

    l1: float = 0.0
    l2: float = 0.0

    def scale(self, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``r_i / r_d`` and ``d r_i / d r_d`` at distorted squared radii ``r2``."""
        denominator = 1 + self.l1 * r2 + self.l2 * r2**2
        return 1 / denominator, (1 - self.l1 * r2 - 3 * self.l2 * r2**2) / denominator**2

    @staticmethod
    def _design(dist, ideal):
        # x_d = x_i (1 + l1 r^2 + l2 r^4): linear in (l1, l2) given both points
        r2 = np.concatenate([_r2(dist)] * 2)
        xi = np.concatenate([ideal[:, 0], ideal[:, 1]])
        return np.column_stack([xi * r2, xi * r2**2]), \
            np.concatenate([dist[:, 0], dist[:, 1]]) - xi


@dataclass(frozen=True)
class Hyperbolic(_InverseRadial):
    """Ikokou & Smit's hyperbolic model, ``r_i = r_d exp(k1 r^2 + k2 r^4)`` (r distorted)."""

    k1: float = 0.0
    k2: float = 0.0

    def scale(self, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``r_i / r_d`` and ``d r_i / d r_d`` at distorted squared radii ``r2``."""
        factor = np.exp(self.k1 * r2 + self.k2 * r2**2)
        return factor, factor * (1 + 2 * self.k1 * r2 + 4 * self.k2 * r2**2)

    @staticmethod
    def _design(dist, ideal):
        # eq. (23): ln(r_i / r_d) = k1 r_d^2 + k2 r_d^4, over the points off the centre
        r_d, r_i = np.linalg.norm(dist, axis=1), np.linalg.norm(ideal, axis=1)
        off = (r_d > 1e-9) & (r_i > 1e-9)
        r2 = r_d[off]**2
        return np.column_stack([r2, r2**2]), np.log(r_i[off] / r_d[off])


@dataclass(frozen=True)
class Then:
    """
    Two corrections in a row: ``first`` corrects the image, ``then`` what ``first`` left.

    A CameraInfo calibration and the monitor's residual kappa1 estimated on points it had
    corrected are such a pair; :func:`convert` expresses the two as one model.
    """

    first: _Model
    then: _Model

    @property
    def radial(self) -> bool:
        """Tell whether both corrections are symmetric about the principal point."""
        return self.first.radial and self.then.radial

    def undistort(self, points_dist_norm) -> np.ndarray:
        """Map imaged points to ideal ones through both corrections."""
        return self.then.undistort(self.first.undistort(points_dist_norm))

    def distort(self, points_ideal_norm) -> np.ndarray:
        """Map ideal points to where the two lenses image them."""
        return self.first.distort(self.then.distort(points_ideal_norm))


MODELS = {'polynomial': Polynomial, 'rational': Rational, 'kappa': Kappa,
          'division': Division, 'hyperbolic': Hyperbolic}


def image_grid_norm(width: int, height: int, K: np.ndarray, grid: int = 41) -> np.ndarray:
    """Return a regular ``grid`` x ``grid`` lattice of pixels over the image, normalized."""
    u = np.linspace(0, width - 1, grid)
    v = np.linspace(0, height - 1, grid)
    px = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    return (px - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])


@dataclass(frozen=True)
class Conversion:
    """A model fitted to another over an image, and how far apart they stay (px)."""

    model: _Model
    rms_px: float
    max_px: float


def convert(model: _Model | Then, target: type, width: int, height: int, K: np.ndarray,
            grid: int = 41, **fixed) -> Conversion:
    """
    Fit the ``target`` model class to ``model`` over the image.

    Both are compared on a lattice of distorted pixels covering the image: the residual is the
    distance between the ideal points the two models give, in pixels (``fx``). ``fixed``
    holds target coefficients that are not fitted (e.g. ``p1=0``).
    """
    dist = image_grid_norm(width, height, K, grid)
    ideal = model.undistort(dist)
    fitted = target.fit(dist, ideal, **fixed)
    error = np.linalg.norm(fitted.undistort(dist) - ideal, axis=1) * K[0, 0]
    return Conversion(fitted, float(np.sqrt(np.mean(error**2))), float(np.max(error)))


def from_camera_info(distortion_model: str, d) -> Polynomial | Rational:
    """Read CameraInfo's ``distortion_model`` and ``d`` (empty d: no distortion)."""
    d = np.asarray(d, float)
    if distortion_model == 'plumb_bob' or (distortion_model == '' and len(d) == 0):
        values = np.zeros(5)
        values[:len(d)] = d[:5]
        k1, k2, p1, p2, k3 = values
        return Polynomial(k1, k2, k3, p1, p2)
    if distortion_model == 'rational_polynomial':
        values = np.zeros(8)
        values[:len(d)] = d[:8]
        k1, k2, p1, p2, k3, k4, k5, k6 = values
        return Rational(k1, k2, k3, k4, k5, k6, p1, p2)
    raise DistortionError(f'CameraInfo distortion_model {distortion_model!r} is not a '
                          'radial-tangential one (plumb_bob, rational_polynomial)')


def to_camera_info(model: _Model | Then, width: int, height: int, K: np.ndarray,
                   plumb_bob_px: float = 0.05,
                   grid: int = 21) -> tuple[str, np.ndarray, Conversion]:
    """
    Express ``model`` in the form CameraInfo carries: (distortion_model, d, the fit).

    ``plumb_bob`` when its five coefficients stay within ``plumb_bob_px`` of the model over
    the image (every ROS consumer reads it), else ``rational_polynomial`` (eight), the richer
    form, whichever of the two fits better. A radial model keeps p1 = p2 = 0. The lattice is
    ``grid`` x ``grid`` pixels (21: a few milliseconds, as the node publishes it with every
    estimate).
    """
    fixed = {'p1': 0.0, 'p2': 0.0} if model.radial else {}
    plumb = convert(model, Polynomial, width, height, K, grid, **fixed)
    if plumb.max_px <= plumb_bob_px:
        return 'plumb_bob', plumb.model.opencv(), plumb
    rational = convert(model, Rational, width, height, K, grid, **fixed)
    if rational.max_px < plumb.max_px:
        return 'rational_polynomial', rational.model.opencv(), rational
    return 'plumb_bob', plumb.model.opencv(), plumb
