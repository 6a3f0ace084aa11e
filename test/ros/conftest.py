"""Fixtures of the ROS 2 tests: loopback-only discovery and one ROS domain per test module.

- Every ROS process of the test session (this one and its subprocesses) discovers peers on
  loopback only: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, no static peers.
- Each test module gets its own ROS_DOMAIN_ID (fixture `ros_domain_id`), distinct from every other
  module of this session and from every other pytest session running on the machine at the same
  time: an id is taken by holding an exclusive lock on /tmp/vehicle_estimator_ros_domains/<id>.lock
  until the session ends. Domain 0 (the ROS default, where a developer's own nodes live) and the
  caller's ROS_DOMAIN_ID are never used.
- `ros_env` sets the module's domain in os.environ and returns the environment for subprocesses;
  `rclpy_context` is an initialised rclpy context in that domain.
- The ROS tests run after all other tests of the session, so that tests that check the ROS-free
  core does not import rclpy (test/test_import.py) see an interpreter rclpy was never loaded into.
  rclpy is only imported inside fixtures and tests, never when a module is collected.
"""
import fcntl
import os
import pathlib
import tempfile

import pytest

LOCK_DIR = pathlib.Path(tempfile.gettempdir()) / 'vehicle_estimator_ros_domains'
# Valid ROS 2 domain ids with Fast DDS' default port mapping are 0..101 (some Linux set-ups
# allow up to 232); 0 is the default domain and is left to the developer.
DOMAIN_IDS = range(1, 102)

_CALLER_DOMAIN = os.environ.get('ROS_DOMAIN_ID')
_held_locks = []  # open lock files, kept until the session ends


def _force_loopback(environ):
    environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    environ.pop('ROS_STATIC_PEERS', None)
    environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated; would conflict with the range setting
    environ.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)  # a profile could add other locators
    environ.pop('FASTDDS_DEFAULT_PROFILES_FILE', None)


def pytest_configure(config):
    _force_loopback(os.environ)


def pytest_collection_modifyitems(session, config, items):
    # Stable partition: ROS tests last (see module docstring).
    ros = [item for item in items if item.get_closest_marker('ros')]
    if ros:
        items[:] = [item for item in items if not item.get_closest_marker('ros')] + ros


def pytest_unconfigure(config):
    while _held_locks:
        _held_locks.pop().close()


def allocate_domain_id():
    """A ROS domain id no other module or concurrent pytest session on this machine uses."""
    LOCK_DIR.mkdir(mode=0o777, exist_ok=True)
    for domain in DOMAIN_IDS:
        if str(domain) == _CALLER_DOMAIN:
            continue
        lock = open(LOCK_DIR / f'{domain}.lock', 'a')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        _held_locks.append(lock)
        return domain
    raise RuntimeError(f'no free ROS domain id in {DOMAIN_IDS} (locks in {LOCK_DIR})')


@pytest.fixture(scope='module')
def ros_domain_id():
    return allocate_domain_id()


@pytest.fixture(scope='module')
def ros_env(ros_domain_id):
    """os.environ with this module's ROS domain and loopback discovery (for subprocesses)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('ROS_DOMAIN_ID', str(ros_domain_id))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        for name in ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY'):
            mp.delenv(name, raising=False)
        env = dict(os.environ)
        _force_loopback(env)
        yield env


@pytest.fixture(scope='module')
def rclpy_context(ros_env, ros_domain_id):
    """An initialised rclpy context in this module's domain, shut down after the module."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    yield context
    context.try_shutdown()
