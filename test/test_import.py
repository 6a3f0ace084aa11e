import importlib
import sys


def test_core_imports_without_rclpy():
    for name in ('vehicle_estimator', 'vehicle_source_sim'):
        importlib.import_module(name)
    assert 'rclpy' not in sys.modules
