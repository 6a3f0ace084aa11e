"""ekf_node on a vehicle: the estimator alone, fed by the car's own drivers.

    ros2 launch vehicle_estimator ekf_node.launch.py mapping:=/path/to/car.yaml namespace:=car1

Launch arguments (``ros2 launch ... --show-args``):

- ``params_file``: the node's parameter file (keyed ``/**:``); default the installed
  ``share/vehicle_estimator/config/ekf_node.yaml``.
- ``config``: the estimator configuration (model, sensors, adapted parameters, T); empty: what the
  parameter file says. A relative path is looked up in the working directory, then in the
  package's share folder (``config/estimator.yaml``).
- ``mapping``: the mapping file that adapts the vehicle's own topics and message types (the replay's
  format); empty: the suite's standard topics and messages.
- ``namespace``: the node's namespace (``car1``: /car1/ekf_node); empty: none.
- ``use_sim_time``: ``true`` to follow /clock (bag playback).

An empty ``config`` or ``mapping`` is not passed to the node at all, so the parameter file's value
(or the node's default) stays in force.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'vehicle_estimator'
TRUE = ('true', '1', 'yes', 'on')


def _ekf_node(context, *args, **kwargs):
    arg = lambda name: LaunchConfiguration(name).perform(context).strip()  # noqa: E731
    overrides = {'use_sim_time': arg('use_sim_time').lower() in TRUE}
    for name in ('config', 'mapping'):
        if arg(name):
            overrides[name] = arg(name)
    return [Node(package=PACKAGE, executable='ekf_node', name='ekf_node', namespace=arg('namespace') or None,
                 parameters=[arg('params_file'), overrides], output='screen', emulate_tty=True)]


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=os.path.join(share, 'config', 'ekf_node.yaml'),
                              description='parameter file of ekf_node (keyed /**:)'),
        DeclareLaunchArgument('config', default_value='',
                              description='estimator configuration YAML; empty: the parameter file\'s'),
        DeclareLaunchArgument('mapping', default_value='',
                              description='mapping file for the vehicle\'s topics and message types; '
                                          'empty: the standard topics'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of the node'),
        DeclareLaunchArgument('use_sim_time', default_value='false', description='follow /clock'),
        OpaqueFunction(function=_ekf_node),
    ])
