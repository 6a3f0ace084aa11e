"""Fixtures of the node tests: loopback-only discovery and one ROS domain per test module.

The same rules as test/ros/conftest.py, with the same lock files (so the ids of both folders'
modules, and of concurrent pytest sessions and ``make demo``, never collide): every ROS process
discovers peers on loopback only, each module gets its own ROS_DOMAIN_ID (never 0 or the
caller's), and rclpy is imported only inside fixtures and tests.
"""
import pytest

from vehicle_estimator.nodes import launch

_held_locks = []


def pytest_configure(config):
    import os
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
    """os.environ with this module's ROS domain and loopback discovery (for subprocesses)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(ros_domain_id))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        for name in ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY'):
            mp.delenv(name, raising=False)
        yield launch.ros_environment(ros_domain_id)


@pytest.fixture(scope='module')
def rclpy_context(ros_env, ros_domain_id):
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    yield context
    context.try_shutdown()


def pytest_collection_modifyitems(session, config, items):
    # ROS tests last, as in test/ros/conftest.py (test/test_import.py must see an interpreter
    # that never loaded rclpy); a stable partition, so applying it twice changes nothing.
    ros = [item for item in items if item.get_closest_marker('ros')]
    if ros:
        items[:] = [item for item in items if not item.get_closest_marker('ros')] + ros
