"""
The live adapters: the only modules that import rclpy and the generated ROS interfaces.

The public API is the modules below; none is imported until used (``node`` needs the built
``radist_msgs``, ``play`` does not).
"""

__all__ = [
    'node',  # the monitor node: subscriptions, worker thread, publishers, /diagnostics
    'play',  # publish a recorded bag onto live topics with its timing (ros2 bag play)
]
