"""
Where a bag lies, and what it was: a path, or a URL of an object store; its fingerprint.

A replay reads a bag where it lies. A path (a bag file or a rosbag2 folder) is read in
place by whichever process replays it, so on a cluster it must be one every worker sees (a
shared file system). A URL (``s3://``, ``gs://``, ``https://``..., anything fsspec, Dask's
file layer, reads) is copied by the worker that replays it into its own temporary folder,
with the bag's side tables (``<bag>.truth.json``, ``<bag>.photos.json``) when they exist,
and deleted after: nothing passes through the driver. rosbags reads only local files, hence
the copy.

The fingerprint says which input a result belongs to, so that a resumed run skips the bags
it has already replayed with the same parameters: the bag's location, its total size and
newest modification (of every file of a rosbag2 folder), the parameters, the topics and the
radist_ros version.
"""

import dataclasses
import tempfile
from contextlib import contextmanager
from pathlib import Path, PurePosixPath

from ..core.params import Params

SIDE_TABLES = ('.truth.json', '.photos.json')


def is_url(source: str | Path) -> bool:
    """Tell whether ``source`` is a URL (``scheme://...``, fsspec) rather than a local path."""
    return '://' in str(source)


def source_name(source: str | Path) -> str:
    """Return the bag's own name (file or folder), for its output folder."""
    return PurePosixPath(str(source).rstrip('/')).name if is_url(source) else Path(source).name


def _url_fs(url: str):
    try:
        from fsspec.core import url_to_fs
    except ImportError:
        raise FileNotFoundError(f'{url}: reading a bag from a URL needs fsspec '
                                "(pip install 'radist_ros[dask]')") from None
    return url_to_fs(url)


def _stat_path(path: Path) -> tuple[int, int]:
    files = [p for p in path.rglob('*') if p.is_file()] if path.is_dir() else [path]
    stats = [p.stat() for p in files]
    return sum(s.st_size for s in stats), max((s.st_mtime_ns for s in stats), default=0)


def _stat_url(url: str) -> tuple[int, str]:
    fs, path = _url_fs(url)
    info = fs.info(path)
    stamps = ('mtime', 'LastModified', 'updated', 'ETag', 'created')  # by file system
    modified = next((str(info[k]) for k in stamps if info.get(k) is not None), '')
    return int(fs.du(path)) if info.get('type') == 'directory' else int(info['size']), modified


def fingerprint(source: str | Path, params: Params, topics, write_bag: str | None) -> dict:
    """
    Describe what a result is computed from; JSON types only (compared after a round trip).

    Raises FileNotFoundError (an OSError) when the bag is not there.
    """
    from .. import __version__  # here: the installed version's lookup costs 30 ms at start-up

    if is_url(source):
        size, modified = _stat_url(str(source))
    else:
        path = Path(source).resolve()
        if not path.exists():
            raise FileNotFoundError(f'{source}: no such bag')
        source = str(path)
        size, modified = _stat_path(path)
    return {'bag': str(source), 'size_bytes': size, 'modified': modified,
            'params': dataclasses.asdict(params), 'topics': list(topics),
            'write_bag': write_bag, 'radist_version': __version__}


@contextmanager
def local_bag(source: str | Path):
    """
    Give the bag as a local path.

    A path as it is, a URL copied into a temporary folder that is removed on exit.
    """
    if not is_url(source):
        yield Path(source)
        return
    fs, path = _url_fs(str(source))
    with tempfile.TemporaryDirectory(prefix='radist-bag-') as tmp:
        local = Path(tmp) / source_name(source)
        fs.get(path, str(local), recursive=fs.isdir(path))
        for suffix in SIDE_TABLES:
            if fs.exists(path.rstrip('/') + suffix):
                fs.get(path.rstrip('/') + suffix, str(local) + suffix)
        yield local
