"""The Foxglove and PlotJuggler layouts in layouts/ parse, and every series they plot names a topic
of the contract and a field its message has (src/estimator_msgs/msg, the standard types, the
monitor's /monitor/verdict), with the parameter and sensor names (or array indices) of the shipped
estimator configuration. ROS-free."""
import json
import pathlib
import re
import xml.etree.ElementTree as ET

import pytest

from vehicle_estimator import config as est_config
from vehicle_estimator import interface as itf
from vehicle_estimator.monitor import foxglove as fx

REPO = pathlib.Path(__file__).resolve().parents[2]
FOXGLOVE = REPO / 'layouts' / 'vehicle_estimator.foxglove.json'
PLOTJUGGLER = REPO / 'layouts' / 'vehicle_estimator.plotjuggler.xml'
CFG = est_config.load(REPO / 'config' / 'estimator.yaml')
PARAMS = list(CFG.adapted_names)          # the order of /estimator/parameters.parameters
SENSORS = list(CFG.sensors.names)         # the order of /estimator/innovations.sensors
TOPICS = dict(itf.MESSAGE_TYPES) | itf.SMOOTHED_TYPES      # the smoothed ones: replay --smooth's bag
# fields of the diagnostics the EKF node publishes (its DiagnosticStatus name and hardware_id)
EKF_NODE = (REPO / 'src/vehicle_estimator/vehicle_estimator/nodes/ekf_node.py').read_text()


def schema_of(topic):
    if topic == fx.VERDICT_TOPIC:
        return fx.verdict_schema()
    return fx.json_schema(TOPICS[topic])


def resolve(schema, steps, where):
    """Walk ``steps`` (field names; ``('[]', filter)`` for an array element) through a JSON schema;
    returns the leaf schema."""
    node = schema
    for step in steps:
        if isinstance(step, tuple):
            assert node.get('type') == 'array', f'{where}: {step} on a non-array'
            node = node['items']
            field, value = step[1]
            if field is not None:
                assert field in node['properties'], f'{where}: no field {field!r} to filter on'
                allowed = {'name': PARAMS, 'sensor': SENSORS}.get(field)
                if allowed is not None:
                    assert value in allowed, f'{where}: {field}=={value!r} is not configured ({allowed})'
            continue
        props = node.get('properties')
        assert props is not None and step in props, f'{where}: no field {step!r} (have {sorted(props or ())})'
        node = props[step]
    return node


FOX_STEP = re.compile(r'\.([A-Za-z_]\w*)|\[:\](?:\{(\w+)=="([^"]*)"\})?|\.@(\w+)')


def foxglove_path(path):
    """``(topic, steps, modifiers)`` of a Foxglove message path such as
    ``/estimator/parameters.parameters[:]{name=="b"}.std.@log10``."""
    topic = max((t for t in [*TOPICS, fx.VERDICT_TOPIC] if path == t or path.startswith(t + '.')), key=len,
                default=None)
    assert topic is not None, f'{path}: not a topic of the contract'
    rest, steps, mods, pos = path[len(topic):], [], [], 0
    while pos < len(rest):
        m = FOX_STEP.match(rest, pos)
        assert m, f'{path}: cannot read {rest[pos:]!r}'
        if m.group(1):
            steps.append(m.group(1))
        elif m.group(4):
            mods.append(m.group(4))
        else:
            steps.append(('[]', (m.group(2), m.group(3))))
        pos = m.end()
    return topic, steps, mods


@pytest.fixture(scope='module')
def foxglove_layout():
    return json.loads(FOXGLOVE.read_text())


def _mosaic_panels(node, panels):
    if isinstance(node, str):
        out = [node]
        for tab in panels[node].get('tabs', []):
            out += _mosaic_panels(tab['layout'], panels)
        return out
    assert set(node) >= {'first', 'second', 'direction'}, node
    return _mosaic_panels(node['first'], panels) + _mosaic_panels(node['second'], panels)


def test_foxglove_layout_panels_are_placed(foxglove_layout):
    lay = foxglove_layout
    assert set(lay) >= {'configById', 'layout', 'globalVariables', 'userNodes', 'playbackConfig'}
    placed = _mosaic_panels(lay['layout'], lay['configById'])
    assert sorted(placed) == sorted(lay['configById']), 'a panel is configured but not placed, or placed twice'
    kinds = {p.split('!')[0] for p in placed}
    assert {'Plot', 'Tab', 'DiagnosticSummary', 'StateTransitions', 'Table'} <= kinds
    assert lay['configById']['DiagnosticSummary!diagnostics']['topicToRender'] == itf.TOPIC_DIAGNOSTICS


def _foxglove_paths(layout):
    for pid, cfg in layout['configById'].items():
        for p in cfg.get('paths', []):
            yield pid, p['value']
        if 'topicPath' in cfg:
            yield pid, cfg['topicPath']


def test_foxglove_layout_names_existing_topics_and_fields(foxglove_layout):
    seen_topics, plotted = set(), set()
    modifiers = {'log10', 'negative', 'abs'}
    for pid, path in _foxglove_paths(foxglove_layout):
        topic, steps, mods = foxglove_path(path)
        leaf = resolve(schema_of(topic), steps, f'{pid}: {path}')
        assert set(mods) <= modifiers, (pid, path)
        if pid.startswith('Plot!'):
            assert 'number' in leaf.get('type', ()) or leaf.get('type') == 'integer', f'{pid}: {path} is not numeric'
        seen_topics.add(topic)
        plotted.add(path)
    # what the issue asks for: the state, the parameters with sigma, every sensor's innovation, diagnostics
    assert {itf.TOPIC_STATE, itf.TOPIC_PARAMETERS, itf.TOPIC_INNOVATIONS, itf.TOPIC_GROUND_TRUTH,
            fx.VERDICT_TOPIC} <= seen_topics
    for n in PARAMS:
        for field in ('value', 'lower', 'upper', 'std.@log10'):
            assert f'/estimator/parameters.parameters[:]{{name=="{n}"}}.{field}' in plotted, (n, field)
    for s in SENSORS:
        assert f'/estimator/innovations.sensors[:]{{sensor=="{s}"}}.innovation' in plotted, s
    for k in ('u', 'v', 'r', 'sideslip'):
        assert f'/estimator/state.{k}' in plotted and f'/vehicle/ground_truth.{k}' in plotted


def test_foxglove_path_reader_rejects_what_does_not_exist():
    """The checks above can fail: a wrong field, a wrong parameter name, a wrong topic."""
    with pytest.raises(AssertionError, match='no field'):
        topic, steps, _ = foxglove_path('/estimator/parameters.parameters[:]{name=="b"}.sigma')
        resolve(schema_of(topic), steps, 'x')
    with pytest.raises(AssertionError, match='not configured'):
        topic, steps, _ = foxglove_path('/estimator/parameters.parameters[:]{name=="Izz"}.value')
        resolve(schema_of(topic), steps, 'x')
    with pytest.raises(AssertionError, match='not a topic'):
        foxglove_path('/estimator/parameter.parameters')


# -- PlotJuggler -----------------------------------------------------------------------------
PJ_INDEX = re.compile(r'^(\w+)\[(\d+)\]$')


def plotjuggler_series(name):
    """Check one PlotJuggler series name (``/topic/field/array[i]/field``) against the messages;
    returns ``(topic, [(array field, index), ...])``."""
    if name.startswith(itf.TOPIC_DIAGNOSTICS + '/'):
        # the ROS 2 parser names diagnostics <hardware_id>/<status name>/<key> (or level, message)
        hw, status, key = name[len(itf.TOPIC_DIAGNOSTICS) + 1:].split('/')
        assert hw == 'vehicle_estimator' and "hardware_id='vehicle_estimator'" in EKF_NODE, name
        assert status == 'ekf_node: filter' and "name=f'{self.get_name()}: filter'" in EKF_NODE, name
        assert key in ('level', 'message') or f"'{key}':" in EKF_NODE, f'{name}: the EKF node sends no {key!r}'
        return itf.TOPIC_DIAGNOSTICS, []
    topic = max((t for t in TOPICS if name.startswith(t + '/')), key=len, default=None)
    assert topic is not None, f'{name}: not a topic of the contract'
    node, indices = fx.json_schema(TOPICS[topic]), []
    for part in name[len(topic) + 1:].split('/'):
        m = PJ_INDEX.match(part)
        field = m.group(1) if m else part
        assert field in node.get('properties', {}), f'{name}: no field {field!r}'
        node = node['properties'][field]
        if m:
            assert node['type'] == 'array', f'{name}: {field} is not an array'
            indices.append((field, int(m.group(2))))
            node = node['items']
    assert 'number' in node.get('type', ()) or node.get('type') == 'integer', f'{name}: not numeric'
    return topic, indices


def _index_name(field, i):
    names = {'parameters': PARAMS, 'sensors': SENSORS}[field]
    assert i < len(names), f'{field}[{i}]: only {len(names)} configured'
    return names[i]


@pytest.fixture(scope='module')
def plotjuggler_layout():
    return ET.parse(PLOTJUGGLER).getroot()


def test_plotjuggler_layout_names_existing_topics_fields_and_indices(plotjuggler_layout):
    root = plotjuggler_layout
    assert root.tag == 'root' and root.find('tabbed_widget') is not None
    snippets = {s.get('name'): s for s in root.iter('snippet')}
    sources = []
    for s in snippets.values():
        linked = s.findtext('linked_source')
        extra = [e.text for e in s.find('additional_sources')]
        sources += [linked, *extra]
        assert s.findtext('function').startswith('return '), s.get('name')
    checked = 0
    for area in root.iter('DockArea'):
        title = area.get('name')
        for c in area.iter('curve'):
            name = c.get('name')
            names = [name] if name not in snippets else \
                [snippets[name].findtext('linked_source'), *[e.text for e in snippets[name].find('additional_sources')]]
            for n in names:
                topic, indices = plotjuggler_series(n)
                # the dock area and snippet titles name the parameter / sensor the index stands for
                for field, i in indices:
                    named = _index_name(field, i)
                    assert re.search(rf'\b{named}\b', title), (title, n, named)
                    if name in snippets:
                        assert name.startswith(named + ' '), (name, n, named)
                checked += 1
    assert checked >= 30
    for s in sources:
        plotjuggler_series(s)
    topics = root.find(".//plugin[@ID='ROS2 Topic Subscriber']/selected_topics").get('value').split(';')
    assert set(topics) <= set(TOPICS) and {itf.TOPIC_PARAMETERS, itf.TOPIC_STATE, itf.TOPIC_INNOVATIONS,
                                           itf.TOPIC_DIAGNOSTICS} <= set(topics)
    curves = {c.get('name') for c in root.iter('curve')}
    for n in PARAMS:
        assert f'{n} log10 1-sigma' in curves and f'{n} +2 sigma (clipped)' in curves
    for s in SENSORS:
        assert f'{s} innovation / std' in curves


def test_plotjuggler_series_reader_rejects_what_does_not_exist():
    with pytest.raises(AssertionError, match='no field'):
        plotjuggler_series('/estimator/parameters/parameters[1]/sigma')
    with pytest.raises(AssertionError, match='only 2 configured'):
        _index_name('parameters', 2)
    with pytest.raises(AssertionError, match='sends no'):
        plotjuggler_series('/diagnostics/vehicle_estimator/ekf_node: filter/no_such_key')
