"""Where a bag lies (``radist_ros/offline/sources.py``): fingerprints and local copies."""

import json

import pytest

from radist_ros.core.params import make_params
from radist_ros.offline.sources import fingerprint, is_url, local_bag, source_name

TOPICS = [None, None, None]


def _bag(tmp_path):
    bag = tmp_path / 'flight'
    bag.mkdir()
    (bag / 'flight_0.mcap').write_bytes(b'x' * 100)
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    return bag


def test_a_fingerprint_survives_json_and_changes_with_the_bag_or_the_parameters(tmp_path):
    bag, params = _bag(tmp_path), make_params()
    first = fingerprint(bag, params, TOPICS, None)
    assert json.loads(json.dumps(first)) == first
    assert first['size_bytes'] == 100 + len('rosbag2_bagfile_information: {}\n')
    assert fingerprint(bag, params, TOPICS, None) == first
    assert fingerprint(bag, make_params({'target_overlap': 0.6}), TOPICS, None) != first
    assert fingerprint(bag, params, TOPICS, 'results') != first
    (bag / 'flight_0.mcap').write_bytes(b'y' * 101)
    assert fingerprint(bag, params, TOPICS, None) != first


def test_a_missing_bag_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError, match='no such bag'):
        fingerprint(tmp_path / 'absent', make_params(), TOPICS, None)


def test_a_url_is_copied_with_its_side_tables_and_removed_after(tmp_path):
    bag = _bag(tmp_path)
    (tmp_path / 'flight.truth.json').write_text('{"kappa1": 0.01}')
    url = bag.as_uri()
    assert is_url(url) and not is_url(bag) and source_name(url) == source_name(bag) == 'flight'
    assert fingerprint(url, make_params(), TOPICS, None)['size_bytes'] == \
        fingerprint(bag, make_params(), TOPICS, None)['size_bytes']
    with local_bag(url) as local:
        assert local != bag and local.name == 'flight'
        assert (local / 'flight_0.mcap').read_bytes() == b'x' * 100
        assert (local.parent / 'flight.truth.json').read_text() == '{"kappa1": 0.01}'
    assert not local.exists()
    with local_bag(bag) as same:
        assert same == bag
