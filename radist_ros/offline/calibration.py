"""
The corrected calibration a replay writes, in the forms users load it in.

The distortion vector is :func:`~radist_ros.bags.messages.corrected_distortion` of the published
estimate (:func:`~radist_ros.core.publish.choose_published`: the trends' kappa1, or the
adjustment's model; the node publishes the same on ``~/camera_info``); K, R and P are
CameraInfo's. Three files:

- ``calibration.yaml``: the camera_info_manager / ``camera_calibration`` ``ost.yaml`` layout
  (``plumb_bob``, or ``rational_polynomial`` when CameraInfo had 8 coefficients), which a
  camera driver's ``camera_info_url`` loads;
- ``calibration_opencv.yaml``: ``cv2.FileStorage`` with ``camera_matrix`` and
  ``distortion_coefficients`` for ``cv2.undistort`` / ``cv2.undistortPoints``;
- ``colmap_cameras.txt``: one COLMAP camera, ``OPENCV`` (``FULL_OPENCV`` when k3 or the
  rational terms are non-zero), whose distortion is OpenCV's, same convention.
"""

import cv2
import numpy as np
import yaml

from ..bags.messages import corrected_distortion
from ..core.publish import Published
from ..core.records import Camera


def camera_info_yaml(camera: Camera, published: Published, camera_name: str) -> str:
    """camera_info_manager YAML (the ``ost.yaml`` of camera_calibration)."""
    d = np.array(corrected_distortion(camera, published.correction()))
    K = np.asarray(camera.K, float)
    P = np.hstack([K, np.zeros((3, 1))])

    def matrix(rows, cols, values):
        return {'rows': rows, 'cols': cols, 'data': [float(v) for v in np.ravel(values)]}

    doc = {'image_width': int(camera.width), 'image_height': int(camera.height),
           'camera_name': camera_name, 'camera_matrix': matrix(3, 3, K),
           'distortion_model': 'rational_polynomial' if d.size == 8 else 'plumb_bob',
           'distortion_coefficients': matrix(1, d.size, d),
           'rectification_matrix': matrix(3, 3, np.eye(3)),
           'projection_matrix': matrix(3, 4, P)}
    coefficients = ', '.join(f'{c:.6g}' for c in published.coefficients)
    note = (f'# radist_ros: CameraInfo\'s calibration followed by the {published.source}\' '
            f'{published.model} ({coefficients}, paper convention), corner '
            f'{published.corner_distortion_px:.2f} +- {published.corner_distortion_std_px:.2f} '
            f'px (+ = barrel); method {published.method}\n')
    return note + yaml.safe_dump(doc, sort_keys=False)


def opencv_yaml(camera: Camera, published: Published) -> str:
    """cv2.FileStorage YAML: camera_matrix, distortion_coefficients, image_width/height."""
    fs = cv2.FileStorage('calibration.yaml', cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write('image_width', int(camera.width))
    fs.write('image_height', int(camera.height))
    fs.write('camera_matrix', np.asarray(camera.K, float))
    fs.write('distortion_coefficients',
             np.array(corrected_distortion(camera, published.correction())).reshape(1, -1))
    return fs.releaseAndGetString()


def colmap_cameras_txt(camera: Camera, published: Published) -> str:
    """COLMAP cameras.txt with camera 1 in the OPENCV (or FULL_OPENCV) model."""
    d = np.array(corrected_distortion(camera, published.correction()))
    K = np.asarray(camera.K, float)
    full = np.any(d[4:] != 0)
    params = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d[:4]]
    if full:
        params += [*d[4:], *np.zeros(8 - d.size)]  # k3, then k4 k5 k6
    return ('# Camera list with one line of data per camera:\n'
            '#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n'
            f'1 {"FULL_OPENCV" if full else "OPENCV"} {camera.width} {camera.height} '
            + ' '.join(f'{v:.10g}' for v in params) + '\n')


def calibration_files(camera: Camera, published: Published, camera_name: str
                      ) -> dict[str, str]:
    """File name -> text of the three forms of the corrected calibration."""
    return {'calibration.yaml': camera_info_yaml(camera, published, camera_name),
            'calibration_opencv.yaml': opencv_yaml(camera, published),
            'colmap_cameras.txt': colmap_cameras_txt(camera, published)}
