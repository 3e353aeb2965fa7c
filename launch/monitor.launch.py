r"""
Launch the radist monitor with its parameter file and topic remaps as arguments.

    ros2 launch radist_ros monitor.launch.py namespace:=uav1 \
        image:=/camera/image_raw camera_info:=/camera/camera_info \
        pose:=/mavros/local_position/pose params_file:=/path/to/monitor.yaml

Defaults: the installed config/monitor.yaml, no namespace, the node named ``monitor``, and the
relative topic names (``image``, ``camera_info``, ``pose``, ``image/compressed``).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

REMAPPED = ('image', 'image/compressed', 'camera_info', 'pose')
ARGUMENTS = {
    'params_file': (PathJoinSubstitution([FindPackageShare('radist_ros'), 'config',
                                          'monitor.yaml']),
                    'ROS 2 parameter file of the monitor (config/monitor.yaml layout)'),
    'namespace': ('', 'namespace of the node, e.g. one per camera'),
    'node_name': ('monitor', 'name of the node'),
    **{topic: (topic, f'topic the monitor reads as {topic}') for topic in REMAPPED},
}


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments above and one monitor node that uses them."""
    arguments = [DeclareLaunchArgument(name.replace('/', '_'), default_value=default,
                                       description=text)
                 for name, (default, text) in ARGUMENTS.items()]
    monitor = Node(package='radist_ros', executable='monitor',
                   name=LaunchConfiguration('node_name'),
                   namespace=LaunchConfiguration('namespace'),
                   parameters=[LaunchConfiguration('params_file')],
                   remappings=[(topic, LaunchConfiguration(topic.replace('/', '_')))
                               for topic in REMAPPED],
                   output='screen')
    return LaunchDescription([*arguments, monitor])
