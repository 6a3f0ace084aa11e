"""Filters (ROS-free): adaptive EKF with correlated noise (Sec. 3.2-3.3) and the linear KF (Sec. 3.1)."""
from .ekf import EKFOptions, ExtendedKalmanFilter, FilterCounters, FilterHistory, StepResult, run_filter
from .errors import FilterDivergedError, FilterError, MeasurementError, NoiseMatrixError
from .linear_kf import LINEAR_STATES, LinearKalmanFilter, LinearModel, riccati_gain
from .noise import NoiseMatrices

__all__ = [
    'EKFOptions', 'ExtendedKalmanFilter', 'FilterCounters', 'FilterDivergedError', 'FilterError', 'FilterHistory',
    'LINEAR_STATES', 'LinearKalmanFilter', 'LinearModel', 'MeasurementError', 'NoiseMatrices', 'NoiseMatrixError',
    'StepResult', 'riccati_gain', 'run_filter',
]
