"""
kappa1 from a continuous relative orientation computed elsewhere (Duan Table I layout).

One row per image: ``image, bx, by, bz, phi, omega, kappa``, cumulative against the first image
(which is all zero), lengths in the table's units, angles in radians. For every n the paper's
eq. (11) gives kappa1 from ``(b_z)_n`` and from ``(phi)_n`` with the stated ``f`` and ``b``; the
detection verdict applies the monitor's trend test to the per-pair phi increments.
"""

import csv
from pathlib import Path

import numpy as np

from ..core.estimation import TrendFit, detection_test, endpoint_kappa1, fit_kappa1_phi
from ..core.params import Params
from ..core.records import PairObservation

COLUMNS = ('image', 'bx', 'by', 'bz', 'phi', 'omega', 'kappa')


class TableError(ValueError):
    """A table that does not have the expected layout."""


def read_table(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Image names and an (N, 6) array of bx, by, bz, phi, omega, kappa."""
    try:
        with open(path, newline='') as f:
            rows = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith('#')]
    except OSError as err:
        raise TableError(f'cannot read {path}: {err.strerror}') from err
    if not rows:
        raise TableError(f'{path} is empty')
    header = [c.strip().lower() for c in rows[0]]
    if header[:7] != list(COLUMNS):
        raise TableError(f'{path}: header must be {",".join(COLUMNS)}, got {",".join(header)}')
    names, values = [], []
    for line, row in enumerate(rows[1:], start=2):
        try:
            values.append([float(v) for v in row[1:7]])
        except ValueError:
            raise TableError(f'{path} line {line}: not numbers: {row}') from None
        if len(values[-1]) != 6 or not np.all(np.isfinite(values[-1])):
            raise TableError(f'{path} line {line}: needs 6 finite numbers, got {row[1:]}')
        names.append(row[0].strip())
    if len(values) < 2:
        raise TableError(f'{path}: needs at least two images')
    return names, np.array(values)


def table_estimates(table: np.ndarray, focal: float, baseline: float, params: Params,
                    corner_radius: float | None = None, pixel_size: float | None = None
                    ) -> list[dict]:
    """
    For n = 2..N: kappa1 from (b_z)_n and (phi)_n (eq. 11) and the detection verdict.

    The corner-size criterion is applied only when ``corner_radius`` (table units) and
    ``pixel_size`` (table units per pixel) are given.
    """
    out = []
    phi_increments = np.diff(table[:, 3])
    sigma = np.radians(params.straight_flight_sigma_deg)
    for n in range(2, len(table) + 1):
        steps = n - 1
        kappa_phi, kappa_bz = endpoint_kappa1(table[n - 1, 3], table[n - 1, 2], steps, focal,
                                              baseline)
        pairs = [PairObservation(1, focal * baseline, phi, 0.0, 0.0, 0.0, 0.0, 0.0)
                 for phi in phi_increments[:steps]]
        phi_fit = fit_kappa1_phi(pairs, sigma, use_reference=False)
        bz_fit = TrendFit(kappa_bz, float('nan'), float('nan'), float('nan'), steps - 1)
        use_corner = corner_radius is not None and pixel_size is not None
        corner_px = phi_fit.kappa1 * corner_radius**3 / pixel_size if use_corner else np.inf
        test = detection_test(phi_fit, phi_fit, bz_fit, corner_px, params.detect_p_value,
                              params.detect_min_r2, params.detect_min_corner_px if use_corner
                              else 0.0, params.detect_min_pairs, steps)
        out.append({'n': n, 'kappa1_bz': kappa_bz, 'kappa1_phi': kappa_phi,
                    'detected': test.passed, 'p_value': test.p_value,
                    'trend_r2': test.trend_r2, 'failed': test.failed})
    return out
