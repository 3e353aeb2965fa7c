"""
radist_ros: in-flight radial distortion monitoring for UAV cameras (Duan et al. 2017).

Layers, one folder each: :mod:`radist_ros.core` (ROS-free geometry, estimation, pipeline),
:mod:`radist_ros.bags` (messages and bags with rosbags), :mod:`radist_ros.offline` (replay,
analysis, report, simulator, photos) and :mod:`radist_ros.ros` (the rclpy node and play);
:mod:`radist_ros.cli` is the ``radist`` command.
"""

__all__ = ['__version__', 'bags', 'cli', 'core', 'offline', 'ros']


def __getattr__(name: str) -> str:
    """Look ``__version__`` up on first use: the installed distributions' scan takes 30 ms."""
    if name != '__version__':
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version('radist_ros')  # from package.xml, through setup.py
    except PackageNotFoundError:  # a source tree that was never installed
        return 'unknown'
