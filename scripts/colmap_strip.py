"""
pycolmap's self-calibration of one strip: the tool a user would reach for, as a benchmark.

Benchmark-only (``pip install pycolmap``, requirements-bench.txt); the product never imports it.
The photos are resized to ``width_px``, SIFT-matched exhaustively and reconstructed
incrementally with one shared RADIAL camera (COLMAP: distorted = ideal (1 + k1 r^2 + k2 r^4),
normalized r) or SIMPLE_RADIAL (k1 only), focal initialised from ``focal_px`` and refined,
principal point fixed at the centre, as the reference block of ../shared/data was made.

    python scripts/colmap_strip.py PHOTO... [--width 1600] [--focal-px F]
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2


def colmap_strip(photos: list[Path], width_px: int, focal_px: float, seed: int = 1,
                 camera_model: str = 'RADIAL') -> dict:
    """
    Reconstruct ``photos``.

    Returns f, k1, k2 (COLMAP RADIAL; k2 = 0 for SIMPLE_RADIAL), registered count, seconds, and
    ``tracks``: per registered image in name order, {point3D id: (u, v) px}.
    """
    import pycolmap  # benchmark-only requirement

    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        images = work / 'images'
        images.mkdir()
        height_px = 0
        for photo in photos:
            image = cv2.imread(str(photo), cv2.IMREAD_COLOR)
            scale = width_px / image.shape[1]
            small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            height_px = small.shape[0]
            cv2.imwrite(str(images / photo.name), small)
        database = work / 'database.db'
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = camera_model
        radial = '0,0' if camera_model == 'RADIAL' else '0'
        reader.camera_params = f'{focal_px},{width_px / 2},{height_px / 2},{radial}'
        pycolmap.extract_features(database, images, camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, device=pycolmap.Device.cpu)
        pycolmap.match_exhaustive(database, device=pycolmap.Device.cpu)
        options = pycolmap.IncrementalPipelineOptions()
        options.ba_refine_principal_point = False
        options.random_seed = seed
        options.num_threads = 2
        models = pycolmap.incremental_mapping(database, images, work / 'sparse', options)
        seconds = time.perf_counter() - started
        if not models:
            return {'registered': 0, 'seconds': seconds}
        model = max(models.values(), key=lambda m: m.num_reg_images())
        camera = next(iter(model.cameras.values()))
        f, _, _, k1, *rest = camera.params
        k2 = rest[0] if rest else 0.0
        tracks = [{int(p.point3D_id): tuple(map(float, p.xy)) for p in image.points2D
                   if p.has_point3D()}
                  for image in sorted(model.images.values(), key=lambda i: i.name)]
        return {'f_px': float(f), 'k1': float(k1), 'k2': float(k2),
                'registered': int(model.num_reg_images()), 'images': len(photos),
                'seconds': seconds, 'tracks': tracks, 'height_px': height_px}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('photos', type=Path, nargs='+')
    parser.add_argument('--width', type=int, default=1600)
    parser.add_argument('--focal-px', type=float, required=True)
    args = parser.parse_args()
    result = colmap_strip(args.photos, args.width, args.focal_px)
    result.pop('tracks', None)
    print(json.dumps(result))


if __name__ == '__main__':
    main()
