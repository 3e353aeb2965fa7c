"""The parameter table: the config file, ranges and choices, parameter files."""

import pytest
from conftest import ROOT

from radist_ros.core.params import SPECS, ParamsError, load_params_file, make_params

CONFIG = ROOT / 'config' / 'monitor.yaml'


def test_config_file_holds_every_parameter_at_its_default():
    params = load_params_file(CONFIG)
    assert params == make_params()
    text = CONFIG.read_text()
    assert all(f'    {name}:' in text for name in SPECS)


@pytest.mark.parametrize('override,message', [
    ({'max_tilt_deg': 99.0}, 'must be in'), ({'feature_method': 'surf'}, 'one of'),
    ({'window_pairs': 2.5}, 'must be like'), ({'nope': 1}, 'unknown parameter'),
    ({'min_overlap': 0.8}, 'below target_overlap'), ({'feature_scale': 0.05}, 'method default')])
def test_bad_parameters_are_refused(override, message):
    with pytest.raises(ParamsError, match=message):
        make_params(override)


def test_params_file_errors(tmp_path):
    with pytest.raises(ParamsError, match='cannot read'):
        load_params_file(tmp_path / 'missing.yaml')
    (tmp_path / 'p.yaml').write_text('other_node:\n  ros__parameters: {}\n')
    with pytest.raises(ParamsError, match='no ros__parameters'):
        load_params_file(tmp_path / 'p.yaml')
