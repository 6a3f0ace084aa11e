"""Exceptions of the fleet tools. A log's own trouble (a damaged bag, a bad mapping) is not raised:
it becomes that log's row in the summary table; these are for the run as a whole."""
from __future__ import annotations


class FleetError(Exception):
    """Base class of the fleet tools' errors."""


class ManifestError(FleetError, ValueError):
    """The list of logs is unusable: a manifest that does not parse or lacks a column, a glob that
    matches nothing, two logs with the same vehicle and log id, an id unfit for a folder name."""


class EngineError(FleetError):
    """The distributed engine is missing or unreachable (dask not installed, no scheduler at the
    address given)."""
