"""
The ``radist`` command line: simulate, replay, from-orientation.

Every subcommand is a function returning an exit code; errors a user can fix print one line
``radist: error: ...`` and exit 1 (2 for bad arguments), never a traceback.

Imported light: the pipeline, rosbags and OpenCV (0.6 s) come with the parser and the
subcommands, after a replay's plot worker is started (:func:`main`).
"""

import argparse
import gc
import json
import math
import sys
from contextlib import nullcontext
from datetime import UTC, datetime
from pathlib import Path

from .core.params import ParamsError, load_params_file, make_params


def _simulate(args) -> int:
    from .offline.simulate import Flight, FlightSpec, truth_path, write_flight_bag

    if args.kappa1 is not None and args.corner_px is not None:
        raise UserError('give --kappa1 or --corner-px, not both')
    corner = args.corner_px if args.corner_px is not None else (
        None if args.kappa1 is not None else 15.0)
    spec = FlightSpec(kappa1=args.kappa1, corner_px=corner, frames=args.frames,
                      heading_deg=args.heading_deg,
                      attitude_noise_deg=args.attitude_noise_deg,
                      attitude_error_deg=args.attitude_error_deg, relief_m=args.relief_m,
                      seed=args.seed, strips=args.strips, turn_bank_deg=args.turn_bank_deg,
                      pitch_deg=args.pitch_deg, roll_amplitude_deg=args.roll_deg,
                      gps_noise_m=args.gps_noise_m, gps_alt_drift_m=args.gps_alt_drift_m,
                      altitude_wander_m=args.altitude_wander_m, roads=args.roads,
                      pose_origin=args.pose_origin,
                      frame_overlap=args.frame_overlap,
                      frame_period_s=args.frame_period_s,
                      texture_contrast=args.texture_contrast, terrain=args.terrain,
                      line_delay_us=args.line_delay_us, change_at_frame=args.change_at_frame,
                      corner_px_after=args.corner_px_after or 0.0,
                      camera_frame=args.camera_frame,
                      **({} if args.start_utc is None else {'start_ns': args.start_utc}))
    if (args.change_at_frame is None) != (args.corner_px_after is None):
        raise UserError('a lens change needs both --change-at-frame and --corner-px-after')
    if args.change_at_frame is not None and args.change_at_frame >= args.frames:
        raise UserError(f'--change-at-frame {args.change_at_frame} is past the last frame '
                        f'({args.frames - 1})')
    if args.compressed and args.encoding not in (None, 'jpeg'):
        raise UserError('--compressed means --encoding jpeg; give one of them')
    encoding = 'jpeg' if args.compressed else (args.encoding or 'mono8')
    out = Path(args.out)
    if out.exists():
        raise UserError(f'{out} exists already')
    flight = Flight(spec)
    write_flight_bag(flight, out, args.storage, encoding)
    truth = flight.truth()
    print(f'wrote {out} ({len(flight.image_times_s)} frames in {spec.strips} strip(s), '
          f'{args.storage}, {encoding}); truth in {truth_path(out)}: '
          f'kappa1 = {truth["kappa1"]:.6g}, corner {truth["corner_distortion_px"]:.2f} px'
          + (f'; from frame {truth["change"]["at_frame"]} kappa1 = '
             f'{truth["change"]["kappa1_after"]:.6g}, corner '
             f'{truth["change"]["corner_distortion_px_after"]:.2f} px'
             if truth['change'] else ''))
    return 0


def _load_params(path: str | None):
    return load_params_file(path) if path else make_params()


def _replay(args) -> int:
    from .offline.engines import EngineError
    from .offline.fleet import camera_group
    from .offline.replay import replay_bag, replay_many
    from .offline.sources import is_url

    params = _load_params(args.params)
    bags = [b if is_url(b) else Path(b) for b in args.bags]
    topics = (args.image_topic, args.pose_topic, args.camera_info_topic)
    if args.address and args.engine == 'local':
        raise UserError('--address is the scheduler of a distributed engine: add --engine dask')
    try:
        camera_group(args.camera_key)
    except ValueError as err:
        raise UserError(str(err)) from None
    if len(bags) == 1 and args.jobs == 1 and args.engine == 'local' and not is_url(bags[0]):
        out = Path(args.out) if args.out else Path('out') / bags[0].name.removesuffix('.bag')
        write_bag = Path(args.write_bag) if args.write_bag else None
        summary = replay_bag(bags[0], params, out, *topics, write_bag=write_bag,
                             quiet=args.quiet, plot_workers=args.plot_workers)
        _print_summary(summary, out)
        return 0
    out_root = Path(args.out) if args.out else Path('out')

    def done(entry):
        if not args.quiet:
            state = (f'kappa1 = {entry["kappa1"]:.6g} +- {entry["kappa1_std"]:.2g}, detected: '
                     f'{entry["detected"]}' if entry['ok'] else f'FAILED: {entry["error"]}')
            took = 'done before, skipped' if entry.get('resumed') else f'{entry["seconds"]:.1f} s'
            print(f'{entry["bag"]}: {state} ({took}) -> {entry["out"]}')

    try:
        entries = replay_many(bags, params, out_root, args.jobs, topics, args.write_bag,
                              done, engine=args.engine, address=args.address,
                              force=args.force, camera_key=args.camera_key,
                              plot_workers=args.plot_workers)  # the fleet plot's
    except EngineError as err:
        raise UserError(str(err)) from None
    failed = [e for e in entries if not e['ok']]
    print(f'{len(entries) - len(failed)} of {len(entries)} bags replayed; index: '
          f'{out_root / "index.json"}')
    return 1 if failed else 0


def _inspect(args) -> int:
    from .bags import io as bagio
    from .offline.replay import open_any

    reader, salvage_note = open_any(Path(args.bag))
    try:
        if salvage_note:
            print(f'damaged bag: {salvage_note}')
        rows = bagio.describe(reader)
        duration = (reader.end_time - reader.start_time) / 1e9
        print(f'{args.bag}: {duration:.1f} s, {sum(r["count"] for r in rows)} messages')
        for r in rows:
            print(f'  {r["topic"]:40s} {r["type"]:45s} {r["count"]:7d}  {r["rate_hz"]:7.2f} Hz')
        try:
            topics = bagio.find_topics(reader, args.image_topic, args.pose_topic,
                                       args.camera_info_topic)
        except bagio.BagError as err:
            print(f'replay would not run: {err}')
            return 1
        print(f'replay would use: image {topics.image} ({topics.image_type}), pose '
              f'{topics.pose} ({topics.pose_type}), camera_info '
              f'{topics.camera_info or "none (fx fy cx cy parameters needed)"} '
              '(the only topic of each kind, or the one named by an option)')
    finally:
        reader.close()
    return 0


def _import_images(args) -> int:
    from .offline.geotag import GeotagError, import_images, photos_path

    out = Path(args.out)
    if out.exists():
        raise UserError(f'{out} exists already')
    try:
        result = import_images(Path(args.folder), out, args.width, args.sensor_width_mm,
                               args.ground_alt_m, args.storage)
    except GeotagError as err:
        raise UserError(str(err)) from err
    sources = sorted({p['attitude_source'] for p in result['photos']})
    print(f'wrote {out}: {result["images"]} images {result["width_px"]}x{result["height_px"]}, '
          f'f = {result["focal_px"]:.1f} px ({result["focal_source"]}), attitude from '
          f'{", ".join(sources)}, ENU origin lat/lon/alt {result["origin_lat_lon_alt"]}')
    for name, reason in sorted(result['skipped'].items()):
        print(f'skipped {name}: {reason}')
    print(f'each photo by stamp, and the origin: {photos_path(out)}')
    return 0


def _correction(estimate: dict) -> str:
    """Return a correction's coefficients and its corner +- sigma (px), for one line."""
    coefficients = ', '.join(f'{c:.6g}' for c in estimate['coefficients'])
    return (f'({coefficients}), corner {estimate["corner_distortion_px"]:.2f} +- '
            f'{estimate["corner_distortion_std_px"]:.2f} px')


def _print_summary(summary: dict, out: Path) -> None:
    rejected = ', '.join(f'{k} {v}' for k, v in sorted(summary['frames_rejected'].items()))
    print(f'kappa1 = {summary["kappa1"]:.6g} +- {summary["kappa1_std"]:.2g} (paper convention; '
          f'from phi {summary["kappa1_phi"]:.6g} +- {summary["kappa1_phi_std"]:.2g}, from b_z '
          f'{summary["kappa1_bz"]:.6g} +- {summary["kappa1_bz_std"]:.2g}), '
          f'k1_opencv = {summary["k1_opencv"]:.6g}, corner {summary["corner_distortion_px"]:.2f}'
          f' px, detected: {summary["detected"]}')
    print(f'method {summary["method"]}; {summary["frames_used"]} keyframes in '
          f'{summary["strips"]} strip(s), rejected: {rejected or "none"}')
    print(f'summary: {out / "summary.json"}, report: {out / "report.html"}')
    for change in summary.get('lens_changes', []):
        print(f'lens change between {change["before_s"]:.1f} s and {change["after_s"]:.1f} s '
              f'(found at {change["found_s"]:.1f} s): corner {change["corner_before_px"]:.2f} px '
              f'-> {change["corner_after_px"]:.2f} px; the estimate is of the new lens')
    flight = summary.get('flight_estimate')
    if flight and summary['strips'] > 1:
        print(f'all {summary["strips"]} strips combined: kappa1 = {flight["kappa1"]:.6g} +- '
              f'{flight["kappa1_std"]:.2g} over {flight["pairs_in_window"]} pairs')
    refined = summary.get('refined_estimate')
    if refined:
        print(f'adjustment, {refined["method"]}: {_correction(refined)} over '
              f'{refined["tracks"]} tie points; {refined["reason"]}, '
              f'{"agrees with" if refined["agrees"] else "disagrees with"} the trends')
    published = summary.get('published')
    if published:
        print(f'published: the {published["source"]}, {published["model"]} '
              f'{_correction(published)}, detected: {published["detected"]} '
              f'({published["reason"]}); the calibration files hold it')
    truth = summary.get('truth_kappa1')
    if truth is not None:
        error = summary['kappa1'] - truth
        relative = f', {100 * error / truth:+.2f} %' if truth else ''
        print(f'truth:  kappa1 = {truth:.6g} (simulator truth file); error {error:+.3g}'
              f'{relative}, {abs(error) / summary["kappa1_std"]:.2f} sigma')
        if published and published['source'] == 'adjustment' and summary['kappa1']:
            # the corner is kappa1 r^3 f (CONVENTIONS): the trends' ratio gives the truth's
            corner = truth * summary['corner_distortion_px'] / summary['kappa1']
            error_px = published['corner_distortion_px'] - corner
            sigmas = abs(error_px) / published['corner_distortion_std_px']
            print(f'truth:  corner {corner:.2f} px; the published adjustment errs '
                  f'{error_px:+.3f} px, {sigmas:.2f} sigma')


def _from_orientation(args) -> int:
    from .offline.table import read_table, table_estimates

    params = _load_params(args.params)
    names, table = read_table(args.table)
    rows = table_estimates(table, args.focal, args.baseline, params, args.corner_radius,
                           args.pixel_size)
    for row in rows:
        if args.json:
            print(json.dumps({k: row[k] for k in ('n', 'kappa1_bz', 'kappa1_phi', 'detected')}))
        else:
            print(f'{names[0]}~{names[row["n"] - 1]}  n={row["n"]}  kappa1(b_z) = '
                  f'{row["kappa1_bz"]:.4e}  kappa1(phi) = {row["kappa1_phi"]:.4e}  '
                  f'detected: {row["detected"]}'
                  + ('' if row['detected'] else f'  ({"; ".join(row["failed"])})'))
    return 0


def _play(args) -> int:
    try:
        from .ros.play import main as play_main
    except ImportError as err:
        raise _ros_import_error(err) from err

    return play_main(Path(args.bag), args.rate, args.topics, args.loop, args.wait_s,
                     args.reliability, args.ros_args)


def _ros_import_error(err: ImportError) -> 'UserError':
    """Say in one line which ROS 2 piece is missing and how to get it."""
    return UserError(f'{err.name or err} is not importable: source build/ros/env.sh after '
                     '`make build/ros/.built` (or install/setup.bash of a ROS 2 workspace)')


def _monitor(args) -> int:
    try:
        from .ros.node import main as node_main
    except ImportError as err:
        raise _ros_import_error(err) from err
    return node_main(['radist_monitor', *args.ros_args])


class UserError(Exception):
    """A mistake in the command line that the user can fix."""


class _Parser(argparse.ArgumentParser):
    """A bad command line is one line on stderr and exit status 2 (the usage is in --help)."""

    def error(self, message: str):
        self.exit(2, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text!r}') from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text}')
    return value


def _utc_ns(text: str) -> int:
    """Parse an ISO 8601 time (UTC unless it names its zone) as ns since the Unix epoch."""
    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        when = None
    if when is not None and when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    if when is None or not 0 <= when.timestamp() < 2**32:
        raise argparse.ArgumentTypeError(f'must be an ISO 8601 time in {_utc_ns.range_text}, '
                                         f'got {text!r}')
    return int(round(when.timestamp() * 1e3)) * 10**6


_utc_ns.range_text = '[1970-01-01T00:00:00Z, 2106-02-07T06:28:15Z]'


def _within(low: float, high: float, kind=float):
    """Make an argparse type: a finite ``kind`` (float or int) in [low, high]."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            what = 'an integer' if kind is int else 'a number'
            raise argparse.ArgumentTypeError(f'must be {what} in {parse.range_text}, got '
                                             f'{text!r}') from None
        if not math.isfinite(value) or not low <= value <= high:
            raise argparse.ArgumentTypeError(f'must be in {parse.range_text}, got {text}')
        return value
    parse.range_text = f'[{low}, {high}]' if kind is int else f'[{low:g}, {high:g}]'
    return parse


def _state_ranges(parser: argparse.ArgumentParser) -> None:
    """Append each ranged option's range to its help, so --help states every range."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _state_ranges(child)
        elif hasattr(action.type, 'range_text'):
            action.help = f'{action.help or ""} (range {action.type.range_text})'.strip()


def _topic_options(parser: argparse.ArgumentParser) -> None:
    """--image-topic, --pose-topic, --camera-info-topic: needed only when a bag has several."""
    parser.add_argument('--image-topic', help='sensor_msgs/Image or CompressedImage topic')
    parser.add_argument('--pose-topic', help='PoseStamped, PoseWithCovarianceStamped or '
                        'Odometry topic')
    parser.add_argument('--camera-info-topic', help='sensor_msgs/CameraInfo topic')


def build_parser() -> argparse.ArgumentParser:
    from .bags.io import STORAGES
    from .bags.messages import COMPRESSED_FORMATS, IMAGE_ENCODINGS
    from .core.conventions import CONVENTIONS
    from .offline.engines import ENGINES

    CONVENTION_HELP = ('Conventions: kappa1 is the ' + CONVENTIONS['kappa1'] + '. k1_opencv is '
                       'the ' + CONVENTIONS['k1_opencv'] + '. Corner distortion is '
                       + CONVENTIONS['corner_distortion_px'] + '.')
    description = "Monitor a UAV camera's radial lens distortion from its image strips. "
    parser = _Parser(prog='radist', description=description + CONVENTION_HELP)
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)

    sim = sub.add_parser('simulate', help='render a simulated strip into a rosbag2',
                         description='Render a UAV strip over textured terrain through a camera '
                         'with known radial distortion and write a rosbag2 (+ <bag>.truth.json). '
                         'Camera 1280x960, f = 1100 px, 80 m above ground, yaw north-up. '
                         + CONVENTION_HELP)
    sim.add_argument('--out', required=True, help='bag directory to create')
    sim.add_argument('--kappa1', type=_within(-0.25, 0.25), help='true kappa1 (paper convention)')
    sim.add_argument('--corner-px', type=_within(-100, 100), help='true corner distortion in px '
                     '(default 15 when --kappa1 is not given)')
    sim.add_argument('--frames', type=_within(3, 2000, int),
                     default=25, help='images in the strip (default 25; '
                     'consecutive images overlap 85 %%, the monitor keeps every other one)')
    sim.add_argument('--heading-deg', type=_within(-360, 360),
                     default=0.0, help='compass heading of the '
                     'flight, deg (0 north = image up, 90 east = image right)')
    sim.add_argument('--attitude-noise-deg', type=_within(0, 10),
                     default=0.1, help='how much the true '
                     'attitude wanders, deg 1-sigma per axis')
    sim.add_argument('--attitude-error-deg', type=_within(0, 10),
                     default=0.05, help='error of the '
                     'published attitude, deg 1-sigma per axis')
    sim.add_argument('--relief-m', type=_within(0, 20),
                     default=2.0, help='terrain relief amplitude, m')
    sim.add_argument('--seed', type=_within(0, 2**32 - 1, int), default=0)
    sim.add_argument('--strips', type=_within(1, 20, int),
                     default=1, help='parallel strips flown as a '
                     'lawnmower, joined by banked half-circle turns (default 1)')
    sim.add_argument('--turn-bank-deg', type=_within(0, 60),
                     default=25.0, help='bank of the camera in '
                     'the turns, deg (default 25)')
    sim.add_argument('--pitch-deg', type=_within(-30, 30),
                     default=0.0, help='steady nose-up tilt of the '
                     'camera (fixed wing), deg (default 0)')
    sim.add_argument('--roll-deg', type=_within(0, 30), default=0.0, help='amplitude of a roll '
                     'oscillation about the flight direction (8 s period), deg (default 0)')
    sim.add_argument('--gps-noise-m', type=_within(0, 50),
                     default=0.0, help='GPS noise of the published '
                     'positions, m per axis, varying over seconds (default 0)')
    sim.add_argument('--gps-alt-drift-m', type=_within(-500, 500),
                     default=0.0, help='published altitude '
                     'drifting by this much over the flight, m (default 0)')
    sim.add_argument('--altitude-wander-m', type=_within(0, 100), default=0.0,
                     help='amplitude of a true altitude swing (20 s period, in the images and '
                     'the poses alike), m (default 0)')
    sim.add_argument('--roads', type=_within(0, 100, int), default=0, help='straight roads (2 m '
                     'dark bands) across the ground, for the line-based estimator (default 0)')
    sim.add_argument('--pose-origin', choices=('ground', 'first_camera'), default='ground',
                     help='pose frame origin: on the ground below the first camera, or at it '
                     '(as VIO odometry starts)')
    sim.add_argument('--frame-overlap', type=_within(0.3, 0.95),
                     default=0.85, help='forward overlap of '
                     'consecutive images (default 0.85; photo surveys 0.6-0.7)')
    sim.add_argument('--frame-period-s', type=_within(0.01, 60),
                     default=1.0, help='time between images, s')
    sim.add_argument('--texture-contrast', type=_within(0.05, 5),
                     default=1.0, help='terrain contrast '
                     'factor (below 1: low-texture fields)')
    sim.add_argument('--terrain', choices=('mixed', 'fields'), default='mixed',
                     help="ground texture: 'mixed' (rich at every scale) or 'fields' "
                     '(farmland: fields with faint stripes between dark tracks; default mixed)')
    sim.add_argument('--line-delay-us', type=_within(0, 1000),
                     default=0.0, help='rolling shutter: '
                     'readout delay per image row, microseconds (0: global shutter; about '
                     '30 for a consumer drone camera at 1280x960)')
    sim.add_argument('--change-at-frame', type=_within(1, 2000, int),
                     help='the lens changes at this frame index '
                     '(0 = first frame; with --corner-px-after): a knock in flight')
    sim.add_argument('--corner-px-after', type=_within(-100, 100),
                     help='corner distortion in px (paper sign) '
                     'of the frames from --change-at-frame on; the truth file gives both lenses')
    sim.add_argument('--start-utc', type=_utc_ns, help='time of the first frame, ISO 8601 (UTC '
                     'unless a zone is given; default 2023-11-14T22:13:20Z): flights of a fleet')
    sim.add_argument('--camera-frame', default='camera_optical', help='frame id of the images and '
                     'the CameraInfo (default camera_optical): the camera of a fleet')
    sim.add_argument('--storage', choices=STORAGES, default='mcap', help='rosbag2 mcap or '
                     'sqlite3 folder, or a ROS 1 .bag file (default mcap)')
    sim.add_argument('--encoding', choices=IMAGE_ENCODINGS + COMPRESSED_FORMATS,
                     help='Image encoding on /camera/image_raw, or jpeg/png as CompressedImage '
                     'on /camera/image_raw/compressed (default mono8)')
    sim.add_argument('--compressed', action='store_true', help='same as --encoding jpeg')
    sim.set_defaults(func=_simulate)

    rep = sub.add_parser('replay', help='run bags through the monitor, write summary and report',
                         description='Replay bags (ROS 1 .bag, ROS 2 sqlite3 or mcap) through the '
                         'monitor pipeline. Per bag: summary.json, estimates.csv (one row per '
                         'keyframe pair), report.html with SVG plots, optionally a results bag. '
                         'Topics are found automatically when unambiguous. Several bags run in '
                         'parallel processes (--jobs) or on a Dask cluster (--engine dask), '
                         'one folder each under --out, with OUT/index.json and the fleet '
                         'summary (OUT/index.html, fleet.csv, fleet.svg: each camera\'s '
                         'distortion across flights). A bag given as a URL (s3://..., any '
                         'fsspec URL) is copied by its worker. A bag whose folder already holds '
                         'its summary of the same input and parameters is skipped (resume) '
                         'unless --force. Exit status 1 when a bag failed (the others are '
                         'still written). ' + CONVENTION_HELP)
    rep.add_argument('bags', nargs='+', metavar='BAG')
    _topic_options(rep)
    rep.add_argument('--params', help='ROS 2 parameter file (config/monitor.yaml layout)')
    rep.add_argument('--out', help='output folder (default out/<bag name>; with several bags '
                     'the root of one folder per bag, default out)')
    rep.add_argument('--jobs', type=_within(1, 256, int),
                     default=1, help='bags processed in parallel (default 1): worker '
                     'processes of the local pool, or of the local Dask cluster')
    rep.add_argument('--engine', choices=ENGINES, default='local', help='where several bags '
                     'run: this machine\'s process pool (local, default) or Dask distributed '
                     '(dask, pip install radist_ros[dask]; README, Fleet scale)')
    rep.add_argument('--address', help='with --engine dask: the scheduler of a running cluster '
                     '(tcp://host:8786); without, a local cluster of --jobs workers')
    rep.add_argument('--force', action='store_true', help='replay every bag, even those whose '
                     'folder holds a summary of the same input')
    rep.add_argument('--camera-key', default='frame_id', help='how the fleet summary tells '
                     'cameras apart: frame_id (CameraInfo header, default), folder (the bag\'s '
                     'folder) or regex:PATTERN (its first group in the bag path)')
    rep.add_argument('--write-bag', metavar='OUT', help='write /radist/estimate, '
                     '/radist/relative_orientation and /radist/detected (radist_msgs types) as '
                     'a rosbag2 (mcap) at OUT; with several bags, at <bag folder>/OUT')
    rep.add_argument('--quiet', action='store_true', help='no progress bar (it is off anyway '
                     'when stderr is not a terminal)')
    rep.set_defaults(func=_replay)
    ins = sub.add_parser('inspect', help='list a bag\'s topics and what replay would use',
                         description='List the topics of a bag with types, counts and rates, '
                         'and say which image, pose and camera_info topics replay would use.')
    ins.add_argument('bag')
    _topic_options(ins)
    ins.set_defaults(func=_inspect)

    tab = sub.add_parser('from-orientation', help='kappa1 from an existing continuous relative '
                         'orientation table', description='Read a CSV with columns image,bx,by,'
                         'bz,phi,omega,kappa (cumulative against the first image, angles in rad, '
                         'as Duan Table I) and print, for every n, kappa1 from (b_z)_n and '
                         '(phi)_n by eq. (11) and the detection verdict. kappa1 is in the '
                         'units of the table (1 / unit^2) with the paper\'s sign.')
    tab.add_argument('table')
    tab.add_argument('--focal', type=_positive, required=True, help='focal length f, table units')
    tab.add_argument('--baseline', type=_positive, required=True, help='per-pair baseline b, '
                     'table units')
    tab.add_argument('--corner-radius', type=_positive, help='image corner radius, table units '
                     '(with --pixel-size enables the corner-size criterion)')
    tab.add_argument('--pixel-size', type=_positive, help='table units per pixel')
    tab.add_argument('--params', help='ROS 2 parameter file for the detection thresholds')
    tab.add_argument('--json', action='store_true', help='one JSON object per line')
    tab.set_defaults(func=_from_orientation)
    imp = sub.add_parser('import-images', help='build a rosbag2 from geotagged JPEGs',
                         description='Write a folder of geotagged drone JPEGs as a rosbag2 that '
                         'replay reads like any bag: CompressedImage per file, CameraInfo from '
                         'the EXIF focal length and the sensor width (EXIF FocalPlaneXResolution, '
                         'a table of common drone cameras, or --sensor-width-mm), PoseStamped of '
                         'the '
                         'camera optical frame in a local ENU frame (origin on the ground below '
                         'the first photo) from EXIF GPS and the DJI gimbal / flight or senseFly '
                         'XMP attitude. Capture times (EXIF DateTimeOriginal) are taken as UTC.')
    imp.add_argument('folder')
    imp.add_argument('--out', required=True, help='bag to create')
    imp.add_argument('--width', type=_within(64, 10000, int),
                     help='resize to this width in px (default: keep the '
                     'original JPEG bytes)')
    imp.add_argument('--sensor-width-mm', type=_within(0.5, 100),
                     help='sensor width, mm (overrides '
                     'EXIF and the table)')
    imp.add_argument('--ground-alt-m', type=_within(-1000, 10000),
                     help='ground altitude in the GPS altitude '
                     'reference, m (default: first photo altitude minus its DJI '
                     'RelativeAltitude)')
    imp.add_argument('--storage', choices=STORAGES, default='mcap')
    imp.set_defaults(func=_import_images)

    mon = sub.add_parser('monitor', help='run the live monitor node (rclpy)',
                         description='The radist monitor node, as `ros2 run radist_ros monitor`: '
                         'subscribes image, camera_info and pose, publishes ~/estimate, '
                         '~/relative_orientation, ~/detected, ~/camera_info and /diagnostics. '
                         'Parameters and remapping after --ros-args (-p, --params-file, -r). '
                         + CONVENTION_HELP)
    mon.set_defaults(func=_monitor)

    ply = sub.add_parser('play', help='publish a bag onto live topics with its timing',
                         description='Publish a recorded bag (ROS 1, ROS 2 sqlite3 or mcap) onto '
                         'live ROS 2 topics with the original timing, like ros2 bag play. '
                         'ROS options after --ros-args.')
    ply.add_argument('bag')
    ply.add_argument('--rate', type=_within(0.001, 1000),
                     default=1.0, help='speed factor (default 1)')
    ply.add_argument('--topics', nargs='+', help='only these topics')
    ply.add_argument('--loop', action='store_true', help='start again at the end')
    ply.add_argument('--wait-s', type=_within(0, 3600),
                     default=2.0, help='wait up to this long for every '
                     'topic to have a subscriber before playing (s, default 2)')
    ply.add_argument('--reliability', choices=('reliable', 'best_effort'), default='reliable',
                     help='QoS of the publishers: reliable (default, as ros2 bag play) or '
                     'best_effort (as most camera drivers and MAVROS)')
    ply.set_defaults(func=_play)
    _state_ranges(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """
    Run ``radist`` with ``argv`` (default: the command line's); return its exit code.

    A replay draws its report's plots in a worker process (:func:`~radist_ros.offline.plots.
    plot_workers`): started here, before the parser brings in the pipeline, so that the
    worker's imports (matplotlib's 0.4 s) run beside this process's.
    """
    from .offline.plots import plot_workers

    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    with plot_workers() if argv[:1] == ['replay'] else nullcontext() as workers:
        from .bags.io import BagError
        from .offline.table import TableError

        args = build_parser().parse_args(argv[:len(argv) - len(ros_args)])
        args.ros_args, args.plot_workers = ros_args, workers
        try:
            return args.func(args)
        except (UserError, BagError, ParamsError, TableError, OSError) as err:
            print(f'radist: error: {err}', file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print('radist: interrupted', file=sys.stderr)
            return 130


def run() -> None:
    """
    Run ``radist`` as a program (the console script, ``python -m radist_ros``) and exit.

    Every object lives until the process ends, so the interpreter's last garbage collection
    at exit only walks them (0.06 s after a replay): frozen, they are skipped. ``main`` itself
    leaves the collector alone (tests call it in one long process).
    """
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == '__main__':
    run()
