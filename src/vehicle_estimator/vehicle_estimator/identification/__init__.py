"""Noise-matrix identification from reference runs (Secs. 4.1, 4.3, 4.5), ROS-free."""
from .errors import IdentificationError, ReferenceRunError
from .qrs import Residuals, ekf_residuals, identify, linear_residuals, nominal
from .reference import ReferenceRun

__all__ = ['IdentificationError', 'ReferenceRun', 'ReferenceRunError', 'Residuals',
           'ekf_residuals', 'identify', 'linear_residuals', 'nominal']
