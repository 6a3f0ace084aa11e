"""Exceptions of the identification subpackage."""


class IdentificationError(Exception):
    """Base class of noise-identification errors."""


class ReferenceRunError(IdentificationError, ValueError):
    """A reference run lacks a channel, is too short, or holds non-finite data."""


class FitError(IdentificationError, ValueError):
    """A parameter fit is impossible: unknown or repeated parameters, no data, a zero start value."""
