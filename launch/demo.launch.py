"""The demo with ROS 2 launch: sim_node (package vehicle_source_sim) publishes the simulated
vehicle's sensors, ekf_node estimates from them.

    ros2 launch vehicle_estimator demo.launch.py [scenario:=step_steer] [use_sim_time:=true]

Both nodes read their parameter files from the installed ``share/vehicle_estimator/config``
(``sim_node.yaml``, ``ekf_node.yaml``, keyed ``/**:``); the simulator's vehicle is that folder's
``source_vehicle.yaml``. ``scenario`` empty: the one in sim_node.yaml. ``use_sim_time:=true`` runs
the simulator faster than real time (``real_time:=false``, publishing /clock) and the estimator on
that clock. Watch the estimate with ``ros2 run vehicle_estimator monitor``. Without ROS 2 launch
(this repository's pip set-up), ``make demo`` runs the same pair of nodes.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'vehicle_estimator'
TRUE = ('true', '1', 'yes', 'on')


def _nodes(context, *args, **kwargs):
    arg = lambda name: LaunchConfiguration(name).perform(context).strip()  # noqa: E731
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    sim_time = arg('use_sim_time').lower() in TRUE
    sim = {'source_config': os.path.join(config, 'source_vehicle.yaml')}
    if arg('scenario'):
        sim['scenario'] = arg('scenario')
    if sim_time:
        sim.update(real_time=False, publish_clock=True)
    return [
        Node(package=PACKAGE, executable='ekf_node', name='ekf_node',
             parameters=[os.path.join(config, 'ekf_node.yaml'), {'use_sim_time': sim_time}],
             output='screen', emulate_tty=True),
        Node(package='vehicle_source_sim', executable='sim_node', name='sim_node',
             parameters=[os.path.join(config, 'sim_node.yaml'), sim], output='screen', emulate_tty=True),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='',
                              description='scenario of sim_node; empty: the one in sim_node.yaml'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='true: simulate faster than real time, estimator on /clock'),
        OpaqueFunction(function=_nodes),
    ])
