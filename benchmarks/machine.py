"""The machine line printed by every benchmark (results are only comparable on one machine)."""
from __future__ import annotations

import os
import platform

import numpy as np


def describe() -> str:
    cpu = 'unknown CPU'
    try:
        with open('/proc/cpuinfo') as fh:
            for line in fh:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import numba
        jit = f', numba {numba.__version__}'
    except ImportError:
        jit = ''
    return f'{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}{jit}'
