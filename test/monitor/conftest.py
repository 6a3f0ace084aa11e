"""Fixtures of the monitor's ROS tests: the project's rules (test/ros/conftest.py), with the
shared helpers of vehicle_estimator.nodes.launch: loopback-only discovery for every ROS process,
one ROS_DOMAIN_ID per test module (a lock in /tmp/vehicle_estimator_ros_domains/, so ids never
collide with the other folders' modules, concurrent sessions or `make demo`; never 0 or the
caller's). rclpy is never imported here."""
import os

import pytest

from vehicle_estimator.nodes import launch

_held_locks = []


def pytest_configure(config):
    launch.force_loopback(os.environ)


def pytest_unconfigure(config):
    while _held_locks:
        _held_locks.pop().close()


@pytest.fixture(scope='module')
def ros_domain_id():
    domain, lock = launch.allocate_domain_id()
    _held_locks.append(lock)
    return domain


@pytest.fixture(scope='module')
def ros_env(ros_domain_id):
    """The environment for this module's ROS subprocesses (its domain, loopback discovery)."""
    return launch.ros_environment(ros_domain_id)
