"""
Read what survives of a damaged rosbag2: a recording cut off by a flat battery or a crash.

rosbags refuses such files at open (an mcap without its footer, an sqlite3 file shorter than
its header says), yet everything before the damage is intact. :func:`open_salvage` reads it
with the storage formats' own sequential readers, in file order (which is recording order):

- mcap: the ``mcap`` library's :class:`~mcap.stream_reader.StreamReader`, which needs no
  footer or summary, up to the first incomplete record;
- sqlite3: a copy whose header page count is set to the pages actually present (SQLite then
  opens it), read row by row in insertion order up to the first missing page.

No ``metadata.yaml`` is needed (the recorder writes it last). Messages are CDR, deserialized
with the Jazzy typestore. The reader mimics the parts of rosbags' AnyReader that
:mod:`radist_ros.bags.io` uses.
"""

import shutil
import sqlite3
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .io import BagError, ros2_typestore

SUFFIXES = ('.mcap', '.db3')


@dataclass
class SalvageConnection:
    """One topic of a damaged bag (``msgcount`` = messages readable before the damage)."""

    id: int
    topic: str
    msgtype: str
    msgcount: int = 0


class _McapFile:
    def __init__(self, path: Path):
        self.path = path

    def records(self):
        """
        (channel id, topic, msgtype, log_time_ns, data) up to the damage.

        The damage as the second element of a final ``(None, reason)``.
        """
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader

        schemas, channels = {}, {}
        try:
            with open(self.path, 'rb') as f:
                for record in StreamReader(f).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record.name
                    elif isinstance(record, Channel):
                        channels[record.id] = (record.topic, schemas.get(record.schema_id, ''))
                    elif isinstance(record, Message) and record.channel_id in channels:
                        topic, msgtype = channels[record.channel_id]
                        yield record.channel_id, topic, msgtype, record.log_time, record.data
        except Exception as err:  # EndOfFile, bad record, bad magic: the damage point
            yield None, f'{type(err).__name__} {err}'.strip()


class _SqliteFile:
    def __init__(self, path: Path, workdir: Path):
        with open(path, 'rb') as f:
            header = f.read(100)
        if len(header) < 100 or not header.startswith(b'SQLite format 3\x00'):
            raise BagError(f'{path}: not an sqlite3 file')
        page = struct.unpack('>H', header[16:18])[0]
        page = 65536 if page == 1 else page
        pages = path.stat().st_size // page
        self.copy = workdir / path.name  # copied file by file, never held in memory
        shutil.copyfile(path, self.copy)
        with open(self.copy, 'r+b') as f:
            f.truncate(pages * page)
            f.seek(28)
            f.write(struct.pack('>I', pages))

    def records(self):
        try:
            db = sqlite3.connect(f'file:{self.copy}?mode=ro', uri=True)
        except sqlite3.DatabaseError as err:
            yield None, f'sqlite: {err}'
            return
        try:
            topics = {i: (name, msgtype) for i, name, msgtype in
                      db.execute('SELECT id, name, type FROM topics')}
            for topic_id, stamp, data in db.execute(
                    'SELECT topic_id, timestamp, data FROM messages ORDER BY rowid'):
                if topic_id in topics:
                    yield (topic_id, *topics[topic_id], stamp, data)
            yield None, ''
        except sqlite3.DatabaseError as err:
            yield None, f'sqlite: {err}'
        finally:
            db.close()


class SalvageReader:
    """
    What :mod:`radist_ros.bags.io` needs of an AnyReader, over a damaged storage file.

    ``damage`` says where reading stopped ('' when the file turned out complete).
    """

    def __init__(self, path: Path):
        files = sorted(path.glob('*')) if path.is_dir() else [path]
        files = [f for f in files if f.suffix in SUFFIXES]
        if len(files) != 1:
            raise BagError(f'{path}: no single .mcap or .db3 file to salvage')
        self._tmp = tempfile.TemporaryDirectory(prefix='radist_salvage_')
        file = files[0]
        self.path = file
        self._file = _McapFile(file) if file.suffix == '.mcap' else _SqliteFile(
            file, Path(self._tmp.name))
        self.connections: list[SalvageConnection] = []
        self.damage = ''
        by_id: dict[int, SalvageConnection] = {}
        self.start_time = self.end_time = 0
        stamps = []
        for record in self._file.records():
            if record[0] is None:
                self.damage = record[1]
                break
            channel, topic, msgtype, stamp, _ = record
            conn = by_id.get(channel)
            if conn is None:
                conn = by_id[channel] = SalvageConnection(channel, topic, msgtype)
                self.connections.append(conn)
            conn.msgcount += 1
            stamps.append(stamp)
        if not stamps:
            self.close()
            raise BagError(f'{file}: nothing readable ({self.damage or "no messages"})')
        self.start_time, self.end_time = min(stamps), max(stamps) + 1

    def messages(self, connections=None):
        """Yield (connection, time_ns, raw CDR) in file order; at the damage raise BagError."""
        wanted = {c.id for c in (connections or self.connections)}
        by_id = {c.id: c for c in self.connections}
        for record in self._file.records():
            if record[0] is None:
                if record[1]:
                    raise BagError(f'{self.path.name}: {record[1]}')
                return
            if record[0] in wanted:
                yield by_id[record[0]], record[3], record[4]

    @staticmethod
    def deserialize(raw, msgtype: str):
        return ros2_typestore().deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        self._tmp.cleanup()


def can_salvage(path: Path) -> bool:
    """Tell whether :class:`SalvageReader` could try a rosbag2 folder or storage file."""
    if path.is_dir():
        return any(f.suffix in SUFFIXES for f in path.iterdir())
    return path.suffix in SUFFIXES


def open_salvage(path: Path, open_error: str) -> SalvageReader:
    """Open a :class:`SalvageReader`, or raise BagError with both errors."""
    if not can_salvage(path):
        raise BagError(open_error)
    try:
        return SalvageReader(path)
    except BagError as err:
        raise BagError(f'{open_error}; salvage: {err}') from err
