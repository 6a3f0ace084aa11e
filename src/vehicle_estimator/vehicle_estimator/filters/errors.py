"""Exceptions of the filters subpackage."""


class FilterError(Exception):
    """Base class of filter errors."""


class FilterDivergedError(FilterError):
    """The filter state or covariance became non-finite or non-positive-definite."""


class NoiseMatrixError(FilterError, ValueError):
    """Noise matrices of the wrong shape, not symmetric positive (semi-)definite, or mismatched names."""


class MeasurementError(FilterError, ValueError):
    """A measurement or input vector of the wrong shape."""
