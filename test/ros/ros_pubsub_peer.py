"""Peer process of test_ros_pubsub_loopback.py (run with the venv's python, not a test module).

Publishes `--count` deterministic samples of every estimator_msgs message type, each on
/peer/<TypeName>, once each publisher has matched a subscription (no fixed sleeps), waits until
every sample is acknowledged, serves estimator_msgs/srv/SetAdaptation on /peer/set_adaptation, and
runs until SIGINT/SIGTERM, then exits with status 0. Progress lines go to stdout. It stops the
way the suite's nodes do (``nodes/ros.py``): its own signal handler and executor turns of at most
0.1 s, not rclpy's handler waking a blocked ``spin()`` (which missed a SIGTERM under load once:
the peer hung in ``spin`` after the test was done).
ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE come from the environment (set by the test).
"""
import argparse
import signal
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

import estimator_msgs_samples as samples


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--count', type=int, default=4)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--match-timeout', type=float, default=20.0)
    args = parser.parse_args()

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('estimator_msgs_test_peer')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    qos = QoSProfile(depth=max(args.count, 1), history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE)
    from estimator_msgs.srv import SetAdaptation

    def on_set_adaptation(request, response):
        response.success = True
        response.message = 'adaptation ' + ('enabled' if request.enable else 'disabled')
        return response

    node.create_service(SetAdaptation, '/peer/set_adaptation', on_set_adaptation)
    publishers = {name: node.create_publisher(samples.message_class(name), f'/peer/{name}', qos)
                  for name in samples.MESSAGE_NAMES}
    try:
        deadline = time.monotonic() + args.match_timeout
        while any(p.get_subscription_count() < 1 for p in publishers.values()):
            if stop:
                return 0
            if time.monotonic() > deadline:
                missing = [n for n, p in publishers.items() if p.get_subscription_count() < 1]
                print(f'peer: no subscription matched for {missing}', flush=True)
                return 2
            executor.spin_once(timeout_sec=0.02)
        print('peer: matched', flush=True)
        for name, publisher in publishers.items():
            for msg in samples.samples(name, args.seed, args.count):
                publisher.publish(msg)
        for name, publisher in publishers.items():
            if not publisher.wait_for_all_acked(Duration(seconds=10)):
                print(f'peer: {name} samples not acknowledged', flush=True)
                return 3
        print('peer: published', flush=True)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print('peer: stopped', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
