"""Fleet scale: the single-log replay and identification over many logs of several vehicles, on
Dask distributed, into a Parquet dataset (docs/fleet.md). Needs the ``[fleet]`` extra.

    from vehicle_estimator.fleet import load_manifest, replay_fleet
    run = replay_fleet(load_manifest([], 'season.csv'), 'out/fleet', workers=2)
"""
from __future__ import annotations

from .dataset import read_table
from .errors import EngineError, FleetError, ManifestError
from .identify import identify_fleet
from .manifest import LogSpec
from .manifest import load as load_manifest
from .run import FleetRun, replay_fleet
from .tasks import replay_log

__all__ = ['EngineError', 'FleetError', 'FleetRun', 'LogSpec', 'ManifestError', 'identify_fleet', 'load_manifest',
           'read_table', 'replay_fleet', 'replay_log']
