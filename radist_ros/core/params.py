"""
The monitor's parameters: one table shared by the replay CLI and the ROS node.

``config/monitor.yaml`` holds the same names in the ROS 2 ``--params-file`` layout
(``<node>: ros__parameters: {...}``); :func:`load_params_file` reads it without ROS.
"""

from dataclasses import dataclass, make_dataclass
from pathlib import Path

import yaml


class ParamsError(ValueError):
    """A parameter file or value that cannot be used."""


@dataclass(frozen=True)
class ParamSpec:
    """Default, allowed range (inclusive) or choices, and the text a user reads."""

    default: object
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None


SPECS: dict[str, ParamSpec] = {
    # keyframe selection
    'max_tilt_deg': ParamSpec(15.0, 'Largest tilt of the optical axis from nadir for a keyframe '
                              '(deg): fixed wings fly 5-12 deg nose up and roll to 15 deg.',
                              0.0, 30.0),
    'target_overlap': ParamSpec(0.7, 'Forward overlap (0-1) at which the next keyframe is taken.',
                                0.3, 0.95),
    'min_overlap': ParamSpec(0.45, 'Below this overlap with the last keyframe the strip ends '
                             '(0-1).', 0.1, 0.9),
    'max_heading_change_deg': ParamSpec(25.0, 'Change of flight direction or camera yaw that '
                                        'ends a strip (deg): a fixed wing\'s course wanders '
                                        '12-16 deg within a straight strip.', 1.0, 90.0),
    'ground_altitude_m': ParamSpec(0.0, 'Ground height in the pose frame (m): height above '
                                   'ground = pose z - this until the first pair gives it from '
                                   'the images (B / b_x).', -10000.0, 10000.0),
    'max_pose_gap_s': ParamSpec(0.5, 'Largest gap between the poses around an image stamp (s).',
                                0.0, 10.0),
    'max_pending_frames': ParamSpec(8, 'Frames held while their pose has not arrived yet; '
                                    'beyond this the oldest is dropped. Must cover the pose '
                                    'latency times the frame rate.', 1, 1000),
    # features
    'feature_method': ParamSpec('klt', 'How keyframes are matched at video rate: corners '
                                'tracked by pyramidal Lucas-Kanade (klt), or keypoint '
                                'descriptors (sift, orb, akaze). klt uses sift for photos 2 s '
                                'apart or more.',
                                choices=('klt', 'sift', 'orb', 'akaze')),
    'max_features': ParamSpec(800, 'Keypoints per keyframe.', 100, 20000),
    'max_features_photo': ParamSpec(16000, 'Keypoints per keyframe once frames come at photo '
                                    'rate (two frames in a row both keyframes: 60-70 % '
                                    'overlap) 2 s apart or more, detected at full resolution '
                                    'up to 1600 px wide: fewer fall in the shared area, the '
                                    'corners carry kappa1, and there is time for more '
                                    '(frames closer in time: tracked with klt, else 3000 at '
                                    'feature_scale).', 100,
                                    20000),
    'contrast_clip': ParamSpec(3.0, 'CLAHE clip limit (0 = off) for a faint image, one giving '
                               'under half its keypoint budget: detected again after '
                               'contrast normalisation (low-texture fields).', 0.0, 40.0),
    'feature_scale': ParamSpec(0.0, 'Image scale for detection (1 = full resolution); 0 = the '
                               "method's default: 0.5 for KLT corners (a corner is where its "
                               'track starts, exact at any scale), 0.35 for SIFT (it doubles '
                               'the image internally), 1 for ORB (integer-pixel keypoints), '
                               '0.5 for AKAZE.', 0.0, 1.0),
    'ratio_test': ParamSpec(0.8, "Lowe's ratio for descriptor matches.", 0.5, 0.99),
    'ransac_threshold_px': ParamSpec(6.0, 'Epipolar RANSAC threshold (px, full resolution); '
                                     'kept loose so distorted corners survive.', 0.5, 50.0),
    'min_matches': ParamSpec(30, 'Fewest matches for a pair.', 6, 10000),
    # relative orientation and window
    'robust_scale_px': ParamSpec(1.0, 'Soft-L1 scale of the orientation residuals (px).',
                                 0.1, 20.0),
    'window_pairs': ParamSpec(16, 'Pairs kept in the estimation window (bounds memory).', 1, 500),
    'refine_tolerance': ParamSpec(0.1, 'Re-orient a pair when the estimate moved by more than '
                                  'this fraction of kappa1 since its points were corrected.',
                                  0.001, 1.0),
    'refine_max_iterations': ParamSpec(4, 'Re-correct / re-orient rounds per keyframe.', 0, 20),
    # attitude reference
    'use_attitude': ParamSpec(True, 'Use the pose attitude as the phi reference when it is '
                              'accurate enough and agrees with the images.'),
    'attitude_accuracy_deg': ParamSpec(0.1, 'Stated accuracy of the pose attitude per frame '
                                       '(deg, 1 sigma).', 0.0001, 30.0),
    'straight_flight_sigma_deg': ParamSpec(0.2, 'Attitude change between keyframes allowed by '
                                           'the straight, vertical flight assumption (deg).',
                                           0.001, 10.0),
    'use_altitude': ParamSpec(True, 'Use the pose altitude as the b_z reference (subtract '
                              'its height changes) when it agrees with the image scale and '
                              'departs from a straight line beyond its accuracy; else level '
                              'flight or a steady climb is assumed.'),
    'altitude_accuracy_m': ParamSpec(1.0, 'Stated accuracy of the pose altitude over a strip '
                                     '(m, 1 sigma): GPS about 1, RTK or a laser altimeter '
                                     'about 0.05.', 0.001, 1000.0),
    'level_flight_sigma_rel': ParamSpec(0.01, 'Departure of the camera heights from a straight '
                                        'line along a strip (level flight or a steady climb) '
                                        'the adjustment starts from, as a fraction of the '
                                        'height above ground, 1 sigma; it is re-estimated '
                                        'from the images (no lower than 0.01 %).', 1e-5, 1.0),
    'refine_adjustment': ParamSpec(True, 'After a replay, adjust the whole flight (poses, tie '
                                   'points, the correction of refine_model) as a cross-check '
                                   'of the linear trends.'),
    'refine_model': ParamSpec('auto', 'The correction the adjustment fits: auto (kappa1 or '
                              'kappa1+kappa2, by BIC on the same observations), or one of '
                              'kappa1, kappa1+kappa2, hyperbolic, division.',
                              choices=('auto', 'kappa1', 'kappa1+kappa2', 'hyperbolic',
                                       'division')),
    'focal_sigma_rel': ParamSpec(0.0, 'The adjustment also adjusts the focal length, with a '
                                 'prior of this relative sigma about CameraInfo\'s (0 = fixed '
                                 'at it).', 0.0, 1.0),
    'flight_adjustment_max_tracks': ParamSpec(15000, 'Tie points the adjustment of a whole '
                                              'flight after a replay keeps at most (the live '
                                              'window keeps 1500 for its time budget). 1500 '
                                              'replays a 301-frame video-rate flight about 3 '
                                              'times faster; on real strips its corner is less '
                                              'sure than its sigma says.', 30, 100000),
    'focal_uncertainty_rel': ParamSpec(0.02, 'Relative sigma of CameraInfo\'s focal length, '
                                       'carried into the sigma of the adjusted corner while '
                                       'the focal stays fixed (considered, not adjusted: one '
                                       'strip hardly determines it). 0.02 suits a focal from '
                                       'EXIF and a sensor table, about 0.002 a lab '
                                       'calibration.', 0.0, 1.0),
    'compare_models': ParamSpec(False, 'After a replay, adjust the longest strip (up to 16 '
                                'keyframes) with every correction model (kappa1, kappa1+kappa2, '
                                'hyperbolic, division) and choose one by BIC; seconds per bag.'),
    'attitude_check_factor': ParamSpec(3.0, 'Drop the attitude when image and pose rotations '
                                       'differ by more than this many stated sigmas, and the '
                                       'altitude when it departs from the image scale by more '
                                       'than this many expected sigmas.', 1.0, 100.0),
    'model_error_rel': ParamSpec(0.01, 'Type-B uncertainty added to kappa1_std, as a fraction '
                                 'of kappa1 (image-scale baseline, refinement tolerance).',
                                 0.0, 1.0),
    'model_error_corner_px': ParamSpec(0.25, 'Type-B uncertainty added to kappa1_std, as a '
                                       'corner shift (px): residual coupling of rotation and '
                                       'distortion.', 0.0, 100.0),
    # detection
    'detect_p_value': ParamSpec(0.01, 'kappa1 (phi and b_z trends combined) must differ from '
                                'zero below this p-value (two-sided t-test).',
                                1e-9, 0.5),
    'detect_min_r2': ParamSpec(0.5, 'The trends must explain this fraction of the per-pair '
                               'variation.', 0.0, 1.0),
    'detect_min_corner_px': ParamSpec(2.5, 'Smallest corner distortion that counts (px).',
                                      0.0, 1000.0),
    'detect_min_pairs': ParamSpec(3, 'Fewest pairs in the window before a verdict.', 1, 500),
    'hysteresis_on': ParamSpec(2, 'Consecutive passing keyframes that raise the flag.', 1, 100),
    'hysteresis_off': ParamSpec(3, 'Consecutive failing keyframes that clear the flag.', 1, 100),
    # a lens that changes in flight (radist_ros/core/change.py)
    'change_detection': ParamSpec(True, 'Test every new pair for a lens change (CUSUM) and '
                                  'restart the window where one happened.'),
    'change_min_corner_px': ParamSpec(3.0, 'The smallest step of the corner distortion the '
                                      'change test is tuned to catch (px); smaller steps are '
                                      'caught later or not at all.', 0.5, 100.0),
    'change_false_alarms_per_1000': ParamSpec(0.5, 'Upper bound (Lorden) on false change '
                                              'alarms per 1000 keyframes with an unchanged '
                                              'lens; lower means later alarms.', 1e-6, 100.0),
    # intrinsics fallback when no CameraInfo arrives (0 = unset)
    'fx': ParamSpec(0.0, 'Focal length x (px), used when camera_info never comes.', 0.0, 1e6),
    'fy': ParamSpec(0.0, 'Focal length y (px).', 0.0, 1e6),
    'cx': ParamSpec(0.0, 'Principal point x (px).', 0.0, 1e6),
    'cy': ParamSpec(0.0, 'Principal point y (px).', 0.0, 1e6),
    # camera mount: camera optical frame in the pose's child frame
    'mount_xyzw': ParamSpec([0.0, 0.0, 0.0, 1.0], 'Rotation of the camera optical frame in the '
                            'pose frame, quaternion x y z w (identity: the pose is the camera).'),
    'mount_xyz_m': ParamSpec([0.0, 0.0, 0.0], 'Camera position in the pose frame (m).'),
}


Params = make_dataclass('Params', [(name, type(spec.default)) for name, spec in SPECS.items()],
                        frozen=True)
Params.__module__ = __name__  # so that it pickles into replay's worker processes
Params.__doc__ = ('Validated parameter values: one field per entry of SPECS, in its order and of '
                  'the type of its default. Build with make_params.')


def check_value(name: str, value, specs: dict[str, ParamSpec] | None = None):
    """Return ``value`` coerced to the type of the default, or raise :class:`ParamsError`."""
    specs = SPECS if specs is None else specs
    if name not in specs:
        raise ParamsError(f'unknown parameter {name!r}')
    spec = specs[name]
    default = spec.default
    try:
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise TypeError
        elif isinstance(default, int):
            if isinstance(value, bool) or float(value) != int(value):
                raise TypeError
            value = int(value)
        elif isinstance(default, float):
            if isinstance(value, bool):
                raise TypeError
            value = float(value)
        elif isinstance(default, list):
            value = [float(v) for v in value]
            if len(value) != len(default):
                raise TypeError
        elif isinstance(default, str):
            value = str(value)
    except (TypeError, ValueError):
        raise ParamsError(f'parameter {name} must be like {default!r}, got {value!r}') from None
    if spec.choices is not None and value not in spec.choices:
        raise ParamsError(f'parameter {name} must be one of {spec.choices}, got {value!r}')
    if spec.low is not None and not spec.low <= value <= spec.high:
        raise ParamsError(f'parameter {name} must be in [{spec.low}, {spec.high}], got {value}')
    return value


def make_params(overrides: dict | None = None) -> Params:
    """Defaults with ``overrides`` applied and checked."""
    values = {name: spec.default for name, spec in SPECS.items()}
    for name, value in (overrides or {}).items():
        values[name] = check_value(name, value)
    if values['min_overlap'] >= values['target_overlap']:
        raise ParamsError('min_overlap must be below target_overlap')
    if 0.0 < values['feature_scale'] < 0.1:
        raise ParamsError('feature_scale must be 0 (the method default) or in [0.1, 1]')
    return Params(**values)


def load_params_file(path: str | Path, node_name: str = 'monitor') -> Params:
    """Read a ROS 2 parameter file: the ``ros__parameters`` of ``node_name`` or ``/**``."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ParamsError(f'cannot read parameter file {path}: {err}') from err
    if not isinstance(data, dict):
        raise ParamsError(f'parameter file {path} is not a mapping')
    for key in (node_name, '/' + node_name, '/**'):
        section = data.get(key)
        if isinstance(section, dict) and 'ros__parameters' in section:
            return make_params(section['ros__parameters'] or {})
    raise ParamsError(f'parameter file {path} has no ros__parameters for {node_name!r} or /**')
