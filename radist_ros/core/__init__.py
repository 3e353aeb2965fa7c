"""
The ROS-free core: conventions, geometry, estimation and the pipeline (numpy, scipy, OpenCV).

Nothing here imports rosbags, rclpy or matplotlib (``test/test_layout.py`` holds that). The
adapters (:mod:`radist_ros.ros` live, :mod:`radist_ros.offline` from bags) feed one
:class:`~radist_ros.core.pipeline.Pipeline` and read its events. The public API is the modules
below; none is imported until used, so that reading one costs only what it needs.
"""

__all__ = [
    'conventions',  # every sign, frame and unit; convention prose; kappa1 <-> OpenCV k1
    'records',      # plain records: Camera, RelativeOrientation, PairData, events
    'params',       # the parameter table shared by node and replay
    'poses',        # bounded pose buffer, interpolation, camera mount
    'keyframes',    # keyframe selection by tilt, overlap and strip direction
    'features',     # SIFT / ORB / AKAZE descriptors and the loose epipolar matching
    'tracking',     # KLT tracks between keyframes (the video-rate default)
    'orientation',  # dependent relative orientation of one pair (Duan Sec. II)
    'refinement',   # re-correct with the estimate and re-orient stale pairs
    'chaining',     # continuous relative orientation of a strip, scale transfer
    'estimation',   # phi and b_z trend fits, their combination, the detection test
    'window',       # kappa1 of a window of pairs (attitude reference, refinement, test)
    'pipeline',     # frames, poses, intrinsics in; pair records and estimates out
]
