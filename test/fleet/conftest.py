"""A fleet of short generated logs (simulator runs written as bags, as test/bags does) and one local
Dask cluster of 2 workers shared by the module's runs (the fleet tools connect to its address)."""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('dask.distributed')
pytest.importorskip('pyarrow')

import vehicle_source_sim as vss  # noqa: E402
from vehicle_estimator import bags  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'estimator.yaml'
VEHICLES = ('car_a', 'car_b', 'car_c')
N_LOGS = 20
DURATION_S = 2.0
TRUNCATED, NAN_STEER = 'run07', 'run12'


def _write(sim, path: Path, start_ns: int) -> Path:
    return bags.write_sim_bag(sim, path, start_ns=start_ns, chunk_size=8192)


@pytest.fixture(scope='session')
def fleet_logs(tmp_path_factory):
    """20 logs of 3 vehicles (run00..run19, vehicle i % 3), one cut off at 60 % of its file, one
    whose steering channel is NaN throughout; and the manifest (CSV) naming them. car_c has a
    configuration of its own (a copy: the manifest's per-log column is what is tested)."""
    root = tmp_path_factory.mktemp('fleet_logs')
    own = root / 'car_c.yaml'
    own.write_text(CONFIG.read_text().replace('file: noise/', f'file: {CONFIG.parent}/noise/'))
    rows = ['path,vehicle,config']
    for i in range(N_LOGS):
        name, vehicle = f'run{i:02d}', VEHICLES[i % 3]
        sim = vss.simulate('cog_identification', seed=300 + i, duration=DURATION_S)
        if name == NAN_STEER:
            sim = copy.copy(sim)
            sim.sensors = {k: (np.full_like(v, np.nan) if k == 'steer' else v) for k, v in sim.sensors.items()}
        bag = _write(sim, root / vehicle / name, start_ns=i * 60_000_000_000)
        if name == TRUNCATED:
            f = next(bag.glob('*.mcap'))
            data = f.read_bytes()
            f.write_bytes(data[:int(len(data) * 0.6)])
        rows.append(f'{vehicle}/{name},{vehicle},{own.name if vehicle == "car_c" else CONFIG}')
    (root / 'fleet.csv').write_text('\n'.join(rows) + '\n')
    return root


@pytest.fixture(scope='session')
def scheduler():
    """The address of a local cluster of 2 workers (engine.cluster, as the CLI starts it)."""
    from vehicle_estimator.fleet.engine import cluster
    with cluster(None, 2) as client:
        yield client.scheduler.address
