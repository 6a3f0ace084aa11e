"""``recorder``: record topics into a rosbag2 MCAP folder without rosbag2.

Raw CDR bytes from rclpy subscriptions (``raw=True``) go straight into a bag written by
rosbags' ``Writer`` (metadata version 8 = Jazzy, storage MCAP, message definitions embedded),
stamped with the receive time of the node's clock (``use_sim_time`` gives /clock time), as
rosbag2 does. Topics whose publishers are all reliable are recorded reliably, the others with
best effort (like rosbag2's adaptive QoS); a topic given before any publisher exists takes the
contract's QoS (sensor data for the vehicle inputs, reliable otherwise).

    recorder -o bags/run1                      # every topic of the contract (interface.MESSAGE_TYPES)
    recorder -o bags/run1 /estimator/state /vehicle/ground_truth
    recorder -o bags/run1 --all                # whatever appears, discovered once a second
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from .. import interface as I
from .messages import message_class
from .ros import StartupError, main_of, reliable_qos, say, sensor_qos

RELIABLE_DEPTH = 1000
BEST_EFFORT_DEPTH = 200


def _share_dirs(package: str) -> list[Path]:
    out = []
    try:
        from ament_index_python.packages import get_package_share_directory
        out.append(Path(get_package_share_directory(package)))
    except Exception:  # noqa: BLE001 - not in the ament index (AMENT_PREFIX_PATH unset)
        pass
    try:                 # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py -> <prefix>/share/<package>
        mod = importlib.import_module(package)
        out.append(Path(mod.__file__).resolve().parents[4] / 'share' / package)
    except (ImportError, IndexError, TypeError):
        pass
    return [p for p in out if p.is_dir()]


def typestore_for(msgtypes: Iterable[str]):
    """A rosbags Jazzy typestore that knows ``msgtypes``: types missing from the built-in store
    are registered from the ``.msg`` files their package installed (share/<pkg>/msg)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    done: set[str] = set()
    for name in msgtypes:
        pkg = name.split('/')[0]
        if name in store.fielddefs or pkg in done:
            continue
        done.add(pkg)
        types = {}
        for share in _share_dirs(pkg):
            for f in sorted((share / 'msg').glob('*.msg')):
                types.update(get_types_from_msg(f.read_text(), f'{pkg}/msg/{f.stem}'))
            break
        if not types:
            raise ValueError(f'message type {name}: no definitions found (share/{pkg}/msg of an installed {pkg})')
        store.register(types)
    return store


class BagRecorder:
    """Records raw messages of ``node``'s subscriptions into an MCAP rosbag2 folder ``path``."""

    def __init__(self, node: Node, path: str | os.PathLike, topics: Mapping[str, str] | None = None,
                 discover: bool = False, listener=None, qos: str = 'auto') -> None:
        """``listener(topic, data, receive_ns)``, if given, sees every recorded message; ``qos``:
        ``auto`` (see the module docstring), ``reliable`` or ``best_effort`` for every topic."""
        if qos not in ('auto', 'reliable', 'best_effort'):
            raise ValueError(f"qos must be auto, reliable or best_effort, got {qos!r}")
        self.qos = qos
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.node = node
        self.listener = listener
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f'{self.path} exists; the recorder writes a new bag folder')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = Writer(self.path, version=8, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self._types: set[str] = set()
        self.store = None
        self.connections: dict[str, object] = {}
        self.subscriptions: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.closed = False
        for topic, msgtype in (topics or {}).items():
            self.add(topic, msgtype)
        if discover:
            node.create_timer(1.0, self._discover)

    def _qos(self, topic: str):
        infos = self.node.get_publishers_info_by_topic(topic)
        if self.qos != 'auto':
            reliable = self.qos == 'reliable'
        elif infos:
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        else:
            reliable = topic not in I.INPUT_TOPICS
        return reliable_qos(RELIABLE_DEPTH) if reliable else sensor_qos(BEST_EFFORT_DEPTH)

    def add(self, topic: str, msgtype: str) -> None:
        if topic in self.subscriptions:
            return
        cls = message_class(msgtype)
        if msgtype not in self._types:
            self._types.add(msgtype)
            self.store = typestore_for(self._types)
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        self.counts[topic] = 0
        self.subscriptions[topic] = self.node.create_subscription(
            cls, topic, lambda data, t=topic: self._on_message(t, data), self._qos(topic), raw=True)

    def _discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions or topic in ('/rosout', '/parameter_events') or len(types) != 1:
                continue
            try:
                self.add(topic, types[0])
                say(self.node, f'recording {topic} ({types[0]})')
            except ValueError as exc:
                say(self.node, f'not recording {topic}: {exc}', 'warning')

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.closed:
            return
        now = self.node.get_clock().now().nanoseconds
        self.writer.write(self.connections[topic], now, data)
        self.counts[topic] += 1
        if self.listener is not None:
            self.listener(topic, data, now)

    def matched(self, topics: Iterable[str] | None = None) -> bool:
        """Every subscription (or those of ``topics``) has at least one publisher."""
        subs = self.subscriptions if topics is None else {t: self.subscriptions[t] for t in topics}
        return all(s.get_publisher_count() > 0 for s in subs.values())

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()


class RecorderNode(Node):
    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('recorder')
        topics = {t: I.MESSAGE_TYPES[t] for t in (args.topics or ([] if args.all else list(I.MESSAGE_TYPES)))
                  if t in I.MESSAGE_TYPES}
        unknown = [t for t in args.topics if t not in I.MESSAGE_TYPES]
        for t in unknown:                    # not in the contract: the type comes from the graph
            types = dict(self.get_topic_names_and_types()).get(t)
            if not types:
                raise StartupError(f'topic {t} is not in the contract and has no publisher yet: its type is '
                                   f'unknown; use --all, or start its publisher first')
            topics[t] = types[0]
        self.recorder = BagRecorder(self, args.output, topics, discover=args.all, qos=args.qos)
        self.t_end = None if args.duration <= 0 else time.monotonic() + args.duration
        self.exit_code = 0
        say(self, f'recording {", ".join(topics) or "(discovering)"} into {args.output}')

    def finished(self) -> bool:
        return self.t_end is not None and time.monotonic() >= self.t_end

    def close(self) -> None:
        self.recorder.close()
        total = sum(self.recorder.counts.values())
        say(self, f'wrote {total} messages to {self.recorder.path}: '
                  + ', '.join(f'{t} {n}' for t, n in self.recorder.counts.items()))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='recorder', description=__doc__.split('\n\n')[0])
    ap.add_argument('topics', nargs='*', help='topics (default: every topic of the contract)')
    ap.add_argument('-o', '--output', type=Path, default=None,
                    help='bag folder to create (default: bags/rec_<YYYYmmdd_HHMMSS>)')
    ap.add_argument('--all', action='store_true', help='record every topic that appears')
    ap.add_argument('--duration', type=float, default=0.0, help='stop after this many seconds (default: never)')
    ap.add_argument('--qos', choices=('auto', 'reliable', 'best_effort'), default='auto',
                    help='subscription reliability (auto: reliable where every publisher is; reliable does not '
                         'match best-effort publishers)')
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    if args.output is None:
        args.output = Path('bags') / time.strftime('rec_%Y%m%d_%H%M%S')
    return main_of(lambda: RecorderNode(args), until=lambda n: n.finished(), args=argv)


if __name__ == '__main__':
    raise SystemExit(main())
