"""
radist_ros: in-flight radial distortion monitoring for UAV cameras (Duan et al. 2017).

Layers, one folder each: :mod:`radist_ros.core` (ROS-free geometry, estimation, pipeline),
:mod:`radist_ros.bags` (messages and bags with rosbags), :mod:`radist_ros.offline` (replay,
analysis, report, simulator, photos) and :mod:`radist_ros.ros` (the rclpy node and play);
:mod:`radist_ros.cli` is the ``radist`` command.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version('radist_ros')  # from package.xml, through setup.py
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = 'unknown'

__all__ = ['__version__', 'bags', 'cli', 'core', 'offline', 'ros']
