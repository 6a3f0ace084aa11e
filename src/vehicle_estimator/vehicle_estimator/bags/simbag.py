"""Simulator runs straight to MCAP bags (rosbag2 folder, metadata version 8), faster than real time.

The bag holds what the simulator node publishes (``interface.sim_sample_messages``: the five
input topics with sensor noise, and ``/vehicle/ground_truth``), stamped ``start + k T`` in header
and log time, and, when the run perturbs parameters, ``/vehicle/true_parameters`` (their true
time series, ``interface.true_parameters_message``). The run's description (scenario, seed,
perturbation lambdas, T) goes into the bag's ``custom_data`` under ``vehicle_estimator`` (YAML).
"""
from __future__ import annotations

import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .. import interface as itf
from .cdr import BatchEncoder
from .errors import BagError
from .typestores import writer_typestore

CUSTOM_KEY = 'vehicle_estimator'
#: Samples serialised per batch (bounds memory for long runs).
BATCH = 5000


def run_description(sim: Any, start_ns: int) -> dict[str, Any]:
    return {'source': 'vehicle-estimator sim-to-bag', 'scenario': sim.scenario, 'seed': int(sim.seed),
            'T': float(sim.T), 'samples': int(sim.N), 'start_ns': int(start_ns),
            'perturb': {k: float(v) for k, v in (sim.perturb or {}).items()},
            'noise_std': {k: float(v) for k, v in sim.noise.std().items()}}


def read_description(custom_data: Mapping[str, str]) -> dict[str, Any]:
    """The run description written by :func:`write_sim_bag` ({} when absent)."""
    text = custom_data.get(CUSTOM_KEY)
    if not text:
        return {}
    try:
        out = yaml.safe_load(text)
    except yaml.YAMLError:
        return {}
    return out if isinstance(out, dict) else {}


def write_sim_bag(sim: Any, out: str | os.PathLike, start_ns: int = 0, overwrite: bool = False,
                  compress: bool = True) -> Path:
    """Write a ``vehicle_source_sim.SimResult`` as a rosbag2/MCAP folder at ``out``."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    out = Path(out)
    if out.exists():
        if not overwrite:
            raise BagError(f'{out} exists already; remove it or pass overwrite (--force)')
        if not (out / 'metadata.yaml').is_file():
            raise BagError(f'{out} exists and is not a bag; not overwriting it')
        shutil.rmtree(out)
    store = writer_typestore()
    noise_var = {k: v * v for k, v in sim.noise.std().items()}
    pnames = itf.sim_true_parameter_names(sim)
    topics = list(itf.INPUT_TOPICS) + [itf.TOPIC_GROUND_TRUTH] + ([itf.TOPIC_TRUE_PARAMETERS] if pnames else [])
    stamps = [start_ns + int(round(k * sim.T * 1e9)) for k in range(sim.N)]

    def messages(k: int) -> dict[str, dict]:
        m = itf.sim_sample_messages(sim, k, stamps[k], noise_var)
        if pnames:
            m[itf.TOPIC_TRUE_PARAMETERS] = itf.true_parameters_message(
                stamps[k], {n: sim.eta_true[n][k] for n in pnames})
        return m

    writer = Writer(out, version=8, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    desc = run_description(sim, start_ns)
    desc['true_parameters'] = pnames
    writer.set_custom_data(CUSTOM_KEY, yaml.safe_dump(desc, sort_keys=True))
    with writer:
        conns = {t: writer.add_connection(t, itf.MESSAGE_TYPES[t], typestore=store) for t in topics}
        first = messages(0)
        enc = {t: BatchEncoder(store, itf.MESSAGE_TYPES[t], first[t]) for t in topics}
        for a in range(0, sim.N, BATCH):
            batch = [first] if a == 0 else []
            batch += [messages(k) for k in range(a + len(batch), min(sim.N, a + BATCH))]
            datas = {t: enc[t].encode_bytes([m[t] for m in batch]) for t in topics}
            for i in range(len(batch)):
                for t in topics:
                    writer.write(conns[t], stamps[a + i], datas[t][i])
    return out


