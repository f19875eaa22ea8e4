"""The real DJI Matrice 100: the bridge to dji_sdk (ROS 1, over rosbridge) and the controller.

Runs on the Jazzy machine, on wall time (no simulator, no /clock). The bridge reads
share/quadrnn_ros/config/bridge.yaml (set ``host`` to the Manifold's address), the controller
config/controller_m100.yaml (auto_enable false: enable it with /controller/enable once in the
air) with ``state_timeout`` raised for the link, and the optional trajectory generator
config/trajectory.yaml, which publishes nothing until /trajectory/start (``wait_for_start``).
Bring-up order, preflight and checks: docs/deployment.md.

    ros2 launch quadrnn_ros m100.launch.py host:=192.168.1.10 [port:=9090] \
        [state_timeout:=0.1] [trajectory:=false]
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'quadrnn_ros'


def generate_launch_description():
    """Return the launch description of the bridge, the controller and the trajectory."""
    config_dir = os.path.join(get_package_share_directory(PACKAGE), 'config')
    wall_time = {'use_sim_time': False}
    return LaunchDescription([
        DeclareLaunchArgument(
            'state_timeout', default_value='0.1',
            description='controller state_timeout [s]: link latency + 2 position periods + '
                        'margin (docs/deployment.md)'),
        DeclareLaunchArgument(
            'host', default_value='127.0.0.1',
            description="rosbridge_server's host: the Manifold's address (bridge host)"),
        DeclareLaunchArgument(
            'port', default_value='9090', description="rosbridge_server's websocket port"),
        DeclareLaunchArgument(
            'trajectory', default_value='true',
            description='start the trajectory generator (config/trajectory.yaml; it flies '
                        'nothing until /trajectory/start)'),
        Node(package=PACKAGE, executable='bridge', name='bridge', output='screen',
             parameters=[os.path.join(config_dir, 'bridge.yaml'), wall_time,
                         {'host': LaunchConfiguration('host'),
                          'port': LaunchConfiguration('port')}]),
        Node(package=PACKAGE, executable='controller', name='controller', output='screen',
             parameters=[os.path.join(config_dir, 'controller_m100.yaml'), wall_time,
                         {'state_timeout': LaunchConfiguration('state_timeout')}]),
        Node(package=PACKAGE, executable='trajectory', name='trajectory', output='screen',
             condition=IfCondition(LaunchConfiguration('trajectory')),
             parameters=[os.path.join(config_dir, 'trajectory.yaml'), wall_time,
                         {'relative_start': True, 'wait_for_start': True}]),
    ])
