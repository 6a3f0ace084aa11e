"""Combined state and parameter estimation of vehicle handling dynamics (ROS-free core).

The names most users need, importable from here::

    import vehicle_estimator as ve
    config = ve.load_config('config/estimator.yaml')     # an EstimatorConfig
    est = ve.Estimator(config)          # est.step(measurements, steer, w) -> Estimate; run_block(...)
    result = ve.replay('bags/my_log', config, 'out/my_log')   # needs the [bags] extra

Each is imported on first use (PEP 562), so ``import vehicle_estimator`` stays cheap and
imports neither numba nor rclpy; the ROS 2 nodes are in :mod:`vehicle_estimator.nodes`.
"""
from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

#: public name -> (module, attribute)
_EXPORTS = {
    'Estimator': ('.estimator', 'Estimator'),
    'Estimate': ('.estimator', 'Estimate'),
    'EstimatorConfig': ('.config', 'EstimatorConfig'),
    'ReplayResult': ('.bags.replay', 'ReplayResult'),
    'replay': ('.bags.replay', 'replay'),
}

__all__ = ['__version__', 'load_config', *sorted(_EXPORTS)]

if TYPE_CHECKING:
    from .bags.replay import ReplayResult, replay
    from .config import EstimatorConfig
    from .estimator import Estimate, Estimator


def load_config(path: str | os.PathLike) -> EstimatorConfig:
    """The configuration file at ``path`` (:func:`vehicle_estimator.config.load`), found as the
    command line finds it (:func:`vehicle_estimator.config.resolve_path`): relative to the working
    directory, else to the source tree, else to the installed share folder, so that the shipped
    ``config/estimator.yaml`` loads from an installed copy too."""
    from . import config
    return config.load(config.resolve_path(path))


def __getattr__(name: str) -> Any:
    if name == '__version__':
        from importlib.metadata import PackageNotFoundError, version
        try:
            value = version(__name__)
        except PackageNotFoundError:        # the source tree on sys.path, not installed
            value = '0+unknown'
    elif name in _EXPORTS:
        module, attribute = _EXPORTS[name]
        value = getattr(importlib.import_module(module, __name__), attribute)
    else:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
