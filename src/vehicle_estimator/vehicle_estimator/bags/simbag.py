"""Simulator runs straight to MCAP bags (rosbag2 folder, metadata version 8), faster than real time.

Written with :class:`bagfile.OutputBag` (the file structure of rosbags' MCAP writer, with chunk
CRCs and 64 KiB chunks, so damage is detected and a cut-off file loses little; rosbags, the mcap
library and Foxglove read it).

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

import numpy as np
import yaml

from .. import interface as itf
from .bagfile import OutputBag
from .cdr import BatchEncoder
from .errors import BagError
from .typestores import writer_typestore

CUSTOM_KEY = 'vehicle_estimator'
#: Samples serialised per batch (bounds memory for long runs).
BATCH = 5000
#: Uncompressed chunk size: a recording cut off mid-chunk loses at most the unreadable rest of
#: one chunk (rosbags' own writer uses 1 MiB, i.e. the whole of a small bag).
CHUNK_SIZE = 1 << 16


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
                  chunk_size: int = CHUNK_SIZE) -> Path:
    """Write a ``vehicle_source_sim.SimResult`` as a rosbag2/MCAP folder at ``out``."""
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
    stamps = np.array([start_ns + int(round(k * sim.T * 1e9)) for k in range(sim.N)], dtype=np.int64)

    def messages(k: int) -> dict[str, dict]:
        m = itf.sim_sample_messages(sim, k, int(stamps[k]), noise_var)
        if pnames:
            m[itf.TOPIC_TRUE_PARAMETERS] = itf.true_parameters_message(
                int(stamps[k]), {n: sim.eta_true[n][k] for n in pnames})
        return m

    desc = run_description(sim, start_ns)
    desc['true_parameters'] = pnames
    first = messages(0)
    enc = {t: BatchEncoder(store, itf.MESSAGE_TYPES[t], first[t]) for t in topics}
    with OutputBag(out, {t: itf.MESSAGE_TYPES[t] for t in topics}, store,
                   custom_data={CUSTOM_KEY: yaml.safe_dump(desc, sort_keys=True)}, chunk_size=chunk_size) as bag:
        for a in range(0, sim.N, BATCH):
            batch = [first] if a == 0 else []
            batch += [messages(k) for k in range(a + len(batch), min(sim.N, a + BATCH))]
            st = stamps[a:a + len(batch)]
            blocks, own = [], {}
            for t in topics:
                rows, o = enc[t].encode([m[t] for m in batch])
                blocks.append(rows)
                own.update({(t, i): b for i, b in o.items()})
            if not own:
                bag.write_rows(topics, st, blocks)
                continue
            for i in range(len(batch)):
                for j, t in enumerate(topics):
                    bag.write(t, int(st[i]), own.get((t, i)) or blocks[j][i].tobytes())
    return out
