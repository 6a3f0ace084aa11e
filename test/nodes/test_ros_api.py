"""ekf_node's declared parameters are the table of ``nodes.ekf_parameters``; docs/ros_api.md is
generated from it and current; config/ekf_node.yaml lists every parameter with its default;
every parameter the node reads is declared."""
from __future__ import annotations

import ast
from pathlib import Path

import yaml

from vehicle_estimator.nodes import ekf_parameters as EP
from vehicle_estimator.nodes.launch import node_parameters

from ..ros.test_launch_files import flatten

ROOT = Path(__file__).resolve().parents[2]


def test_the_ros_api_page_is_generated_from_the_declarations():
    page = (ROOT / 'docs' / 'ros_api.md').read_text()
    assert page == EP.markdown(), 'docs/ros_api.md is stale: run vehicle-estimator ros-api --out docs/ros_api.md'
    for prm in EP.PARAMETERS:
        assert f'| `{prm.name}` |' in page


def test_the_parameter_file_lists_every_parameter_with_its_default():
    listed = flatten(node_parameters(yaml.safe_load((ROOT / 'config' / 'ekf_node.yaml').read_text()), 'ekf_node'))
    declared = {prm.name: prm.default for prm in EP.PARAMETERS}
    assert sorted(listed) == sorted(declared)
    for name, default in declared.items():
        assert listed[name] == default and type(listed[name]) is type(default), (name, listed[name], default)


def test_every_parameter_the_node_reads_is_declared():
    tree = ast.parse((ROOT / 'src' / 'vehicle_estimator' / 'vehicle_estimator' / 'nodes' / 'ekf_node.py').read_text())
    read = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, str):
            base = node.value
            if (isinstance(base, ast.Name) and base.id == 'p') or (isinstance(base, ast.Attribute) and base.attr == 'params'):
                read.add(node.slice.value)
    assert len(read) > 15
    assert read <= {prm.name for prm in EP.PARAMETERS}, read - {prm.name for prm in EP.PARAMETERS}
