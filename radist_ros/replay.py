"""Replay a recorded bag through the pipeline and write ``summary.json`` and ``estimates.csv``.

The bag adapter: it reads messages in time order, converts them (:mod:`radist_ros.rosconv`) and
feeds one :class:`~radist_ros.pipeline.Pipeline`, exactly as the live node does. Writes
``summary.json`` and ``estimates.csv``; a bag damaged part-way still gets both for everything
before the damage, the summary marked ``partial``.
"""

import csv
import io
import json
import os
import tempfile
from pathlib import Path

from . import bagio
from .params import Params
from .pipeline import Pipeline
from .records import Estimate, PairRecord
from .rosconv import (
    COMPRESSED_TYPE, ImageError, camera_from_info, compressed_to_gray, image_to_gray,
    pose_from_msg, stamp_ns)

CONVENTIONS = {
    'kappa1': 'paper (Duan 2017) correction model x_ideal = x_dist (1 + kappa1 r_dist^2), '
              'normalized coordinates (f = 1), positive = barrel',
    'k1_opencv': 'OpenCV / ROS plumb_bob forward model x_dist = x_ideal (1 + k1 r_ideal^2), '
                 'fitted to kappa1 over the image',
    'corner_distortion_px': 'kappa1 r^3 f at the farthest image corner, px, positive = barrel',
}


CSV_COLUMNS = ('stamp_ns', 'strip', 'index_in_strip', 'bx', 'by', 'bz', 'phi_rad', 'omega_rad',
               'kappa_rad', 'inliers', 'residual_rms_px', 'cum_bx', 'cum_phi_rad', 'cum_bz',
               'kappa1', 'kappa1_std', 'detected')


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place, so an
    interrupted run never leaves a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
    try:
        with os.fdopen(fd, 'w') as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def estimates_csv(pairs: list[PairRecord], estimates: list[Estimate]) -> str:
    """One row per keyframe pair: its orientation, the strip's cumulative values, and the
    estimate made at that keyframe (kappa1 in the paper's convention)."""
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
    """Collects what a replay produced; :meth:`summary` turns it into the summary schema."""

    def __init__(self, bag: Path, params: Params):
        self.bag = bag
        self.pipeline = Pipeline(params)
        self.pairs: list[PairRecord] = []
        self.estimates: list[Estimate] = []
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.error = ''

    def feed(self, topic: str, msgtype: str, time_ns: int, msg, topics: bagio.Topics) -> None:
        """Convert one bag message and hand it to the pipeline."""
        self.first_ns = time_ns if self.first_ns is None else self.first_ns
        self.last_ns = time_ns
        pipe = self.pipeline
        if topic == topics.camera_info:
            camera = camera_from_info(msg)
            if camera is not None:
                pipe.set_camera(camera)
            return
        if topic == topics.pose:
            self._collect(pipe.add_pose(*pose_from_msg(msg, msgtype)))
            return
        stamp = stamp_ns(msg.header)
        try:
            gray = compressed_to_gray(msg) if msgtype == COMPRESSED_TYPE else image_to_gray(msg)
        except ImageError as err:
            pipe.reject_frame(stamp, err.reason)
            return
        self._collect(pipe.add_image(stamp, gray))

    def _collect(self, events) -> None:
        for event in events:
            if isinstance(event, PairRecord):
                self.pairs.append(event)
            elif isinstance(event, Estimate):
                self.estimates.append(event)

    def finish(self) -> None:
        self._collect(self.pipeline.flush())

    def summary(self) -> dict:
        pipe = self.pipeline
        last = self.estimates[-1] if self.estimates else None
        nan = float('nan')
        duration = (self.last_ns - self.first_ns) / 1e9 if self.first_ns is not None else 0.0
        summary = {
            'bag': str(self.bag),
            'partial': bool(self.error),
            'error': self.error,
            'duration_s': duration,
            'kappa1': last.kappa1 if last else nan,
            'kappa1_std': last.kappa1_std if last else nan,
            'kappa1_phi': last.kappa1_phi if last else nan,
            'kappa1_bz': last.kappa1_bz if last else nan,
            'k1_opencv': last.k1_opencv if last else nan,
            'detected': bool(last.detected) if last else False,
            'corner_distortion_px': last.corner_distortion_px if last else nan,
            'method': last.method if last else 'none: no pair was oriented',
            'frames_received': pipe.frames_received,
            'frames_used': pipe.keyframes,
            'frames_skipped_overlap': pipe.frames_skipped,
            'frames_dropped': pipe.frames_dropped,
            'frames_rejected': dict(pipe.frames_rejected),
            'poses_rejected': dict(pipe.poses_rejected),
            'pairs': len(self.pairs),
            'strips': len({p.strip_id for p in self.pairs}),
            'conventions': CONVENTIONS,
            'last_estimate': last.as_dict() if last else None,
        }
        return summary


def replay_bag(bag: Path, params: Params, out_dir: Path, image_topic: str | None = None,
               pose_topic: str | None = None, camera_info_topic: str | None = None) -> dict:
    """Run a bag through the pipeline; write ``out_dir/summary.json`` and return the summary.

    Raises :class:`bagio.BagError` for a bag that cannot be used at all; a bag damaged part-way
    gets its partial summary written first, then the error is raised.
    """
    reader = bagio.open_reader([bag])
    try:
        topics = bagio.find_topics(reader, image_topic, pose_topic, camera_info_topic)
        run = Replay(bag, params)
        try:
            for topic, msgtype, time_ns, msg in bagio.read_messages(reader, topics):
                run.feed(topic, msgtype, time_ns, msg, topics)
        except bagio.BagError as err:
            run.error = str(err)
        run.finish()
    finally:
        reader.close()
    summary = run.summary()
    write_atomic(out_dir / 'estimates.csv', estimates_csv(run.pairs, run.estimates))
    write_atomic(out_dir / 'summary.json', json.dumps(summary, indent=1, default=float))
    if run.error:
        raise bagio.BagError(f'{run.error} (partial summary in {out_dir / "summary.json"})')
    if not run.estimates:
        raise bagio.BagError(f'no estimate: {summary["frames_used"]} keyframes, rejected '
                             f'{summary["frames_rejected"] or "none"} (summary in {out_dir})')
    return summary
