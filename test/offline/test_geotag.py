"""
Import of geotagged photos.

ENU and attitude against closed forms, tags of real JPEGs written by Pillow, the import into a real
bag, and the Brighton Beach survey when its data is present.
"""

import dataclasses
import json
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import DATA, TOL
from PIL import Image
from rosbags.highlevel import AnyReader

from radist_ros.bags.messages import POSE_TYPES, attitude_unknown, pose_from_msg
from radist_ros.cli import main
from radist_ros.offline import geotag
from radist_ros.offline.geotag import (
    GeotagError,
    enu_from_geodetic,
    focal_px,
    import_images,
    map_from_optical,
    photo_names,
    pixel_size_um,
    read_tags,
)

BRIGHTON = DATA / 'brighton_beach'
XMP = ('<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF '
       'xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#"><rdf:Description '
       'xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/" drone-dji:RelativeAltitude="+{rel}" '
       'drone-dji:GimbalRollDegree="+0.00" drone-dji:GimbalYawDegree="{yaw}" '
       'drone-dji:GimbalPitchDegree="-90.00"/></rdf:RDF></x:xmpmeta>')


SENSEFLY_XMP = ('<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF '
                'xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#"><rdf:Description '
                'xmlns:sensefly="http://ns.sensefly.com/sensefly/1.0/" '
                'sensefly:RollAngle="-4.5" sensefly:PitchAngle="7.0" '
                'sensefly:Heading="{yaw}"/></rdf:RDF></x:xmpmeta>')


def write_photo(path, lat, lon, alt, when, yaw=45.0, rel=40.0, gps=True, model='FC300S',
                xmp=True, xmp_template=XMP):
    rng = np.random.default_rng(zlib.crc32(path.name.encode()))
    img = Image.fromarray((rng.random((90, 160, 3)) * 255).astype(np.uint8))
    exif = Image.Exif()
    exif[0x0110] = model
    sub = exif.get_ifd(0x8769)
    sub[0x9003], sub[0x920A] = when, 3.61
    if gps:
        g = exif.get_ifd(0x8825)
        g[1], g[3] = ('N' if lat >= 0 else 'S'), ('E' if lon >= 0 else 'W')
        for key, value in ((2, abs(lat)), (4, abs(lon))):
            deg, rest = divmod(value * 3600, 3600)
            g[key] = (deg, *divmod(rest, 60))
        g[5], g[6] = 0, alt  # altitude reference 0 = above sea level
    img.save(path, exif=exif,
             **({'xmp': xmp_template.format(rel=rel, yaw=yaw).encode()} if xmp else {}))
    return path


def test_enu_closed_forms():
    origin = (46.8, -92.0, 100.0)
    assert enu_from_geodetic(*origin, origin) == pytest.approx([0, 0, 0], abs=TOL['enu_m'])
    up = enu_from_geodetic(46.8, -92.0, 140.0, origin)
    assert up == pytest.approx([0, 0, 40.0], abs=TOL['enu_m'])
    # one arc-second of latitude: M * pi / 648000 with the WGS84 meridian radius M at 46.8 deg
    a, e2, lat = 6378137.0, 6.69437999014e-3, np.radians(46.8)
    meridian = a * (1 - e2) / (1 - e2 * np.sin(lat)**2)**1.5
    north = enu_from_geodetic(46.8 + 1 / 3600, -92.0, 100.0, origin)
    assert north[1] == pytest.approx((meridian + 100.0) * np.pi / 648000, rel=TOL['enu_rel'])
    assert abs(north[0]) < 1e-6 and abs(north[2]) < 1e-3  # curvature drop only


def test_gimbal_attitude_frames():
    """Pitch -90: optical z down; the image top (-y) points along the yaw (clockwise from N)."""
    for yaw, top in ((0.0, [0, 1, 0]), (90.0, [1, 0, 0]), (45.0, [0.7071068, 0.7071068, 0])):
        R = map_from_optical(yaw, -90.0, 0.0)
        assert R @ [0, 0, 1] == pytest.approx([0, 0, -1], abs=TOL['geometry'])
        assert R @ [0, -1, 0] == pytest.approx(top, abs=TOL['rotation_deg_rounding'])
        assert np.linalg.det(R) == pytest.approx(1.0)
    # pitch 0, yaw 90: looking east, image right = south
    R = map_from_optical(90.0, 0.0, 0.0)
    assert R @ [0, 0, 1] == pytest.approx([1, 0, 0], abs=TOL['geometry'])
    assert R @ [1, 0, 0] == pytest.approx([0, -1, 0], abs=TOL['geometry'])


def test_tags_of_a_written_jpeg(tmp_path):
    path = write_photo(tmp_path / 'a.jpg', 46.842607, -91.994560, 198.3, '2016:06:23 16:31:59',
                       yaw=-132.0, rel=39.8)
    tags = read_tags(path)
    assert (tags.lat_deg, tags.lon_deg) == pytest.approx((46.842607, -91.994560),
                                                         abs=TOL['exif_deg'])
    assert tags.alt_m == pytest.approx(198.3) and tags.relative_alt_m == pytest.approx(39.8)
    assert tags.attitude_deg == (-132.0, -90.0, 0.0) and tags.attitude_source == 'dji_gimbal'
    assert tags.stamp_ns == 1466699519 * 10**9  # 2016-06-23 16:31:59 taken as UTC
    f, how = focal_px(tags)
    assert f == pytest.approx(3.61 / 6.17 * 160) and 'FC300S' in how
    assert focal_px(tags, sensor_width_mm=5.0)[0] == pytest.approx(3.61 / 5.0 * 160)
    unknown = read_tags(write_photo(tmp_path / 'b.jpg', 1, 1, 1, '2016:06:23 16:31:59',
                                    model='XYZ'))
    with pytest.raises(GeotagError, match='sensor width'):
        focal_px(unknown)


def test_import_folder_into_a_bag(tmp_path, capsys, monkeypatch):
    from radist_ros.offline import replay
    from radist_ros.offline.report import write_report

    drawn = []  # what the report is given to draw
    monkeypatch.setattr(replay, 'write_report',
                        lambda data, *args: drawn.append(data) or write_report(data, *args))
    folder = tmp_path / 'photos'
    folder.mkdir()
    lat0, lon0 = 46.8426, -91.9945
    for i in range(4):  # 10 m apart to the north, 7 s apart
        write_photo(folder / f'IMG_{i}.JPG', lat0 + i * 10 / 111_180, lon0, 198.0,
                    f'2016:06:23 16:32:{10 + 7 * i:02d}')
    write_photo(folder / 'IMG_nogps.JPG', 0, 0, 0, '2016:06:23 16:33:00', gps=False)
    (folder / 'notes.txt').write_text('not a photo')
    bag = tmp_path / 'bag'
    assert main(['import-images', str(folder), '--out', str(bag)]) == 0
    out = capsys.readouterr().out
    assert 'skipped IMG_nogps.JPG: IMG_nogps.JPG: no EXIF GPS position' in out
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        poses = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic == '/camera/pose']
        info = next(reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                    if c.topic == '/camera/camera_info')
    assert counts == {'/camera/camera_info': 4, '/camera/image_raw/compressed': 4,
                      '/camera/pose': 4}
    north = [p.pose.position.y for p in poses]
    assert np.diff(north) == pytest.approx([10.0] * 3, rel=TOL['exif_position_rel'])
    assert poses[0].pose.position.z == pytest.approx(40.0, abs=TOL['enu_mm'])  # RelativeAltitude
    assert info.k[0] == pytest.approx(3.61 / 6.17 * 160)
    # traceable: the ENU origin in the bag's metadata, each file by stamp in the side table,
    # and a replay names the files it rejected
    custom = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information'][
        'custom_data']
    origin = [float(v) for v in custom['radist.enu_origin_lat_lon_alt'].split()]
    assert origin[:2] == pytest.approx([lat0, lon0], abs=TOL['exif_deg'] * 10)
    names = photo_names(bag)
    assert sorted(names.values()) == [f'IMG_{i}.JPG' for i in range(4)]
    # the pixel pitch: the table's 6.17 mm sensor over 160 px
    assert pixel_size_um(bag) == pytest.approx(6.17 / 160 * 1000, rel=TOL['geometry'])
    main(['replay', str(bag), '--out', str(tmp_path / 'replay'), '--quiet'])
    summary = json.loads((tmp_path / 'replay' / 'summary.json').read_text())
    assert summary['rejected_frames'] and all(r['file'] in names.values()
                                              for r in summary['rejected_frames'])
    assert summary['rejected_frames'][0]['file'] in (tmp_path / 'replay' /
                                                     'report.html').read_text()
    # the report's map names every photo, in flight order
    assert drawn[0].frames_name == [names[stamp] for stamp in sorted(names)]
    assert main(['import-images', str(tmp_path / 'missing'), '--out', str(tmp_path / 'x')]) == 1
    assert 'radist: error:' in capsys.readouterr().err


def test_focal_plane_resolution_follows_a_resize(tmp_path):
    """
    Scale FocalPlaneXResolution from the frame the camera wrote (ExifImageWidth).

    A photo resized to 90 % afterwards (as Seneca's 3600 px JPEGs of a 4000 px frame) has a focal
    of 90 % in pixels, not the full frame's.
    """
    path = write_photo(tmp_path / 'IMG_0.JPG', 46.8, -91.9, 198.0, '2016:06:23 16:32:10')
    with Image.open(path) as image:
        exif = image.getexif()
        sub = exif.get_ifd(0x8769)
        sub[0xA20E], sub[0xA210] = 1000000 / 61, 2  # px per inch of the camera's frame
        sub[0xA002] = round(image.size[0] / 0.9)
        image.save(path, exif=exif)
    tags = read_tags(path)
    per_mm_of_frame = 1000000 / 61 / 25.4
    assert tags.focal_plane_px_per_mm == pytest.approx(
        per_mm_of_frame * tags.width_px / round(tags.width_px / 0.9), rel=TOL['geometry'])
    f, source = focal_px(tags)
    assert f == pytest.approx(3.61 * tags.focal_plane_px_per_mm) and 'FocalPlane' in source


def _import_three_photos(tmp_path, **photo):
    """Import three photos 10 m apart (``photo``: :func:`write_photo` options); their poses."""
    folder = tmp_path / 'photos'
    folder.mkdir()
    for i in range(3):
        write_photo(folder / f'IMG_{i}.JPG', 46.8426 + i * 10 / 111_180, -91.9945, 198.0,
                    f'2016:06:23 16:32:{10 + 7 * i:02d}', **photo)
    imported = import_images(folder, tmp_path / 'bag', ground_alt_m=120.0)
    with AnyReader([tmp_path / 'bag']) as reader:
        poses = [(c.msgtype, reader.deserialize(raw, c.msgtype))
                 for c, _, raw in reader.messages() if c.topic == '/camera/pose']
    return imported, poses


def test_photos_without_attitude_tags_import_with_the_attitude_unknown(tmp_path):
    """
    A compact camera with GPS writes no attitude.

    The photos keep their positions and their poses say the orientation is not measured (rotation
    variance -1).
    """
    imported, poses = _import_three_photos(tmp_path, xmp=False)
    assert imported['images'] == 3 and not imported['skipped']
    assert [p['attitude_source'] for p in imported['photos']] == ['unknown'] * 3
    assert {msgtype for msgtype, _ in poses} == {POSE_TYPES[1]}
    for msgtype, msg in poses:
        assert attitude_unknown(msg.pose.covariance)
        assert pose_from_msg(msg, msgtype)[3] is False
        assert msg.pose.pose.position.z == pytest.approx(78.0, abs=TOL['enu_mm'])


def test_an_airframe_attitude_imports_with_its_sigma(tmp_path):
    """
    A fixed wing's senseFly airframe attitude: known, with a sigma of 3 deg in the covariance.

    The camera has no gimbal and the autopilot's attitude is degrees off what the photos show;
    the monitor allows for that sigma (not its gimbal-grade attitude_accuracy_deg).
    """
    imported, poses = _import_three_photos(tmp_path, xmp_template=SENSEFLY_XMP)
    assert [p['attitude_source'] for p in imported['photos']] == ['sensefly_airframe'] * 3
    assert len(poses) == 3 and {msgtype for msgtype, _ in poses} == {POSE_TYPES[1]}
    for msgtype, msg in poses:
        assert pose_from_msg(msg, msgtype)[3:] == (True, pytest.approx(3.0))


@pytest.mark.slow
@pytest.mark.skipif(not (BRIGHTON / 'images').is_dir(),
                    reason='../shared/data/brighton_beach absent')
def test_brighton_beach_survey(tmp_path):
    """
    18 real photos in three parallel strips, imported and replayed with the defaults.

    Pincushion. The strips are matched side by side and adjusted as one block, with its focal:
    the published correction at the corner is within max(3 px, 15 %) of the COLMAP reference
    of the block at 1600 px (-17.7 px in our sign) and within 2 of its sigmas, and the flag is
    raised. Strip by strip, the adjustment gave -5.5 +- 3.1 px (docs/benchmarks.md).
    """
    from radist_ros.core.conventions import polynomial_profile_px

    bag = tmp_path / 'brighton'
    assert main(['import-images', str(BRIGHTON / 'images'), '--out', str(bag),
                 '--width', '1600']) == 0
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out'), '--quiet']) == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    # the three flight lines, each a strip of several pairs (a pair across a turn may form a
    # strip of its own: the images showed it straight)
    assert len([e for e in summary['strip_estimates'] if e['pairs'] >= 3]) == 3
    ref = json.loads((BRIGHTON / 'info.json').read_text())['colmap_reference']
    corner_px = np.hypot(1599, 899) / 2
    reference = polynomial_profile_px([ref['params']['k1'], ref['params']['k2']],
                                      np.array([corner_px]), ref['params']['f'])[0]
    refined, published = summary['refined_estimate'], summary['published']
    assert refined['reason'].startswith('3 strips adjusted as blocks')
    assert published['source'] == 'adjustment'
    error = abs(published['corner_distortion_px'] - reference)
    assert error <= max(3.0, 0.15 * abs(reference))
    assert error <= 2 * published['corner_distortion_std_px']
    assert published['detected']
    assert (tmp_path / 'out' / 'report.html').exists()


SENECA = DATA / 'seneca'


def seneca_strip(name: str) -> tuple[list[Path], float]:
    """Return a Seneca strip's photos and the COLMAP reference at its 1600 px corner (px)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'scripts'))
    from bench_real import reference_px, seneca_strips  # the real panel's own protocol

    photos = seneca_strips(SENECA)[f'Seneca {name}']
    with Image.open(photos[0]) as image:
        height = round(image.height * 1600 / image.width)
    return photos, float(reference_px(SENECA, np.array([np.hypot(1599, height - 1) / 2]))[0])


def import_and_replay(photos: list[Path], tmp_path: Path) -> dict:
    """Import the photos at 1600 px, replay them with the defaults; return the summary."""
    folder = tmp_path / 'photos'
    folder.mkdir()
    for photo in photos:
        (folder / photo.name).symlink_to(photo.resolve())
    bag = tmp_path / 'bag'
    assert main(['import-images', str(folder), '--out', str(bag), '--width', '1600']) == 0
    assert main(['replay', str(bag), '--out', str(tmp_path / 'out'), '--quiet']) == 0
    return json.loads((tmp_path / 'out' / 'summary.json').read_text())


@pytest.mark.slow
@pytest.mark.skipif(not (SENECA / 'images').is_dir(), reason='../shared/data/seneca absent')
@pytest.mark.parametrize('strip', ['A', 'B', 'C'])
def test_a_seneca_fixed_wing_strip_publishes_the_reference_lens(strip, tmp_path):
    """
    8-9 real photos of a tilted fixed-wing strip, imported and replayed with the defaults.

    The published correction at the corner is within max(3 px, 15 %) of the COLMAP reference
    of the whole block and within 2 of its sigmas, and the flag is raised. Each strip is one
    chain of every photo: a fixed wing's course wanders 12-16 deg between photos (C), and at a
    heading limit of 10 deg C came apart in three chains and out at 17.0 +- 0.9 px; a pitch
    that moved the points against the flight lost a photo of B (``no_parallax``), which came
    out at 21.1 +- 0.65 px, beyond 2 sigma.
    """
    photos, reference = seneca_strip(strip)
    summary = import_and_replay(photos, tmp_path)
    assert summary['strips'] == 1 and summary['pairs'] == len(photos) - 1
    assert not summary['frames_rejected']
    published = summary['published']
    error = abs(published['corner_distortion_px'] - reference)
    assert error <= max(3.0, 0.15 * abs(reference))
    assert error <= 2 * published['corner_distortion_std_px']
    assert published['detected']


@pytest.mark.slow
@pytest.mark.skipif(not (SENECA / 'images').is_dir(), reason='../shared/data/seneca absent')
def test_real_photos_a_second_apart_fall_back_from_tracks_to_descriptors(tmp_path, monkeypatch):
    """
    Seneca strip A re-timed a second apart: tracked first, then described, every pair made.

    Photos less than 2 s apart are tracked (KLT), which these fixed-wing photos defeat (0-18
    tracks per pair where 30 are needed); the pipeline then matches them by descriptors. Without
    the fallback one pair of seven was made and nothing was estimated. The published corner
    (SIFT at the fast photo budget: 25.1 +- 3.9 px) holds the reference within 2 sigma.
    """
    photos, reference = seneca_strip('A')
    names = [p.name for p in photos]
    first_ns = read_tags(photos[0]).stamp_ns

    def a_second_apart(path):
        return dataclasses.replace(read_tags(path), stamp_ns=first_ns + names.index(
            Path(path).name) * 1_000_000_000)

    monkeypatch.setattr(geotag, 'read_tags', a_second_apart)  # the photos' times only
    summary = import_and_replay(photos, tmp_path)
    assert summary['duration_s'] == len(photos) - 1
    assert summary['pairs'] == len(photos) - 1 and summary['strips'] == 1
    published = summary['published']
    assert published['method'].startswith('refined/')
    assert abs(published['corner_distortion_px'] - reference) <= \
        2 * published['corner_distortion_std_px']
