"""Exceptions of the estimator's configuration layer."""


class ConfigError(ValueError):
    """A configuration file or value that cannot be used; the message names the key and the
    valid choices."""
