"""
kappa1 from a continuous relative orientation table.

The paper's Table I -> Table II, and tables that are not right.
"""

import json

import numpy as np
import pytest
from conftest import ROOT, TOL

from radist_ros.cli import main
from radist_ros.core.params import make_params
from radist_ros.offline.table import TableError, read_table, table_estimates

TABLE1 = ROOT / 'test' / 'data' / 'duan_table1.csv'
# Duan et al. 2017, Table II: kappa1 from (b_z)_n and from (phi)_n, n = 2..9
TABLE2 = [(5.9700e-5, 7.9818e-5), (1.8475e-5, 6.5771e-5), (1.9189e-5, 7.1478e-5),
          (3.7331e-5, 6.7929e-5), (3.7228e-5, 6.3782e-5), (4.1564e-5, 6.5436e-5),
          (4.0325e-5, 6.0846e-5), (4.0581e-5, 6.1853e-5)]


def test_from_orientation_reproduces_table2(capsys):
    assert main(['from-orientation', str(TABLE1), '--focal', '1', '--baseline', '100',
                 '--json']) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r['n'] for r in rows] == list(range(2, 10))
    for row, (bz, phi) in zip(rows, TABLE2, strict=True):
        # 4 significant digits agree (the table prints 5, rounded half up)
        assert f'{row["kappa1_bz"]:.3e}' == f'{bz:.3e}'
        assert f'{row["kappa1_phi"]:.3e}' == f'{phi:.3e}'
        assert row['kappa1_bz'] == pytest.approx(bz, rel=TOL['table2_rel'])
        assert row['kappa1_phi'] == pytest.approx(phi, rel=TOL['table2_rel'])
    # the paper finds distortion in this strip; our trend test agrees once enough pairs exist
    assert rows[-1]['detected'] is True
    assert rows[0]['detected'] is False  # one pair is no trend


def test_from_orientation_bad_table_is_one_line(tmp_path, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('image,bx,by\n1,0,0\n')
    assert main(['from-orientation', str(bad), '--focal', '1', '--baseline', '1']) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'header must be' in err


@pytest.mark.parametrize('text,message', [
    ('', 'is empty'),
    ('image,bx,by,bz,phi,omega,kappa\n1,0,0,0,0,0,0\n', 'at least two images'),
    ('image,bx,by,bz,phi,omega,kappa\n1,0,0,0,0,0,0\n2,a,0,0,0,0,0\n', 'line 3: not numbers'),
    ('image,bx,by,bz,phi,omega,kappa\n1,0,0,0,0,0,0\n2,1,0,0,nan,0,0\n', '6 finite numbers'),
])
def test_bad_tables_say_where(tmp_path, text, message):
    path = tmp_path / 't.csv'
    path.write_text(text)
    with pytest.raises(TableError, match=message):
        read_table(path)
    with pytest.raises(TableError, match='cannot read'):
        read_table(tmp_path / 'missing.csv')


def test_comments_are_skipped_and_names_kept(tmp_path):
    path = tmp_path / 't.csv'
    path.write_text('# from another package\nimage,bx,by,bz,phi,omega,kappa\n'
                    'a,0,0,0,0,0,0\nb,100,0,-1,-0.02,0,0\n')
    names, table = read_table(path)
    assert names == ['a', 'b'] and table.shape == (2, 6) and table[1, 3] == -0.02


def test_corner_criterion_applies_only_with_the_pixel_geometry():
    """
    Apply the corner criterion only with the pixel geometry.

    A clean linear phi trend (0.02 rad per pair, far above the 0.2 deg straight-flight
    sigma) of a kappa1 whose corner shift is 1 px: detected without the corner criterion, not
    with it (1 px < detect_min_corner_px).
    """
    kappa1, b, n = 1e-4, 100.0, 9
    phi = -2 * b * kappa1 * np.arange(n)
    table = np.column_stack([b * np.arange(n), np.zeros(n), -b**2 * kappa1 * np.arange(n)**2,
                             phi, np.zeros(n), np.zeros(n)])
    table[:, 3] += np.random.default_rng(0).normal(0, 1e-4, n)  # a scatter to test against
    rows = table_estimates(table, 1.0, b, make_params())
    assert rows[-1]['detected'] is True
    # corner radius 21.5 table units, 1 unit per px: kappa1 r^3 = 0.99 px at the corner
    rows = table_estimates(table, 1.0, b, make_params(), corner_radius=21.5, pixel_size=1.0)
    assert rows[-1]['detected'] is False and any('corner' in f for f in rows[-1]['failed'])
