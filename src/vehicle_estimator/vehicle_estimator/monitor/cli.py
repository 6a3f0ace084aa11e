"""Console scripts ``monitor`` (terminal view) and ``dashboard`` (browser) over the live topics.

Both accept ROS arguments after ``--ros-args`` (remapping, ``use_sim_time`` is not needed: the
monitor works on header stamps). Stop them with Ctrl-C or SIGTERM; ``--report PATH`` then
writes the run's plots as a self-contained HTML file. ``--foxglove PORT`` also serves the
estimate, the parameters and the verdict to the Foxglove app on ws://127.0.0.1:PORT
(:mod:`.foxglove`; needs the optional package foxglove-sdk).
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path

from .settings import MonitorConfigError, MonitorSettings, default_config_path, load


def _truth_arg(text: str) -> tuple[str, float]:
    name, sep, value = text.partition('=')
    try:
        if not sep or not name:
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected NAME=VALUE (e.g. b=1.1), got {text!r}') from None


def _common(p: argparse.ArgumentParser) -> None:
    default = default_config_path()
    p.add_argument('--config', type=Path, default=default,
                   help=f'monitor settings YAML (default: {default or "built-in defaults"})')
    p.add_argument('--truth', type=_truth_arg, action='append', default=[], metavar='NAME=VALUE',
                   help='true value of an adapted parameter, drawn dashed and shown in the table (repeatable)')
    p.add_argument('--source-config', type=Path, metavar='YAML',
                   help="true parameter values from a source-simulator configuration (its observer-equivalent "
                        "parameters, e.g. config/source_vehicle.yaml)")
    p.add_argument('--estimator-config', default='config/estimator.yaml', metavar='YAML',
                   help="with --source-config: the estimator's configuration, whose roll-axis height h0 the true "
                        "h is taken with (h = CoG height - h0; default: %(default)s, the node's default)")
    p.add_argument('--duration', type=float, help='stop after this many seconds (wall time)')
    p.add_argument('--report', type=Path, metavar='HTML', help='at exit, write the plots as a self-contained HTML file')
    p.add_argument('--foxglove', type=int, metavar='PORT',
                   help='also serve the estimate, parameters and verdict to the Foxglove app on ws://127.0.0.1:PORT '
                        '(loopback only; 0: any free port; needs the optional package foxglove-sdk; usual port 8765)')


def _settings_and_truth(args: argparse.Namespace) -> tuple[MonitorSettings, dict[str, float]]:
    settings = load(args.config) if args.config else MonitorSettings()
    truth: dict[str, float] = {}
    if args.source_config:
        try:
            from vehicle_source_sim import load_config
        except ImportError:
            raise MonitorConfigError('--source-config needs the vehicle_source_sim package') from None
        params = load_config(args.source_config)[0]
        truth.update({k: float(v) for k, v in params.observer_equivalent(h0=_estimator_h0(args)).items()})
    truth.update(dict(args.truth))
    return settings, truth


def _estimator_h0(args: argparse.Namespace) -> float:
    """The roll-axis height h0 of ``--estimator-config``: the estimator adapts h above it."""
    from .. import config as C
    try:
        estimator = C.load(C.resolve_path(args.estimator_config))
    except C.ConfigError as exc:
        raise MonitorConfigError(f'--estimator-config: {exc}') from None
    return float(estimator.eta[C.PARAM_NAMES.index('h0')])


def _ros_split(argv: list[str] | None) -> tuple[list[str], list[str]]:
    from rclpy.utilities import remove_ros_args
    argv = list(sys.argv if argv is None else [sys.argv[0], *argv])
    return remove_ros_args(argv)[1:], argv


def _stop_on_signals(stop: threading.Event, also=None) -> None:
    def handler(signum, frame):
        stop.set()
        if also is not None:
            also()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _start_foxglove(monitor, port: int | None, stop: threading.Event, prog: str):
    """The Foxglove server of ``--foxglove PORT`` (None without it); raises SystemExit(2) when it
    cannot start (foxglove-sdk missing, port taken)."""
    if port is None:
        return None
    from .foxglove import FoxgloveBridge, FoxgloveUnavailable
    try:
        bridge = FoxgloveBridge(monitor, port)
    except (FoxgloveUnavailable, ValueError, RuntimeError, OSError) as exc:
        print(f'{prog}: --foxglove: {exc}', file=sys.stderr)
        raise SystemExit(2) from None
    bridge.run(stop)
    print(f'{prog}: Foxglove server on {bridge.url} (in the Foxglove app: Open connection, Foxglove WebSocket; '
          'layout: layouts/vehicle_estimator.foxglove.json)', flush=True)
    return bridge


def _write_report(monitor, path: Path | None) -> None:
    if path is not None:
        from .report import write_html
        write_html(monitor.series(), path, title='vehicle-estimator: live run')
        print(f'report: {path}', flush=True)


def monitor_main(argv: list[str] | None = None) -> int:
    own, ros_argv = _ros_split(argv)
    p = argparse.ArgumentParser(prog='monitor', description=(
        'Live table of the adapted parameters (value, 2-sigma, change, settled/settling/not-excited) and the '
        'filter health, over the EKF node\'s topics. A live view on a terminal, plain lines otherwise.'))
    _common(p)
    p.add_argument('--interval', type=float, default=2.0, help='seconds between updates of the line output (default 2)')
    mode = p.add_mutually_exclusive_group()
    mode.add_argument('--lines', action='store_true', help='line output even on a terminal')
    mode.add_argument('--live', action='store_true', help='the live view even when not on a terminal')
    args = p.parse_args(own)
    try:
        settings, truth = _settings_and_truth(args)
    except MonitorConfigError as exc:
        print(f'monitor: {exc}', file=sys.stderr)
        return 2
    from .model import Monitor
    from .ros import RosFeeder
    from .terminal import TerminalView

    monitor = Monitor(settings, truth)
    stop = threading.Event()
    _stop_on_signals(stop)
    try:
        bridge = _start_foxglove(monitor, args.foxglove, stop, 'monitor')
    except SystemExit as exc:
        return int(exc.code)
    feeder = RosFeeder(monitor, ros_argv, 'vehicle_monitor').start()
    force = True if args.live else (False if args.lines else None)
    view = TerminalView(monitor, interval=args.interval, force_terminal=force)
    try:
        view.run(stop, args.duration)
    finally:
        stop.set()
        feeder.close()
        if bridge is not None:
            bridge.close()
    if not view.live:
        view.print_lines()
    _write_report(monitor, args.report)
    if feeder.error is not None:
        print(f'monitor: ROS thread failed: {feeder.error!r}', file=sys.stderr)
        return 1
    return 0


def dashboard_main(argv: list[str] | None = None) -> int:
    own, ros_argv = _ros_split(argv)
    p = argparse.ArgumentParser(prog='dashboard', description=(
        'Browser dashboard of a live run (Bokeh server, local only): parameter estimates with 2-sigma bands '
        'and true values, states against ground truth, tyre loads, innovations and NIS.'))
    _common(p)
    p.add_argument('--host', help='address to bind (default: dashboard.host of the settings, 127.0.0.1)')
    p.add_argument('--port', type=int, help='port (default: dashboard.port of the settings, 5006; 0: any free port)')
    p.add_argument('--allow-origin', action='append', default=[], metavar='HOST:PORT',
                   help='extra Host / Origin to accept besides the loopback names (e.g. when reached through an SSH '
                        'tunnel on another port); any other is refused with 403')
    args = p.parse_args(own)
    try:
        settings, truth = _settings_and_truth(args)
    except MonitorConfigError as exc:
        print(f'dashboard: {exc}', file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING, format='dashboard: %(levelname)s %(name)s: %(message)s')
    from .dashboard import DashboardServer
    from .model import Monitor
    from .ros import RosFeeder

    d = settings.dashboard
    monitor = Monitor(settings, truth)
    stop = threading.Event()
    try:
        bridge = _start_foxglove(monitor, args.foxglove, stop, 'dashboard')
    except SystemExit as exc:
        return int(exc.code)
    server = DashboardServer(monitor, args.host or d.host, d.port if args.port is None else args.port,
                             d.update_period, d.plot_height, d.columns, args.allow_origin)
    _stop_on_signals(stop, server.stop)
    feeder = RosFeeder(monitor, ros_argv, 'vehicle_dashboard').start()
    print(f'dashboard: serving {server.url} (Ctrl-C to stop)', flush=True)
    if args.duration:
        timer = threading.Timer(args.duration, lambda: (stop.set(), server.stop()))
        timer.daemon = True
        timer.start()
    try:
        server.run(stop)
    finally:
        stop.set()
        server.close()
        feeder.close()
        if bridge is not None:
            bridge.close()
    _write_report(monitor, args.report)
    print('dashboard: stopped', flush=True)
    return 1 if feeder.error is not None else 0


if __name__ == '__main__':
    sys.exit(monitor_main())
