"""``player``: publish the messages of a rosbag2 bag (MCAP or SQLite3) without rosbag2.

Raw CDR bytes read with rosbags go straight to rclpy publishers (no decoding), in log-time
order, with the bag's timing divided by ``--rate`` (``--rate 0``: as fast as possible). The
header stamps inside the messages are unchanged, so an EKF node fed by the player gives the
same estimates as it did live. ``--clock`` also publishes /clock with the bag's log time
(for ``use_sim_time`` consumers). The message types must be installed (their rclpy classes).

    player bags/demo_20250101_120000 --rate 2 --wait-subscribers 1 \\
        --topics /vehicle/accel/front /vehicle/accel/rear /vehicle/gyro /vehicle/steer /vehicle/wheel_speeds
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from .messages import message_class
from .ros import StartupError, main_of, reliable_qos, say, sensor_qos


class PlayerNode(Node):
    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('player')
        from rosbags.rosbag2 import Reader

        self.exit_code = 0
        self.args = args
        try:
            self.reader = Reader(args.bag)
            self.reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises several error types
            raise StartupError(f'cannot open bag {args.bag}: {exc}') from None
        conns = [c for c in self.reader.connections if not args.topics or c.topic in args.topics]
        missing = sorted(set(args.topics or ()) - {c.topic for c in conns})
        if missing:
            have = sorted({c.topic for c in self.reader.connections})
            raise StartupError(f'{args.bag} has no topic {", ".join(missing)}; it has {", ".join(have)}')
        qos = sensor_qos(args.depth) if args.qos == 'best_effort' else reliable_qos(args.depth)
        self.pubs = {}
        for c in conns:
            if c.topic in self.pubs:
                continue
            try:
                cls = message_class(c.msgtype)
            except ValueError as exc:
                raise StartupError(f'topic {c.topic}: {exc}') from None
            self.pubs[c.topic] = self.create_publisher(cls, c.topic, qos)
        self.clock_pub = self.create_publisher(ClockMsg, '/clock', reliable_qos(10)) if args.clock else None
        self.messages = self.reader.messages(connections=conns)
        self.count = 0
        self.total = sum(c.msgcount for c in conns)
        self.state = 'waiting'
        self.t_wait = time.monotonic()
        self.next = None                     # (connection, timestamp, data) due next
        say(self, f'{args.bag}: {self.total} messages on {len(self.pubs)} topics, rate {args.rate:g}')

    # -- driving (called by main_of after every executor turn) ---------------------------------
    def advance(self) -> bool:
        """Publish what is due; True when finished."""
        now = time.monotonic()
        if self.state == 'waiting':
            n = self.args.wait_subscribers
            ok = all(p.get_subscription_count() >= n for p in self.pubs.values())
            if not ok and not (self.args.match_timeout > 0 and now - self.t_wait > self.args.match_timeout):
                return False
            if not ok:
                say(self, f'starting without all subscribers after {now - self.t_wait:.1f} s', 'warning')
            self.state = 'playing'
            self.t0_wall = now
            self.t0_bag = None
        if self.state != 'playing':
            return self.state == 'done'
        for _ in range(500):                 # then one executor turn (signals, discovery)
            if self.next is None:
                self.next = next(self.messages, None)
                if self.next is None:
                    self._finish()
                    return True
            conn, stamp, data = self.next
            if self.t0_bag is None:
                self.t0_bag = stamp
            if self.args.rate > 0 and self.t0_wall + (stamp - self.t0_bag) / 1e9 / self.args.rate > now:
                return False
            if self.clock_pub is not None:
                clock = ClockMsg()
                clock.clock.sec, clock.clock.nanosec = divmod(stamp, 1_000_000_000)
                self.clock_pub.publish(clock)
            self.pubs[conn.topic].publish(bytes(data))
            self.count += 1
            self.next = None
        return False

    def wait_time(self) -> float:
        if self.state != 'playing' or self.next is None or self.args.rate <= 0:
            return 0.0 if self.state == 'playing' else 0.02
        due = self.t0_wall + (self.next[1] - self.t0_bag) / 1e9 / self.args.rate
        return due - time.monotonic()

    def _finish(self) -> None:
        self.state = 'done'
        for topic, pub in self.pubs.items():
            if not pub.wait_for_all_acked(Duration(seconds=5.0)):
                say(self, f'{topic}: not every message acknowledged', 'warning')
        say(self, f'played {self.count} messages in {time.monotonic() - self.t0_wall:.2f} s')

    def close(self) -> None:
        if self.state == 'playing':
            say(self, f'stopped after {self.count} of {self.total} messages')
        self.reader.close()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='player', description=__doc__.split('\n\n')[0])
    ap.add_argument('bag', type=Path, help='rosbag2 folder (metadata.yaml + storage files)')
    ap.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1: original timing; 0: no waiting)')
    ap.add_argument('--topics', nargs='+', default=None, help='only these topics (default: all of the bag)')
    ap.add_argument('--clock', action='store_true', help='also publish /clock with the bag time')
    ap.add_argument('--qos', choices=('reliable', 'best_effort'), default='reliable',
                    help='QoS reliability of the publishers (default reliable; matches best-effort subscribers too)')
    ap.add_argument('--depth', type=int, default=100, help='QoS depth of the publishers')
    ap.add_argument('--wait-subscribers', type=int, default=0, metavar='N',
                    help='wait until every played topic has N subscribers before starting (default 0)')
    ap.add_argument('--match-timeout', type=float, default=30.0, help='s to wait for them, then start anyway')
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    if args.rate < 0:
        print('player: --rate must be >= 0', file=sys.stderr)
        return 2
    return main_of(lambda: PlayerNode(args), until=lambda n: n.advance(), timeout=lambda n: n.wait_time(),
                   args=argv)


if __name__ == '__main__':
    raise SystemExit(main())
