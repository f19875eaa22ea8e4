"""Software-in-the-loop: the simulator, the trajectory generator and the controller.

The simulator owns /clock (it runs on wall time and publishes simulated time); the trajectory
generator and the controller follow it with use_sim_time. Each node reads its parameters from
share/quadrnn_ros/config/<node>.yaml.

    ros2 launch quadrnn_ros sil.launch.py
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch_ros.actions import Node

PACKAGE = 'quadrnn_ros'

# executable -> whether it follows /clock (the simulator publishes it, so it must not).
NODES = (
    ('sim', False),
    ('trajectory', True),
    ('controller', True),
)


def generate_launch_description():
    """Return the launch description of the three SIL nodes."""
    config_dir = os.path.join(get_package_share_directory(PACKAGE), 'config')
    return LaunchDescription([
        Node(
            package=PACKAGE,
            executable=executable,
            name=executable,
            output='screen',
            parameters=[
                os.path.join(config_dir, executable + '.yaml'),
                {'use_sim_time': use_sim_time},
            ],
        )
        for executable, use_sim_time in NODES
    ])
