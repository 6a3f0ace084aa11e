"""Exceptions of the identification subpackage."""


class IdentificationError(Exception):
    """Base class of noise-identification errors."""


class ReferenceRunError(IdentificationError, ValueError):
    """A reference run lacks a channel, is too short, or holds non-finite data."""
