"""Observer model of Sec. 2.2 (ROS-free): parameters, equations of motion, tyres, sensors."""
from .errors import ModelError, ParameterValueError, SensorConfigError, UnknownParameterError
from .observer import (N_BASE_STATES, STATE_NAMES, WHEELS, ModelEvaluation, ModelOptions, evaluate_sae,
                       wheel_inputs)
from .parameters import (PARAM_NAMES, PARAMETERS, SPECS, ParameterSpec, as_dict, default_parameters,
                         param_index, parameter_vector)
from .sensors import FOUR_ACCELEROMETERS, PAPER_SENSORS, SENSOR_KINDS, BodyPoint, Sensor, SensorSet
from .system import INPUT_NAMES, ObserverSystem, SystemOutputs

__all__ = [
    'BodyPoint', 'FOUR_ACCELEROMETERS', 'INPUT_NAMES', 'PAPER_SENSORS', 'PARAMETERS', 'PARAM_NAMES', 'SENSOR_KINDS',
    'N_BASE_STATES', 'SPECS', 'STATE_NAMES', 'WHEELS', 'ModelError', 'ModelEvaluation', 'ModelOptions', 'ObserverSystem',
    'ParameterSpec', 'ParameterValueError', 'Sensor', 'SensorConfigError', 'SensorSet', 'SystemOutputs',
    'UnknownParameterError', 'as_dict', 'default_parameters', 'evaluate_sae', 'param_index', 'parameter_vector',
    'wheel_inputs',
]
