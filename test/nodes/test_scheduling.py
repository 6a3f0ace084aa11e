"""ekf_node's ``sched_priority``: every thread under SCHED_FIFO, or a WARN naming the remedy."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vehicle_estimator.nodes.launch import NodeProcess

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT = 60.0

# in a child process, so that this test process keeps its own scheduling
CHILD = r'''
import json, os, threading
from vehicle_estimator.nodes.ros import fifo_scheduling

def each_thread(get):
    got = set()
    for t in os.listdir('/proc/self/task'):
        try:
            got.add(get(int(t)))
        except ProcessLookupError:        # a thread that ended since the listing
            pass
    return sorted(got)

def policies():
    return each_thread(os.sched_getscheduler)

stop = threading.Event()
workers = [threading.Thread(target=stop.wait, daemon=True) for _ in range(2)]
for t in workers:
    t.start()
out = {'default': fifo_scheduling(0), 'before': policies()}
try:
    out['result'] = fifo_scheduling(3)
    out['priorities'] = each_thread(lambda t: os.sched_getparam(t).sched_priority)
except PermissionError as exc:
    out['error'] = str(exc)
late = []
t = threading.Thread(target=lambda: late.append(os.sched_getscheduler(0)))
t.start(); t.join()
out['after'], out['late'] = policies(), late[0]
stop.set()
print(json.dumps(out))
'''


def _child(*prefix):
    run = subprocess.run([*prefix, sys.executable, '-c', CHILD], capture_output=True, text=True, timeout=TIMEOUT)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_fifo_scheduling_reaches_every_thread_or_names_the_remedy():
    out = _child()
    assert out['default'] == 'unchanged (SCHED_OTHER)' and out['before'] == [os.SCHED_OTHER]
    if 'error' in out:                    # an unprivileged machine: nothing changed, the remedy named
        assert 'CAP_SYS_NICE' in out['error'] and 'rtprio 3' in out['error'], out['error']
        assert out['after'] == [os.SCHED_OTHER] and out['late'] == os.SCHED_OTHER
    else:
        assert out['result'].startswith('SCHED_FIFO 3 (') and out['priorities'] == [3], out
        assert out['after'] == [os.SCHED_FIFO] and out['late'] == os.SCHED_FIFO   # a later thread inherits it


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which('setpriv') is None,
                    reason='needs root and setpriv to take CAP_SYS_NICE away from a child')
def test_without_the_capability_nothing_changes_and_the_remedy_is_named():
    out = _child('setpriv', '--inh-caps=-sys_nice', '--bounding-set=-sys_nice')
    assert 'not permitted' in out['error'] and 'CAP_SYS_NICE' in out['error'] and 'RLIMIT_RTPRIO 0/0' in out['error']
    assert out['after'] == [os.SCHED_OTHER] and out['late'] == os.SCHED_OTHER


def _policies(pid):
    got = {}
    for t in os.listdir(f'/proc/{pid}/task'):
        try:
            got[int(t)] = (os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
        except (ProcessLookupError, FileNotFoundError):
            pass
    return got


def test_ekf_node_runs_every_thread_at_its_sched_priority(ros_env, tmp_path):
    log = tmp_path / 'ekf.log'
    node = NodeProcess('ekf_node', ros_env, ['--params-file', str(ROOT / 'config' / 'ekf_node.yaml'),
                                             '-p', 'sched_priority:=7'], log=log, cwd=ROOT)
    try:
        deadline = time.monotonic() + TIMEOUT
        while 'scheduling ' not in log.read_text(errors='replace'):
            assert node.poll() is None, log.read_text()
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        text = log.read_text(errors='replace')
        threads = _policies(node.pid)
    finally:
        rc = node.stop(signal.SIGTERM)
    assert rc == 0, node.output()
    if 'not permitted' in text:
        assert 'WARN' in text and 'CAP_SYS_NICE' in text and 'scheduling unchanged (SCHED_OTHER)' in text, text
        assert {p for p, _ in threads.values()} == {os.SCHED_OTHER}
    else:
        assert 'scheduling SCHED_FIFO 7' in text, text
        assert len(threads) > 3 and set(threads.values()) == {(os.SCHED_FIFO, 7)}, threads
