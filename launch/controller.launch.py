"""The controller alone, for the real DJI Matrice 100 (no simulator, system time).

It reads share/quadrnn_ros/config/controller_m100.yaml (never auto-enables; enable with the
``<namespace>/controller/enable`` service once the drone is in the air and in SDK control).

    ros2 launch quadrnn_ros controller.launch.py
    ros2 launch quadrnn_ros controller.launch.py params_file:=/path/to/my_m100.yaml \
        namespace:=m100

Arguments: ``params_file`` (default the installed controller_m100.yaml), ``namespace`` (of the
node; the dji_sdk topics keep their absolute names), ``use_sim_time`` (default false: on the
drone the dji_sdk stamps are system time).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'quadrnn_ros'
PARAMS_FILE = 'controller_m100.yaml'


def generate_launch_description():
    """Return the launch description of the controller node on the drone."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', PARAMS_FILE)
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='controller parameter YAML'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the controller node'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='true only beside a simulator that owns /clock'),
        Node(
            package=PACKAGE,
            executable='controller',
            name='controller',
            namespace=LaunchConfiguration('namespace'),
            output='screen',
            parameters=[LaunchConfiguration('params_file'),
                        {'use_sim_time': LaunchConfiguration('use_sim_time')}],
        ),
    ])
