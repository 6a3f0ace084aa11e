"""Exceptions of the observer-model subpackage."""


class ModelError(Exception):
    """Base class of observer-model errors."""


class UnknownParameterError(ModelError, KeyError):
    """A parameter name that is not one of the observer parameters (``parameters.PARAM_NAMES``)."""

    def __init__(self, name: str, valid: tuple[str, ...], hint: str) -> None:
        super().__init__(f'unknown parameter {name!r}; {hint}')
        self.name = name
        self.valid = valid

    def __str__(self) -> str:  # KeyError would quote the whole message
        return self.args[0]


class SensorConfigError(ModelError, ValueError):
    """A sensor set-up that cannot be built (unknown kind, bad position, duplicate name)."""


class ParameterValueError(ModelError, ValueError):
    """A parameter value outside its physical range or of the wrong type."""
