"""Reproduction of the paper's experiments (Sec. 4) on the source simulator.

Needs the ``vehicle_source_sim`` package; the rest of ``vehicle_estimator`` does not.
"""
from .design import Design, NoiseDesign, identify_noise
from .runs import EKFRun, LinearRun, run_ekf, run_linear, run_open_loop

__all__ = ['Design', 'EKFRun', 'LinearRun', 'NoiseDesign', 'identify_noise', 'run_ekf', 'run_linear',
           'run_open_loop']
