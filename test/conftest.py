"""Session rules for every test that starts ROS 2 processes (test/ros, test/nodes, test/monitor).

- Every ROS process of the session (this one and its subprocesses) discovers peers on loopback
  only: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, no static peers, no profile files.
- Each test module gets its own ROS_DOMAIN_ID (fixture ``ros_domain_id``), distinct from every
  other module of this session, from concurrent pytest sessions and from ``make demo``: an id is
  taken by holding an exclusive lock on /tmp/vehicle_estimator_ros_domains/<id>.lock until the
  session ends (``vehicle_estimator.nodes.launch.allocate_domain_id``). Domain 0 and the
  caller's ROS_DOMAIN_ID are never used.
- ``ros_env`` sets the module's domain in os.environ and returns the environment for
  subprocesses; ``rclpy_context`` is an initialised rclpy context in that domain.
- Tests with the ``ros`` marker run after all others, so that test/test_import.py (the ROS-free
  core does not import rclpy) sees an interpreter rclpy was never loaded into; rclpy is imported
  only inside fixtures and tests, never at collection.
"""
import os

import pytest

from vehicle_estimator.nodes import launch

_held_locks = []  # open lock files, kept until the session ends


def pytest_configure(config):
    launch.force_loopback(os.environ)


def pytest_unconfigure(config):
    while _held_locks:
        _held_locks.pop().close()


def pytest_collection_modifyitems(session, config, items):
    ros = [item for item in items if item.get_closest_marker('ros')]
    if ros:
        items[:] = [item for item in items if not item.get_closest_marker('ros')] + ros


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
        launch.force_loopback(os.environ)
        yield launch.ros_environment(ros_domain_id)


@pytest.fixture(scope='module')
def rclpy_context(ros_env, ros_domain_id):
    """An initialised rclpy context in this module's domain, shut down after the module."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    yield context
    context.try_shutdown()
