"""Custom messages between two processes over loopback DDS: a peer subprocess publishes every
estimator_msgs type and serves SetAdaptation; this process subscribes, checks every sample
field by field (NaN and inf included), calls the service, and stops the peer with SIGTERM."""
import pathlib
import signal
import subprocess
import sys
import time

import pytest

import estimator_msgs_samples as samples

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]

PEER = pathlib.Path(__file__).with_name('ros_pubsub_peer.py')
COUNT = 4
TIMEOUT = 30.0  # s, for discovery + delivery; discovery alone takes ~0.1 s or ~2.6 s


@pytest.fixture
def peer(ros_env):
    proc = subprocess.Popen([sys.executable, str(PEER), '--count', str(COUNT)], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)


def _spin_until(executor, done, timeout, proc):
    deadline = time.monotonic() + timeout
    while not done():
        if proc.poll() is not None:
            pytest.fail(f'peer exited early (rc={proc.returncode}):\n{proc.stdout.read()}')
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


def test_custom_messages_and_service_over_loopback(rclpy_context, ros_env, peer):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from estimator_msgs.srv import SetAdaptation

    assert ros_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    node = Node('estimator_msgs_test_subscriber', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        qos = QoSProfile(depth=COUNT, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        received = {name: [] for name in samples.MESSAGE_NAMES}
        for name in samples.MESSAGE_NAMES:
            node.create_subscription(samples.message_class(name), f'/peer/{name}',
                                     received[name].append, qos)

        complete = lambda: all(len(v) >= COUNT for v in received.values())  # noqa: E731
        if not _spin_until(executor, complete, TIMEOUT, peer):
            got = {name: len(v) for name, v in received.items()}
            pytest.fail(f'not every sample arrived within {TIMEOUT} s: {got}')
        for name, msgs in received.items():
            expected = [samples.to_plain(m) for m in samples.samples(name, 0, COUNT)]
            assert [samples.to_plain(m) for m in msgs] == expected, name

        client = node.create_client(SetAdaptation, '/peer/set_adaptation')
        assert client.wait_for_service(timeout_sec=TIMEOUT), 'SetAdaptation service not discovered'
        for enable in (False, True):
            future = client.call_async(SetAdaptation.Request(enable=enable))
            assert _spin_until(executor, future.done, TIMEOUT, peer), 'no service response'
            response = future.result()
            assert response.success
            assert response.message == 'adaptation ' + ('enabled' if enable else 'disabled')
    finally:
        executor.shutdown()
        node.destroy_node()

    peer.send_signal(signal.SIGTERM)
    out, _ = peer.communicate(timeout=15)
    assert peer.returncode == 0, out
    assert 'peer: matched' in out and 'peer: published' in out and 'peer: stopped' in out, out
