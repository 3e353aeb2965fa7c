"""
Geotagged survey photos: EXIF and XMP tags to camera intrinsics and an ENU camera pose.

What a drone writes into each JPEG, and how it is read here:

- EXIF GPS latitude / longitude (WGS84) and altitude; DateTimeOriginal (+ SubSecTimeOriginal),
  a local clock without a time zone, taken as UTC; FocalLength (mm), FocalPlaneXResolution when
  the camera writes it (scaled from ExifImageWidth to the stored width: resized photos keep it),
  Model.
- DJI XMP ``drone-dji:`` GimbalYaw/Pitch/RollDegree (the camera's own attitude: yaw clockwise
  from north, pitch -90 = nadir, roll about the viewing direction), Flight*Degree (the airframe)
  and RelativeAltitude (m above the take-off point). XMP ``Camera:Yaw/Pitch/Roll`` (namespace
  ``http://pix4d.com/camera/1.0/``) is read with the gimbal's meaning.
- senseFly eMotion XMP (``http://ns.sensefly.com/sensefly/1.0/``): ``Heading``, ``PitchAngle``,
  ``RollAngle`` of the *airframe* (no gimbal: the camera is taken as fixed, looking down with
  the image top towards the nose) and ``Height`` (m above take-off, used like RelativeAltitude).
  These are the autopilot's angles, several degrees off what the images show: the pipeline
  checks them against the image rotations before using them.

XMP is parsed as XML (:func:`_xmp`), by namespace URI, whatever prefix a file declares.

Frames: the pose is the camera optical frame (x right, y down, z forward) in a local ENU frame
whose origin is the first image's horizontal position on the ground (its altitude minus its
RelativeAltitude, or a ground altitude the caller gives), so ``z`` is the height above ground.
Gimbal angles are DJI's NED Tait-Bryan ZYX: ``R_ned_from_frd = Rz(yaw) Ry(pitch) Rx(roll)``.
"""

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from xml.etree import ElementTree

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ..bags import io as bagio
from ..bags.messages import CAMERA_INFO_TYPE, COMPRESSED_TYPE, POSE_TYPES
from ..core.conventions import camera_matrix

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3
ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FRD_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

# Sensor widths (mm) of common drone cameras, by EXIF Model, for cameras that do not write
# FocalPlaneXResolution. Width of the full sensor; a 16:9 mode crops height only.
SENSOR_WIDTH_MM = {
    'FC300S': 6.17, 'FC300X': 6.17, 'FC300C': 6.17,      # Phantom 3 Pro/Adv/Std, 1/2.3"
    'FC330': 6.17, 'FC220': 6.17, 'FC7203': 6.17,       # Phantom 4, Mavic Pro, Mini
    'FC6310': 13.2, 'FC6310S': 13.2, 'L1D-20c': 13.2,   # Phantom 4 Pro (V2), Mavic 2 Pro, 1"
    'FC6520': 17.3,                                     # Zenmuse X5S, 4/3"
    'FC3170': 6.4, 'FC3411': 6.4,                       # Mavic Air 2, Air 2S (1/2")
    'SODA': 13.2, 'S.O.D.A.': 13.2,                     # senseFly S.O.D.A., 1"
}

_EXIF_IFD, _GPS_IFD = 0x8769, 0x8825
# XMP namespaces read, by URI (the prefix a file declares may differ), with the prefix the keys
# of the tag dictionary use
XMP_NAMESPACES = {
    'http://www.dji.com/drone-dji/1.0/': 'drone-dji',
    'http://ns.sensefly.com/sensefly/1.0/': 'sensefly',  # eMotion: the airframe's attitude
    'http://pix4d.com/camera/1.0/': 'Camera',            # Camera:Yaw/Pitch/Roll (S.O.D.A.)
}


class GeotagError(ValueError):
    """A photo whose tags cannot give a pose or intrinsics; the message says which tag."""


@dataclass(frozen=True)
class PhotoTags:
    """What one photo's tags say (angles in degrees, lengths in metres or mm as named)."""

    path: Path
    width_px: int
    height_px: int
    stamp_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    relative_alt_m: float | None
    focal_mm: float | None
    focal_plane_px_per_mm: float | None  # of the image as stored
    model: str
    # yaw, pitch, roll of the camera (gimbal), or heading, pitch, roll of the airframe
    attitude_deg: tuple[float, float, float] | None
    attitude_source: str


def _dms(values, ref: str) -> float:
    deg = float(values[0]) + float(values[1]) / 60.0 + float(values[2]) / 3600.0
    return -deg if ref in ('S', 'W') else deg


def _xmp(packet: bytes | str | None) -> dict[str, float]:
    """
    Read the numeric tags of :data:`XMP_NAMESPACES` from an XMP packet, parsed as XML.

    Numeric tags of the namespaces in :data:`XMP_NAMESPACES`, as ``'prefix:Name'``, from an
    XMP packet, parsed as XML (attributes and element text alike); {} when there is none.
    """
    if not packet:
        return {}
    text = packet.encode() if isinstance(packet, str) else packet
    start, end = text.find(b'<x:xmpmeta'), text.rfind(b'</x:xmpmeta>')
    try:
        root = ElementTree.fromstring(text[start:end + len(b'</x:xmpmeta>')]
                                      if start >= 0 and end >= 0 else text)
    except ElementTree.ParseError:
        return {}
    tags = {}
    for element in root.iter():
        items = list(element.attrib.items())
        if element.text and element.text.strip():
            items.append((element.tag, element.text.strip()))
        for key, value in items:
            uri, _, name = key[1:].partition('}') if key.startswith('{') else ('', '', key)
            if uri in XMP_NAMESPACES:
                try:
                    tags[f'{XMP_NAMESPACES[uri]}:{name}'] = float(value)
                except ValueError:
                    continue
    return tags


def _attitude(xmp: dict[str, float]) -> tuple[tuple[float, float, float] | None, str]:
    for prefix, source in (('drone-dji:Gimbal', 'dji_gimbal'), ('Camera:', 'sensefly_camera')):
        keys = [f'{prefix}{a}{"Degree" if source == "dji_gimbal" else ""}'
                for a in ('Yaw', 'Pitch', 'Roll')]
        if all(k in xmp for k in keys):
            return tuple(xmp[k] for k in keys), source
    flight = [f'drone-dji:Flight{a}Degree' for a in ('Yaw', 'Pitch', 'Roll')]
    if flight[0] in xmp:  # airframe heading only, camera assumed nadir (a gimbal holds it)
        return (xmp[flight[0]], -90.0, 0.0), 'dji_flight_yaw_nadir_assumed'
    airframe = [f'sensefly:{a}' for a in ('Heading', 'PitchAngle', 'RollAngle')]
    if all(k in xmp for k in airframe):  # no gimbal: the camera is fixed in the airframe
        return tuple(xmp[k] for k in airframe), 'sensefly_airframe'
    return None, 'unknown'


def read_tags(path: Path) -> PhotoTags:
    """Read one photo's EXIF (Pillow) and XMP (DJI / senseFly attributes) tags."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            width, height = image.size
            exif = image.getexif()
            xmp_packet = image.info.get('xmp')
    except (OSError, UnidentifiedImageError) as err:
        raise GeotagError(f'{path.name}: not a readable image ({err})') from err
    sub, gps = exif.get_ifd(_EXIF_IFD), exif.get_ifd(_GPS_IFD)
    if not gps or 2 not in gps or 4 not in gps:
        raise GeotagError(f'{path.name}: no EXIF GPS position')
    when = sub.get(0x9003) or exif.get(0x0132)
    if not when:
        raise GeotagError(f'{path.name}: no EXIF DateTimeOriginal')
    stamp = datetime.strptime(str(when).strip(), '%Y:%m:%d %H:%M:%S').replace(
        tzinfo=UTC)
    subsec = str(sub.get(0x9291, '') or '').strip()
    stamp_ns = int(stamp.timestamp()) * 10**9 + (
        int(float('0.' + subsec) * 1e9) if subsec.isdigit() else 0)
    alt = float(gps.get(6, 0.0)) * (-1.0 if gps.get(5, 0) in (1, b'\x01') else 1.0)
    plane = None
    if 0xA20E in sub and sub.get(0xA210) in (2, 3, 4):  # px per inch / cm / mm
        plane = float(sub[0xA20E]) / {2: 25.4, 3: 10.0, 4: 1.0}[sub[0xA210]]
        # the resolution is that of the frame the camera wrote (ExifImageWidth); a photo
        # resized afterwards keeps the tag (Seneca: 4000 px in EXIF, 3600 px stored, so the
        # focal would come out 11 % long)
        exif_width = float(sub.get(0xA002, 0) or 0)
        if exif_width > 0:
            plane *= width / exif_width
    xmp = _xmp(xmp_packet)
    attitude, source = _attitude(xmp)
    return PhotoTags(
        path=path, width_px=width, height_px=height, stamp_ns=stamp_ns,
        lat_deg=_dms(gps[2], gps.get(1, 'N')), lon_deg=_dms(gps[4], gps.get(3, 'E')), alt_m=alt,
        relative_alt_m=xmp.get('drone-dji:RelativeAltitude', xmp.get('sensefly:Height')),
        focal_mm=float(sub[0x920A]) if 0x920A in sub else None,
        focal_plane_px_per_mm=plane, model=str(exif.get(0x0110, '')).strip('\x00 '),
        attitude_deg=attitude, attitude_source=source)


def focal_px(tags: PhotoTags, sensor_width_mm: float | None = None) -> tuple[float, str]:
    """Focal length in pixels of the image as stored, and how it was found."""
    if tags.focal_mm is None:
        raise GeotagError(f'{tags.path.name}: no EXIF FocalLength')
    if sensor_width_mm:
        return tags.focal_mm / sensor_width_mm * tags.width_px, 'sensor width given'
    if tags.focal_plane_px_per_mm:
        return tags.focal_mm * tags.focal_plane_px_per_mm, 'EXIF FocalPlaneXResolution'
    if tags.model in SENSOR_WIDTH_MM:
        return (tags.focal_mm / SENSOR_WIDTH_MM[tags.model] * tags.width_px,
                f'sensor width table ({tags.model}: {SENSOR_WIDTH_MM[tags.model]} mm)')
    raise GeotagError(f'{tags.path.name}: camera {tags.model!r} not in the sensor width table; '
                      'give the sensor width in mm')


def ecef_from_geodetic(lat_deg, lon_deg, alt_m) -> np.ndarray:
    """WGS84 geodetic (deg, deg, m above the ellipsoid) to ECEF (m)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat)**2)
    return np.array([(n + alt_m) * np.cos(lat) * np.cos(lon),
                     (n + alt_m) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - WGS84_E2) + alt_m) * np.sin(lat)])


def enu_from_geodetic(lat_deg, lon_deg, alt_m, origin: tuple[float, float, float]) -> np.ndarray:
    """Local east-north-up coordinates (m) of a geodetic point about ``origin`` (lat, lon, alt)."""
    lat0, lon0 = np.radians(origin[0]), np.radians(origin[1])
    d = ecef_from_geodetic(lat_deg, lon_deg, alt_m) - ecef_from_geodetic(*origin)
    east = np.array([-np.sin(lon0), np.cos(lon0), 0.0])
    north = np.array([-np.sin(lat0) * np.cos(lon0), -np.sin(lat0) * np.sin(lon0), np.cos(lat0)])
    up = np.array([np.cos(lat0) * np.cos(lon0), np.cos(lat0) * np.sin(lon0), np.sin(lat0)])
    return np.array([east @ d, north @ d, up @ d])


def map_from_optical(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """
    Return the ENU-from-optical rotation of a camera with DJI gimbal angles.

    ENU-from-optical rotation of a camera with DJI gimbal angles (yaw clockwise from north,
    pitch -90 = looking straight down with the image top towards ``yaw``).
    """
    ned_from_frd = Rotation.from_euler('ZYX', [yaw_deg, pitch_deg, roll_deg],
                                       degrees=True).as_matrix()
    return ENU_FROM_NED @ ned_from_frd @ FRD_FROM_OPTICAL


def airframe_map_from_optical(heading_deg: float, pitch_deg: float,
                              roll_deg: float) -> np.ndarray:
    """
    Return the ENU-from-optical rotation of a camera fixed in the airframe.

    ENU-from-optical rotation of a camera fixed in the airframe, looking straight down with
    the image top towards the nose, from the airframe's NED Tait-Bryan angles (heading
    clockwise from north, pitch nose up, roll right wing down).
    """
    ned_from_body = Rotation.from_euler('ZYX', [heading_deg, pitch_deg, roll_deg],
                                        degrees=True).as_matrix()
    body_from_camera = Rotation.from_euler('Y', -90.0, degrees=True).as_matrix()  # look down
    return ENU_FROM_NED @ ned_from_body @ body_from_camera @ FRD_FROM_OPTICAL


def camera_map_from_optical(tags: PhotoTags) -> np.ndarray:
    """Return the photo's camera rotation (ENU from optical) by where its attitude came from."""
    if tags.attitude_source == 'sensefly_airframe':
        return airframe_map_from_optical(*tags.attitude_deg)
    return map_from_optical(*tags.attitude_deg)


IMAGE_SUFFIXES = ('.jpg', '.jpeg')
# the attitude sigma written into the poses, by the attitude's source: a fixed wing's airframe
# attitude (no gimbal; the autopilot's estimate at the shutter) is degrees off what its photos
# show (Seneca B: a relative tilt of 13.5 deg between photos whose tags differ by 7). Gimbal
# attitudes state none: the monitor's attitude_accuracy_deg holds for them
ATTITUDE_SIGMA_DEG = {'sensefly_airframe': 3.0}
# the orientation written for a photo without attitude tags (marked unknown in its pose)
NADIR_PLACEHOLDER = np.diag([1.0, -1.0, -1.0])  # map_from_optical: x east, y south, z down
TOPICS = {'image': '/camera/image_raw/compressed', 'camera_info': '/camera/camera_info',
          'pose': '/camera/pose'}


def import_images(folder: Path, out: Path, width_px: int | None = None,
                  sensor_width_mm: float | None = None, ground_alt_m: float | None = None,
                  storage: str = 'mcap', quality: int = 95) -> dict:
    """
    Write a folder of geotagged JPEGs as a bag; return what was imported.

    Per photo, in time order, all stamped with its capture time: CompressedImage (the file's
    own bytes, or re-encoded at ``width_px``), CameraInfo (fx = fy from the EXIF focal length,
    principal point at the centre, D zero) and PoseStamped (camera optical frame in ENU).
    Photos without a usable pose are skipped and listed with the reason.
    """
    files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise GeotagError(f'{folder}: no .jpg files')
    photos, skipped = [], {}
    for path in files:
        try:
            photos.append(read_tags(path))
        except GeotagError as err:
            skipped[path.name] = str(err)
    if not photos:
        raise GeotagError(f'{folder}: no photo with a position '
                          f'({next(iter(skipped.values()))})')
    photos.sort(key=lambda t: (t.stamp_ns, t.path.name))
    first = photos[0]
    if ground_alt_m is None:
        if first.relative_alt_m is None:
            raise GeotagError('no RelativeAltitude tag: give the ground altitude (m, in the GPS '
                              'altitude reference)')
        ground_alt_m = first.alt_m - first.relative_alt_m
    origin = (first.lat_deg, first.lon_deg, ground_alt_m)
    f_full, focal_source = focal_px(first, sensor_width_mm)
    # photos without attitude tags (compact cameras with GPS) keep their positions; their
    # poses say the orientation is unknown and carry a nadir, north-up placeholder. Poses
    # with a covariance also state the sigma of an airframe's attitude
    with_covariance = any(tags.attitude_deg is None or
                          tags.attitude_source in ATTITUDE_SIGMA_DEG for tags in photos)
    last_ns, imported = None, []
    with bagio.BagWriter(out, storage) as writer:
        writer.set_custom_data('radist.enu_origin_lat_lon_alt',
                               ' '.join(f'{v:.9f}' for v in origin))
        for tags in photos:
            stamp = tags.stamp_ns if last_ns is None else max(tags.stamp_ns, last_ns + 1_000_000)
            last_ns = stamp
            scale = width_px / tags.width_px if width_px else 1.0
            data = tags.path.read_bytes()
            w, h = round(tags.width_px * scale), round(tags.height_px * scale)
            if scale != 1.0:
                image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
                image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
                data = cv2.imencode('.jpg', image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1]
            f = f_full * scale
            K = camera_matrix(f, f, (w - 1) / 2, (h - 1) / 2)
            position = enu_from_geodetic(tags.lat_deg, tags.lon_deg, tags.alt_m, origin)
            known = tags.attitude_deg is not None
            rotation = camera_map_from_optical(tags) if known else NADIR_PLACEHOLDER
            writer.write(TOPICS['camera_info'], CAMERA_INFO_TYPE, stamp,
                         bagio.camera_info_msg(stamp, w, h, K))
            writer.write(TOPICS['pose'], POSE_TYPES[1] if with_covariance else POSE_TYPES[0],
                         stamp, bagio.pose_msg(
                             stamp, position, rotation,
                             attitude_known=known if with_covariance else None,
                             attitude_sigma_deg=ATTITUDE_SIGMA_DEG.get(tags.attitude_source)))
            writer.write(TOPICS['image'], COMPRESSED_TYPE, stamp,
                         bagio.encoded_image_msg(stamp, bytes(data)))
            imported.append({'file': tags.path.name, 'stamp_ns': stamp,
                             'enu_m': [round(float(v), 3) for v in position],
                             'attitude_deg': list(tags.attitude_deg) if known else None,
                             'attitude_source': tags.attitude_source})
    # the pixel pitch of the stored image: EXIF FocalLength (mm) over the focal length in px
    result = {'bag': str(out), 'images': len(imported), 'skipped': skipped,
              'width_px': w, 'height_px': h, 'focal_px': f, 'focal_source': focal_source,
              'pixel_size_um': first.focal_mm / f * 1000.0,
              'origin_lat_lon_alt': list(origin), 'photos': imported}
    photos_path(out).write_text(json.dumps(result, indent=1))
    return result


def photos_path(bag: Path) -> Path:
    """
    Return the side table of an imported bag, ``<bag>.photos.json`` beside it.

    The ENU origin and each photo's file, stamp, position and attitude, so results can name the
    files.
    """
    return Path(str(bag).rstrip('/') + '.photos.json')


def _photo_table(bag: Path) -> dict:
    """Read the side table of an imported bag, or an empty dict (other bags, unreadable)."""
    try:
        table = json.loads(photos_path(bag).read_text())
    except (OSError, ValueError):
        return {}
    return table if isinstance(table, dict) else {}


def photo_names(bag: Path) -> dict[int, str]:
    """Stamp (ns) -> file name of each photo of an imported bag; empty for other bags."""
    try:
        return {int(p['stamp_ns']): str(p['file']) for p in _photo_table(bag).get('photos', [])}
    except (KeyError, TypeError, ValueError):
        return {}


def pixel_size_um(bag: Path) -> float | None:
    """Return the pixel pitch (um at the sensor) of an imported bag's images, None if unknown."""
    value = _photo_table(bag).get('pixel_size_um')
    return float(value) if isinstance(value, int | float) and value > 0 else None
