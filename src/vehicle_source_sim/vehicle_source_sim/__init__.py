"""Reference ("source") vehicle simulator (ROS-free library).

A full-body vehicle model (6-DOF rigid body, independent suspension with anti-roll bars,
inertia-less wheels vertically, wheel spin with a front-wheel-drive driveline, combined-slip
Pacejka tyres with load- and camber-dependent friction, road load) that produces the true
states, tyre forces and physical sensor signals the estimator is judged against.
See ``docs/source_model.md``.
"""
from .params import (OBSERVER_PARAMETER_NAMES, SENSOR_NAMES, ConfigError, NoiseConfig, SensorLayout,
                     SourceParams, default_config_path, load_config)
from .scenarios import SCENARIOS, Scenario, band_limited_noise, constant_scenario, get_scenario, list_scenarios
from .sim import SimResult, SimulationError, load_npz, simulate, specific_force_at, trim_straight

__all__ = [
    'OBSERVER_PARAMETER_NAMES', 'SCENARIOS', 'SENSOR_NAMES', 'ConfigError', 'NoiseConfig', 'Scenario',
    'SensorLayout', 'SimResult', 'SimulationError', 'SourceParams', 'band_limited_noise', 'constant_scenario',
    'default_config_path', 'get_scenario', 'list_scenarios', 'load_config', 'load_npz', 'simulate',
    'specific_force_at', 'trim_straight',
]
