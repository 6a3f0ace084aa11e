"""The pip metadata of the workspace's Python packages (src/<package>/pyproject.toml), read as pip
reads it."""
from __future__ import annotations

import tomllib
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[2]
#: the packages with a pyproject.toml, each installable with pip
PACKAGES = ('vehicle_estimator', 'vehicle_source_sim')


def pyproject(package: str) -> dict:
    with open(REPO / 'src' / package / 'pyproject.toml', 'rb') as fh:
        return tomllib.load(fh)


def requirements(package: str, extras: tuple[str, ...] = ()) -> list[Requirement]:
    """The dependencies of ``package`` with ``extras``, those whose markers hold here."""
    project = pyproject(package)['project']
    out = [Requirement(r) for r in project['dependencies']]
    for extra in extras:
        out += [Requirement(r) for r in project['optional-dependencies'][extra]]
    return [r for r in out if r.marker is None or r.marker.evaluate(dict(default_environment(), extra=''))]


def name(requirement: Requirement | str) -> str:
    """The canonical distribution name (PEP 503): ``PyYAML`` and ``pyyaml`` are one."""
    return canonicalize_name(requirement.name if isinstance(requirement, Requirement) else requirement)
