"""Starting the suite's nodes as processes, without ROS 2 launch (ROS-free helpers).

- :func:`allocate_domain_id`: a ROS_DOMAIN_ID that no other run on this machine holds (an
  exclusive lock on ``/tmp/vehicle_estimator_ros_domains/<id>.lock``, the scheme of the tests'
  ``test/conftest.py``), never 0 (the default domain) or the caller's.
- :func:`ros_environment`: the environment for a node: that domain and loopback-only discovery.
- :class:`NodeProcess`: one node (``python -m <module> --ros-args ...``) with its log file,
  stopped with SIGTERM (then SIGKILL after a timeout).
- :func:`node_parameters`: a node's ``ros__parameters`` from a loaded parameter file
  (``/**:``, ``<node>:`` or ``/<node>:`` at the top, as ``--params-file`` accepts them).
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

LOCK_DIR = Path(tempfile.gettempdir()) / 'vehicle_estimator_ros_domains'
DOMAIN_IDS = range(1, 102)
MODULES = {'sim_node': 'vehicle_source_sim.nodes.sim_node', 'ekf_node': 'vehicle_estimator.nodes.ekf_node',
           'recorder': 'vehicle_estimator.nodes.recorder', 'player': 'vehicle_estimator.nodes.player'}


def node_parameters(data: object, node_name: str) -> dict:
    """The ``ros__parameters`` that a ROS 2 parameter file (already loaded with YAML) sets for the
    node ``node_name`` in the root namespace: the sections ``/**``, ``/**/node_name``,
    ``node_name`` and ``/node_name``, merged in file order (as rcl does: a later section wins)."""
    if not isinstance(data, Mapping):
        return {}
    names = {'/**', '/**/' + node_name, node_name, '/' + node_name}
    merged: dict = {}
    for key, section in data.items():
        if key in names and isinstance(section, Mapping) and isinstance(section.get('ros__parameters'), Mapping):
            merged.update(section['ros__parameters'])
    return merged


def allocate_domain_id(candidates: Sequence[int] = DOMAIN_IDS) -> tuple[int, IO]:
    """``(domain id, lock file)``: the id stays reserved while the lock file is open."""
    LOCK_DIR.mkdir(mode=0o777, exist_ok=True)
    caller = os.environ.get('ROS_DOMAIN_ID')
    for domain in candidates:
        if domain == 0 or str(domain) == caller:
            continue
        lock = open(LOCK_DIR / f'{domain}.lock', 'a')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        return domain, lock
    raise RuntimeError(f'no free ROS domain id in {candidates} (locks in {LOCK_DIR})')


def force_loopback(environ: dict[str, str] | os._Environ) -> None:
    """DDS discovery on loopback only (project rule): no static peers, no profile files."""
    environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    for name in ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY', 'FASTRTPS_DEFAULT_PROFILES_FILE',
                 'FASTDDS_DEFAULT_PROFILES_FILE'):
        environ.pop(name, None)


def ros_environment(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['PYTHONUNBUFFERED'] = '1'
    force_loopback(env)
    return env


def node_command(executable: str, ros_args: Sequence[str] = (), args: Sequence[str] = ()) -> list[str]:
    """``python -m <module of executable> [args] --ros-args ...`` (works in the venv and on a
    colcon install alike, whichever python runs this)."""
    cmd = [sys.executable, '-m', MODULES.get(executable, executable), *args]
    if ros_args:
        cmd += ['--ros-args', *ros_args]
    return cmd


class NodeProcess:
    """A node in its own process; stdout and stderr go to ``log`` (a path) or are captured."""

    def __init__(self, executable: str, env: Mapping[str, str], ros_args: Sequence[str] = (),
                 args: Sequence[str] = (), log: str | os.PathLike | None = None, cwd: str | os.PathLike | None = None):
        self.name = executable
        self.cmd = node_command(executable, ros_args, args)
        self.log_path = Path(log) if log is not None else None
        self._log = open(self.log_path, 'w') if self.log_path else None
        self.proc = subprocess.Popen(self.cmd, env=dict(env), cwd=cwd, stdin=subprocess.DEVNULL,
                                     stdout=self._log if self._log else subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def output(self) -> str:
        """What the process wrote (after it ended)."""
        if self.log_path is not None:
            if self._log:
                self._log.flush()
            return self.log_path.read_text(errors='replace')
        return self.proc.stdout.read() if self.proc.stdout and self.proc.poll() is not None else ''

    def cpu_seconds(self) -> float | None:
        """User + system CPU time so far (Linux /proc), None if unavailable."""
        try:
            fields = Path(f'/proc/{self.pid}/stat').read_text().rsplit(')', 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
        except (OSError, IndexError, ValueError):
            return None

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        """Signal the process and wait for it; SIGKILL if it does not end within ``timeout``."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        if self._log:
            self._log.close()
            self._log = None
        return self.proc.returncode

    def wait(self, timeout: float | None = None) -> int:
        return self.proc.wait(timeout=timeout)
