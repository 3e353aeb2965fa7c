"""Salvage of cut-off recordings, in-process: what is read, where it stops, what it says."""

import sqlite3

import pytest

from radist_ros.bags import io as bagio
from radist_ros.bags.salvage import SalvageReader, can_salvage, open_salvage
from radist_ros.offline.simulate import write_flight_bag


@pytest.fixture(scope='module', params=['mcap', 'sqlite3'])
def cut_bag(request, tmp_path_factory, small_flight):
    """(bag folder, messages written, messages left in the first 60 % of the storage file)."""
    storage = request.param
    bag = write_flight_bag(small_flight, tmp_path_factory.mktemp(storage) / 'bag', storage)
    reader = bagio.open_reader([bag])
    total = sum(c.msgcount for c in reader.connections)
    reader.close()
    db = next(bag.glob('*.mcap' if storage == 'mcap' else '*.db3'))
    data = db.read_bytes()
    db.write_bytes(data[:int(len(data) * 0.6)])
    return bag, total, storage


def test_rosbags_refuses_the_cut_file_and_salvage_reads_up_to_the_damage(cut_bag):
    bag, total, storage = cut_bag
    with pytest.raises(bagio.BagError, match='cannot open bag'):
        bagio.open_reader([bag])
    reader = open_salvage(bag, 'rosbags refused it')
    try:
        assert reader.damage  # where reading stopped, e.g. an incomplete record
        counted = sum(c.msgcount for c in reader.connections)
        assert 0 < counted < total
        topics = bagio.find_topics(reader)
        assert topics.image == '/camera/image_raw' and topics.camera_info
        stamps, read = [], 0
        with pytest.raises(bagio.BagError):
            for connection, stamp, raw in reader.messages():
                reader.deserialize(raw, connection.msgtype)  # every message before is whole
                stamps.append(stamp)
                read += 1
        assert read == counted  # in file order, as recorded, up to the damage
        assert reader.start_time == min(stamps) and reader.end_time == max(stamps) + 1
    finally:
        reader.close()


def test_a_complete_storage_file_without_metadata_reads_whole(tmp_path, small_flight):
    bag = write_flight_bag(small_flight, tmp_path / 'bag')
    (bag / 'metadata.yaml').unlink()
    reader = SalvageReader(bag)
    try:
        assert reader.damage == '' and len(list(reader.messages())) == sum(
            c.msgcount for c in reader.connections)
    finally:
        reader.close()


def test_what_cannot_be_salvaged_says_why(tmp_path):
    not_sqlite = tmp_path / 'x.db3'
    not_sqlite.write_bytes(b'garbage' * 20)
    with pytest.raises(bagio.BagError, match='open failed; salvage: .*not an sqlite3 file'):
        open_salvage(not_sqlite, 'open failed')
    empty = tmp_path / 'empty.db3'
    sqlite3.connect(empty).close()
    assert can_salvage(empty) and not can_salvage(tmp_path / 'notes.txt')
    with pytest.raises(bagio.BagError, match='open failed'):
        open_salvage(tmp_path / 'notes.txt', 'open failed')
    folder = tmp_path / 'two'
    folder.mkdir()
    for name in ('a.mcap', 'b.mcap'):
        (folder / name).write_bytes(b'')
    with pytest.raises(bagio.BagError, match='no single .mcap or .db3'):
        SalvageReader(folder)
