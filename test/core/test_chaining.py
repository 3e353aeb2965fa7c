"""Continuous relative orientation: chaining pairs and carrying the scale through tie points."""

import numpy as np
import pytest
from conftest import TOL

from radist_ros.core.chaining import MIN_TIE_POINTS, StripState, chain, scale_transfer
from radist_ros.core.conventions import (
    phi_omega_kappa_from_rotation,
    rotation_from_phi_omega_kappa,
)
from radist_ros.core.records import PairData, RelativeOrientation
from radist_ros.core.refinement import orient_pair


def pair_with(ro=None, idx_left=(), idx_right=(), depth_left=(), depth_right=()):
    empty = np.zeros((0, 2))
    return PairData(1, 0, 1, empty, empty, np.array(idx_left, int), np.array(idx_right, int),
                    None, ro=ro, depth_left=np.array(depth_left, float),
                    depth_right=np.array(depth_right, float))


def ro_of(by, bz, phi, omega, kappa, bx=0.2):
    return RelativeOrientation(bx, by, bz, phi, omega, kappa, 100, 0.1, 1e-4, 1e-4, True)


def test_scale_transfer_is_the_median_depth_ratio_of_tie_points():
    ids = np.arange(10)
    previous = pair_with(idx_right=ids, depth_right=np.full(10, 3.0))
    current = pair_with(idx_left=ids[::-1], depth_left=np.full(10, 1.5))
    assert scale_transfer(previous, current) == pytest.approx(2.0)
    few = pair_with(idx_left=ids[:MIN_TIE_POINTS - 1], depth_left=np.ones(MIN_TIE_POINTS - 1))
    assert scale_transfer(previous, few) is None
    behind = pair_with(idx_left=ids, depth_left=-np.ones(10))  # no tie point in front
    assert scale_transfer(previous, behind) is None


def test_strip_state_composes_bases_and_rotations():
    """C_(n+1) = C_n + s R_n B and R_(n+1) = R_n R_pair, against the closed form of two pairs."""
    a = ro_of(0.01, -0.02, 0.03, -0.01, 0.02)
    b = ro_of(-0.01, 0.01, -0.02, 0.02, -0.03, bx=0.25)
    state = StripState.start()
    first, second = pair_with(ro=a), pair_with(ro=b)
    second.scale = 2.0
    state.advance(first)
    state.advance(second)
    r_a = rotation_from_phi_omega_kappa(a.phi_rad, a.omega_rad, a.kappa_rad)
    r_b = rotation_from_phi_omega_kappa(b.phi_rad, b.omega_rad, b.kappa_rad)
    expected = np.array([a.bx, a.by, a.bz]) + 2.0 * r_a @ np.array([b.bx, b.by, b.bz])
    assert np.allclose(state.centre, expected, atol=TOL['geometry'])
    assert np.allclose(state.rotation, r_a @ r_b, atol=TOL['geometry'])
    rows = chain([first, second])
    assert rows.shape == (3, 6) and not rows[0].any()  # the first image is the origin
    assert rows[2, :3] == pytest.approx(expected)
    assert rows[2, 3:] == pytest.approx(phi_omega_kappa_from_rotation(r_a @ r_b))


def test_chained_exact_strip_recovers_the_camera_path():
    """
    Three cameras of a level strip, spaced 1 : 1.5, slightly rotated, over rough ground.

    Oriented pair by pair and chained, the cumulative baseline keeps the true spacing (scale
    transferred through the tie points) and the rotation the true one.
    """
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.5, 0.0, 0.0]])
    rotations = [rotation_from_phi_omega_kappa(*angles) for angles in
                 ([0.0, 0.0, 0.0], [0.004, -0.003, 0.006], [-0.002, 0.005, 0.003])]
    ground = np.column_stack([rng.uniform(-0.3, 0.9, 600), rng.uniform(-0.4, 0.4, 600),
                              -1.0 + rng.uniform(-0.05, 0.05, 600)])
    views = []
    for centre, rot in zip(centres, rotations, strict=True):
        local = (ground - centre) @ rot
        views.append(local[:, :2] / -local[:, 2:3])
    pairs = []
    for j in range(2):
        seen = np.flatnonzero(np.all(np.abs(views[j]) < 0.5, axis=1)
                              & np.all(np.abs(views[j + 1]) < 0.5, axis=1))
        pair = PairData(1, j, j + 1, views[j][seen], views[j + 1][seen], seen, seen, None)
        orient_pair(pair, 0.0, 1000.0, 1.0)
        if pairs:
            pair.scale = pairs[-1].scale * scale_transfer(pairs[-1], pair)
        pairs.append(pair)
    rows = chain(pairs)
    assert rows[2, 0] / rows[1, 0] == pytest.approx(0.5 / 0.2, rel=TOL['scale_transfer_rel'])
    true_relative = rotations[0].T @ rotations[2]
    assert rows[2, 3:] == pytest.approx(phi_omega_kappa_from_rotation(true_relative),
                                        abs=TOL['orientation_exact'])
