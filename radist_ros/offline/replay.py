"""
Replay recorded bags through the pipeline; write the summary, the table, the report.

The bag adapter: it reads messages in time order, converts them
(:mod:`radist_ros.bags.messages`) and feeds one :class:`~radist_ros.core.pipeline.Pipeline`,
exactly as the live node does; a :class:`~radist_ros.offline.analysis.FlightAnalysis` keeps
what the outputs need. Per bag it writes ``summary.json``, ``estimates.csv``, ``report.html``
with its SVG plots and optionally a results bag; a bag damaged part-way still gets all of them
for everything before the damage, the summary marked ``partial``. Several bags run in parallel
processes, each into its own folder, with an ``index.json`` saying which succeeded and why the
others failed.
"""

import csv
import io
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future
from contextlib import nullcontext
from dataclasses import asdict, replace
from datetime import UTC, datetime
from pathlib import Path

from threadpoolctl import threadpool_limits

from ..bags import io as bagio
from ..bags.messages import (
    COMPRESSED_TYPE,
    ImageError,
    camera_from_info,
    compressed_to_gray,
    image_to_gray,
    pose_from_msg,
    stamp_ns,
)
from ..bags.salvage import open_salvage
from ..core.adjustment import tied_models
from ..core.conventions import CONVENTIONS
from ..core.params import Params
from ..core.pipeline import Pipeline
from ..core.publish import Published, choose_published, refined_detected
from ..core.records import Estimate, PairRecord
from ..core.threads import use_one_thread
from ..core.window import RefinedEstimate
from .analysis import KEYFRAME, SKIPPED, FlightAnalysis
from .calibration import calibration_files
from .engines import run_jobs
from .fleet import camera_group, write_fleet
from .geotag import photo_names, pixel_size_um
from .plots import submit_plots
from .report import write_report
from .report_data import ReportData
from .sources import fingerprint, is_url, local_bag, source_name

CSV_COLUMNS = ('stamp_ns', 'strip', 'index_in_strip', 'bx', 'by', 'bz', 'phi_rad', 'omega_rad',
               'kappa_rad', 'inliers', 'residual_rms_px', 'cum_bx', 'cum_phi_rad', 'cum_bz',
               'kappa1', 'kappa1_std', 'detected')


MAX_LISTED = 500  # rejected frames listed one by one in summary.json


def utc_iso(stamp_ns: int) -> str:
    """Format a stamp in ns since the Unix epoch as ISO 8601 UTC: ``2023-11-14T22:13:20.000Z``."""
    return datetime.fromtimestamp(stamp_ns // 10**6 / 1e3, UTC).isoformat(
        timespec='milliseconds').replace('+00:00', 'Z')


def _umask() -> int:
    """Return the process's umask (reading it means setting it: put straight back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: Path, data: str | bytes) -> None:
    """
    Write ``data`` to a temporary file beside ``path`` and rename it into place.

    Write ``data`` to a temporary file beside ``path`` and rename it into place, so an
    interrupted run never leaves a half-written file.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it owner-only; follow the umask
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def estimates_csv(pairs: list[PairRecord], estimates: list[Estimate]) -> str:
    """
    Write the estimates table: one row per keyframe pair.

    Its orientation, the strip's cumulative values, and the estimate made at that keyframe (kappa1
    in the paper's convention).
    """
    by_stamp = {e.stamp_ns: e for e in estimates}
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(CSV_COLUMNS)
    for p in pairs:
        e = by_stamp.get(p.stamp_right_ns)
        writer.writerow([p.stamp_right_ns, p.strip_id, p.index_in_strip, p.bx, p.by, p.bz,
                         p.phi_rad, p.omega_rad, p.kappa_rad, p.inliers, p.residual_rms_px,
                         p.cum_bx, p.cum_phi_rad, p.cum_bz,
                         e.kappa1 if e else '', e.kappa1_std if e else '',
                         e.detected if e else ''])
    return out.getvalue()


class Replay:
    """Feeds one bag's messages to a pipeline; its analysis keeps what the outputs need."""

    def __init__(self, bag: Path, params: Params):
        self.bag = bag
        self.params = params
        self.analysis = FlightAnalysis(params)
        self.pipeline = Pipeline(params, on_pair=self.analysis.keep_pair)
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.error = ''
        self.strip_estimates: list[dict] = []
        self.flight_estimate: Estimate | None = None
        self.refined: RefinedEstimate | None = None
        self.published: Published | None = None
        self._camera_problem = ''  # why the newest CameraInfo cannot be used, or ''
        self.camera_frame = ''  # CameraInfo's frame id: the camera's name in the calibration

    @property
    def pairs(self) -> list[PairRecord]:
        return self.analysis.pair_records

    @property
    def estimates(self) -> list[Estimate]:
        return self.analysis.estimates

    def feed(self, topic: str, msgtype: str, time_ns: int, msg, topics: bagio.Topics) -> None:
        """Convert one bag message and hand it to the pipeline."""
        self.first_ns = time_ns if self.first_ns is None else self.first_ns
        self.last_ns = time_ns
        pipe, analysis = self.pipeline, self.analysis
        if topic == topics.camera_info:
            self.camera_frame = msg.header.frame_id
            try:
                camera, self._camera_problem = camera_from_info(msg), ''
            except ImageError as err:  # the frames after it are rejected with the reason
                camera, self._camera_problem = None, err.reason
            if camera is not None:
                pipe.set_camera(camera)
            return
        if topic == topics.pose:
            stamp, position, quaternion, known, sigma_deg = pose_from_msg(msg, msgtype)
            analysis.add_pose_position(stamp, position)
            analysis.collect(pipe.add_pose(stamp, position, quaternion, known, sigma_deg))
            return
        stamp = stamp_ns(msg.header)
        analysis.saw_frame(stamp)
        if self._camera_problem:
            analysis.collect([pipe.reject_frame(stamp, self._camera_problem)])
            return
        try:
            gray = compressed_to_gray(msg) if msgtype == COMPRESSED_TYPE else image_to_gray(msg)
        except ImageError as err:
            analysis.collect([pipe.reject_frame(stamp, err.reason)])
            return
        analysis.collect(pipe.add_image(stamp, gray))

    def finish(self, before_adjustment: Callable[[], bool] | None = None) -> None:
        """
        Flush the pipeline; estimate the strips, the flight, and adjust it; choose what to publish.

        ``before_adjustment`` is called once the trends are estimated, before the flight's
        adjustment (most of this): the report's plots need only the trends, so a replay starts
        drawing them there. When it says it started work on another process, the adjustment
        runs on one BLAS thread: two threads beside a busy core took the 10-frame strip's
        adjustment from 0.3 s to 0.4-1.3 s (see :func:`~radist_ros.core.threads.use_one_thread`).
        """
        self.analysis.collect(self.pipeline.flush())
        camera = self.pipeline.camera
        self.strip_estimates, self.flight_estimate, attitude = \
            self.analysis.trend_estimates(camera)
        beside = before_adjustment is not None and before_adjustment()
        with threadpool_limits(1) if beside else nullcontext():
            self.refined = self.analysis.adjusted(camera, self.flight_estimate, attitude)
        best = self.flight_estimate or (self.estimates[-1] if self.estimates else None)
        if best is not None:
            self.published = choose_published(best, self.refined, self.params)

    def summary(self) -> dict:
        pipe = self.pipeline
        last = self.estimates[-1] if self.estimates else None
        nan = float('nan')
        duration = (self.last_ns - self.first_ns) / 1e9 if self.first_ns is not None else 0.0
        return {
            'bag': str(self.bag),
            'bag_name': self.bag.name,
            'partial': bool(self.error),
            'error': self.error,
            'camera_frame': self.camera_frame,
            'start_ns': self.first_ns,
            'start_utc': utc_iso(self.first_ns) if self.first_ns is not None else '',
            'duration_s': duration,
            'kappa1': last.kappa1 if last else nan,
            'kappa1_std': last.kappa1_std if last else nan,
            'kappa1_phi': last.kappa1_phi if last else nan,
            'kappa1_phi_std': last.kappa1_phi_std if last else nan,
            'kappa1_bz': last.kappa1_bz if last else nan,
            'kappa1_bz_std': last.kappa1_bz_std if last else nan,
            'k1_opencv': last.k1_opencv if last else nan,
            'detected': bool(last.detected) if last else False,
            'corner_distortion_px': last.corner_distortion_px if last else nan,
            'pixel_size_um': pixel_size_um(self.bag),
            'method': last.method if last else 'none: no pair was oriented',
            'frames_received': pipe.frames_received,
            'frames_used': pipe.keyframes,
            'frames_skipped_overlap': pipe.frames_skipped,
            'frames_dropped': pipe.frames_dropped,
            'frames_rejected': dict(pipe.frames_rejected),
            'poses_rejected': dict(pipe.poses_rejected),
            'pairs': len(self.pairs),
            'strips': len({p.strip_id for p in self.pairs}),
            'strip_estimates': self.strip_estimates,
            'flight_estimate': self.flight_estimate.as_dict() if self.flight_estimate else None,
            'refined_estimate': self.refined.as_dict() if self.refined else None,
            'published': self.published.as_dict() if self.published else None,
            'model_comparison': {'chosen': self.analysis.model_chosen,
                                 'tied': tied_models(self.analysis.model_fits),
                                 'fits': [asdict(f) for f in self.analysis.model_fits],
                                 'seconds': self.analysis.model_seconds}
            if self.analysis.model_fits else None,
            'lens_changes': [self._change_dict(c) for c in self.analysis.lens_changes],
            'rejected_frames': self._rejected_frames(),
            'conventions': CONVENTIONS,
            'last_estimate': last.as_dict() if last else None,
        }

    def _rejected_frames(self) -> list[dict]:
        """
        Each rejected frame (the first MAX_LISTED).

        Seconds from the start, the reason and, for a bag of imported photos, the file (its
        ``<bag>.photos.json``).
        """
        names, t0 = photo_names(self.bag), self.first_ns or 0
        rejected = [(stamp, status) for stamp, status in sorted(self.analysis.frame_status.items())
                    if status not in (KEYFRAME, SKIPPED)]
        return [{'time_s': (stamp - t0) / 1e9, 'reason': status, 'file': names.get(stamp, '')}
                for stamp, status in rejected[:MAX_LISTED]]

    def _change_dict(self, change) -> dict:
        """Describe a lens change with its stamps also as seconds from the bag's first message."""
        t0 = self.first_ns or 0
        return {**change.as_dict(), 'found_s': (change.stamp_ns - t0) / 1e9,
                'before_s': (change.before_ns - t0) / 1e9, 'after_s': (change.after_ns - t0) / 1e9}

    def report_data(self, truth_kappa1: float | None) -> ReportData:
        """
        Everything the report draws (see :mod:`radist_ros.offline.analysis`), its summary empty.

        From the trends: callable before the flight's adjustment; the summary is set after it.
        """
        best = self.flight_estimate or (self.estimates[-1] if self.estimates else None)
        return self.analysis.report_data(self.bag.name, {}, truth_kappa1,
                                         self.pipeline.camera, best, self.first_ns or 0,
                                         photo_names(self.bag))


class _EarlyReport:
    """
    The report of one replay, its plots started before the flight's adjustment.

    The plots need only the trends (:meth:`Replay.report_data`), so with plot workers they are
    drawn while the adjustment runs on this process; the HTML, which shows the adjustment,
    waits for the summary. An error gathering the data is kept and raised when the report is
    written, after the summary: a failing report never costs the numbers.
    """

    def __init__(self, run: Replay, truth_kappa1: float | None, workers: Executor | None):
        self.run, self.truth_kappa1, self.workers = run, truth_kappa1, workers
        self.data: ReportData | None = None
        self.drawing: dict[str, Future] = {}
        self.error: Exception | None = None

    def start(self) -> bool:
        """
        Gather the report's data and hand its plots to the workers (Replay.finish calls it).

        Returns whether the workers are drawing.
        """
        try:
            self.data = self.run.report_data(self.truth_kappa1)
            if self.workers is not None:
                self.drawing = submit_plots(self.data, self.workers)
        except Exception as err:  # raised again by write, once the summary is safe
            self.error = err
        return bool(self.drawing)

    def write(self, summary: dict, out_dir: Path) -> None:
        """Write the report with the run's summary: the plots drawn by now, or drawn here."""
        if self.error is not None:
            raise self.error
        plots = {name: future.result() for name, future in self.drawing.items()} or None
        write_report(replace(self.data, summary=summary), out_dir, write_atomic, plots)


def _truth_kappa1(bag: Path) -> float | None:
    """
    Return kappa1 of the lens the flight ends with, from the simulator's truth file.

    kappa1 of the lens the flight ends with, from the simulator's ``<bag>.truth.json``
    beside the bag (after its lens change, if it has one), when there is one.
    """
    from .simulate import truth_path  # here: the simulator (scipy's splines) only for this

    path = truth_path(bag)
    if not path.exists():
        return None
    try:
        truth = json.loads(path.read_text())
        change = truth.get('change')
        return float(change['kappa1_after'] if change else truth['kappa1'])
    except (ValueError, KeyError, TypeError):
        return None


def _progress(reader, topics: bagio.Topics, label: str, quiet: bool):
    """Make a tqdm bar over the bag's messages (frames, strips, rate); off when not a terminal."""
    from tqdm import tqdm

    wanted = {topics.image, topics.pose, topics.camera_info}
    total = sum(c.msgcount for c in reader.connections if c.topic in wanted)
    return tqdm(total=total, desc=label, unit='msg', disable=True if quiet else None,
                mininterval=0.5, leave=False)


def open_any(bag: Path):
    """
    Open a bag: (reader, salvage note).

    Rosbags' reader, or for a bag it refuses (cut-off mcap or sqlite3) the salvage reader and a
    note saying so; BagError when neither can read it.
    """
    try:
        return bagio.open_reader([bag]), ''
    except bagio.BagError as err:
        if not bag.exists() or bagio.not_a_bag(bag):
            raise
        reader = open_salvage(bag, str(err))
        return reader, (f'rosbags could not open the bag ({err}); read in file order up to '
                        f'the damage ({reader.damage or "none found"})')


def replay_bag(bag: Path, params: Params, out_dir: Path, image_topic: str | None = None,
               pose_topic: str | None = None, camera_info_topic: str | None = None,
               write_bag: Path | None = None, quiet: bool = True, report: bool = True,
               source: dict | None = None, plot_workers: Executor | None = None) -> dict:
    """
    Run a bag through the pipeline.

    Write ``out_dir/summary.json``, ``estimates.csv``, ``report.html`` with its SVGs (unless
    ``report`` is false) and, with ``write_bag``, a results bag. Returns the summary; ``source``
    (the input's :func:`~radist_ros.offline.sources.fingerprint`) is kept in it as ``input``, and a
    bag without an estimate says why in ``failure``. The report's plots are drawn by
    ``plot_workers`` when given (:func:`~radist_ros.offline.plots.plot_workers`, started before
    this call so that matplotlib is imported while the bag is read), while the flight's
    adjustment runs here; else here, after it.

    Raises :class:`bagio.BagError` for a bag that cannot be used at all; a bag damaged part-way
    gets its partial outputs written first, then the error is raised.
    """
    if write_bag is not None and write_bag.exists():
        raise bagio.BagError(f'{write_bag} exists already (results bag)')
    reader, salvage_note = open_any(bag)
    truth = _truth_kappa1(bag)
    try:
        topics = bagio.find_topics(reader, image_topic, pose_topic, camera_info_topic)
        run = Replay(bag, params)
        early = _EarlyReport(run, truth, plot_workers) if report else None
        bar = _progress(reader, topics, bag.name, quiet)
        try:
            for topic, msgtype, time_ns, msg in bagio.read_messages(reader, topics):
                run.feed(topic, msgtype, time_ns, msg, topics)
                bar.update()
                if topic == topics.image:
                    bar.set_postfix(frames=run.pipeline.frames_received, refresh=False,
                                    strips=run.pairs[-1].strip_id if run.pairs else 0)
        except bagio.BagError as err:
            run.error = str(err)
        finally:
            bar.close()
        run.finish(early.start if early else None)
    finally:
        reader.close()
    summary = run.summary()
    if salvage_note:
        summary['salvage'] = salvage_note
    if truth is not None:
        summary['truth_kappa1'] = truth
    summary['outputs'] = ['summary.json', 'estimates.csv']
    if source is not None:
        summary['input'] = source

    def write_summary():
        write_atomic(out_dir / 'summary.json', json.dumps(summary, indent=1, default=float))

    write_summary()  # first, so that nothing below can lose the numbers
    write_atomic(out_dir / 'estimates.csv', estimates_csv(run.pairs, run.estimates))
    try:
        if early is not None:
            early.write(summary, out_dir)
            summary['outputs'].append('report.html')
        if run.published is not None and run.pipeline.camera is not None:
            for name, text in calibration_files(run.pipeline.camera, run.published,
                                                run.camera_frame or bag.name).items():
                write_atomic(out_dir / name, text)
                summary['outputs'].append(name)
        if write_bag is not None:
            refined = None if run.refined is None else (
                run.refined, run.pairs[-1].stamp_right_ns, run.pipeline.camera.prior_kappa1(),
                refined_detected(run.refined, run.params))
            bagio.write_results_bag(write_bag, run.pairs, run.estimates, refined)
            summary['results_bag'] = str(write_bag)
    except Exception as err:  # a failing report or bag must not cost the summary
        failure = f'writing the outputs failed: {type(err).__name__}: {err}'
        run.error = f'{run.error}; {failure}' if run.error else failure
        summary['partial'], summary['error'] = True, run.error
    if not run.estimates and not run.error:
        summary['failure'] = (f'no estimate: {summary["frames_used"]} keyframes, rejected '
                              f'{summary["frames_rejected"] or "none"}')
    write_summary()
    if run.error:
        raise bagio.BagError(f'{run.error} (partial results in {out_dir})')
    if not run.estimates:
        raise bagio.BagError(f'{summary["failure"]} (summary in {out_dir})')
    return summary


def index_entry(summary: dict, out_dir: Path) -> dict:
    """Make a bag's line of ``index.json`` from its summary: success, kappa1 or the failure."""
    failure = summary.get('error') or summary.get('failure') or ''
    return {'bag': summary.get('input', {}).get('bag', summary['bag']), 'out': str(out_dir),
            'ok': not failure, 'error': failure, 'kappa1': summary['kappa1'],
            'kappa1_std': summary['kappa1_std'], 'detected': summary['detected'],
            'corner_distortion_px': summary['corner_distortion_px'],
            'corner_distortion_std_px': (summary.get('last_estimate') or {}).get(
                'corner_distortion_std_px', float('nan')),
            'frames': summary['frames_received'], 'camera_frame': summary['camera_frame'],
            'start_utc': summary['start_utc']}


def _done_before(out_dir: Path, source: dict) -> dict | None:
    """Return the summary in ``out_dir`` when it was computed from this very input, else None."""
    try:
        summary = json.loads((out_dir / 'summary.json').read_text())
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) and summary.get('input') == source else None


def _replay_job(job: dict) -> dict:
    """
    One bag of :func:`replay_many` (runs in a worker process): its index entry.

    Skipped, with the entry of its earlier summary, when that summary has the same input (resume).
    """
    use_one_thread()
    entry = {'bag': str(job['bag']), 'out': str(job['out_dir'])}
    started = time.perf_counter()
    try:
        source = fingerprint(job['bag'], job['params'], job['topics'], job['write_bag_name'])
        done = None if job['force'] else _done_before(job['out_dir'], source)
        if done is not None:
            return {**index_entry(done, job['out_dir']), 'resumed': True, 'seconds': 0.0}
        write_bag = job['out_dir'] / job['write_bag_name'] if job['write_bag_name'] else None
        if write_bag is not None and write_bag.is_dir():  # this folder's, from an older run
            shutil.rmtree(write_bag)
        elif write_bag is not None:
            write_bag.unlink(missing_ok=True)
        with local_bag(job['bag']) as bag:
            summary = replay_bag(bag, job['params'], job['out_dir'], *job['topics'],
                                 write_bag=write_bag, quiet=True, source=source)
        entry = index_entry(summary, job['out_dir'])
    except bagio.BagError as err:
        entry.update(ok=False, error=str(err))
    except OSError as err:  # a bag that is not there, or a URL that cannot be read
        entry.update(ok=False, error=f'{err}')
    except Exception as err:  # one bad bag must not stop the others; keep the reason
        entry.update(ok=False, error=f'{type(err).__name__}: {err}')
    entry['seconds'] = time.perf_counter() - started
    return entry


def _died(job: dict, reason: str) -> dict:
    """Make the index entry of a bag whose worker died (see :mod:`.engines`)."""
    return {'bag': str(job['bag']), 'out': str(job['out_dir']), 'ok': False,
            'error': reason, 'seconds': float('nan')}


def output_dirs(bags: list, out_root: Path) -> list[Path]:
    """One folder per bag under ``out_root``, named after the bag (``_2``... on clashes)."""
    dirs, seen = [], set()
    for bag in bags:
        name = source_name(bag).removesuffix('.bag') or 'bag'
        candidate, n = name, 1
        while candidate in seen:
            n += 1
            candidate = f'{name}_{n}'
        seen.add(candidate)
        dirs.append(out_root / candidate)
    return dirs


def replay_many(bags: list, params: Params, out_root: Path, jobs: int = 1,
                topics: tuple = (None, None, None), write_bag_name: str | None = None,
                on_done=None, engine: str = 'local', address: str | None = None,
                force: bool = False, camera_key: str = 'frame_id',
                plot_workers: Executor | None = None) -> list[dict]:
    """
    Replay several bags on an engine and write the index and the fleet summary.

    Replay several bags (paths or URLs, :mod:`.sources`) on ``engine`` (:mod:`.engines`),
    ``jobs`` at a time on this machine's pool or on a Dask cluster (a local one of ``jobs``
    workers, or the one at ``address``); write ``out_root/index.json`` (one entry per bag:
    ok, error, kappa1...) after each bag, then the fleet summary (:mod:`.fleet`) with the
    bags grouped by ``camera_key``. Returns the entries, in the order of ``bags``.

    A bag whose folder holds a summary of the same input is not replayed again (its entry
    says ``resumed``) unless ``force``. ``on_done(entry)`` is called as each bag finishes.
    With ``write_bag_name`` each bag's results bag goes to ``<its folder>/<write_bag_name>``.
    ``plot_workers`` draw the fleet plot (:func:`~radist_ros.offline.plots.plot_workers`).
    """
    group = camera_group(camera_key)  # a bad key fails before any work
    work = [{'bag': bag if is_url(bag) else Path(bag), 'params': params, 'out_dir': out_dir,
             'topics': list(topics), 'write_bag_name': write_bag_name, 'force': force}
            for bag, out_dir in zip(bags, output_dirs(bags, out_root), strict=True)]
    entries: list[dict] = [{}] * len(work)
    for i, entry in run_jobs(_replay_job, work, _died, engine, jobs, address):
        entries[i] = entry
        if on_done is not None:
            on_done(entry)
        write_atomic(out_root / 'index.json', json.dumps(
            {'bags': [e for e in entries if e]}, indent=1, default=float))
    write_fleet(out_root, entries, group, write_atomic, plot_workers)
    return entries
