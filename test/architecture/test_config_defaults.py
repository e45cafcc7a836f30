"""
Each node's YAML in config/ says what the node's code declares: names, values and types.

A node's declared defaults are read without a ROS context: ``rclpy.node.Node.__init__`` is
made a no-op, ``declare_parameter(s)`` records what the node passes, and the first call
that is not a declaration (reading a parameter, making a publisher, logging) ends the
construction. Every key of the YAML must be declared with the YAML's value and type (ROS 2
refuses an integer for a double parameter at start-up), every declared parameter must be in
the YAML but those left out on purpose, and the few values the YAML sets apart from the
code, on purpose, are listed with their reasons.
"""

import importlib
import math
from pathlib import Path

import pytest
import yaml

CONFIG = Path(__file__).resolve().parents[2] / 'config'
# node name (and config/<name>.yaml) -> the class that declares its parameters
NODES = {
    'ssl_node': 'binaural_ssl.nodes.ssl_node:SslNode',
    'head_controller_node': 'binaural_ssl.nodes.head_controller_node:HeadControllerNode',
    'asr_bridge_node': 'binaural_ssl.nodes.asr_bridge_node:AsrBridgeNode',
    'mock_neck_node': 'binaural_ssl.nodes.mock_neck_node:MockNeckNode',
    'audio_capture_node': 'binaural_ssl.nodes.audio_capture_node:AudioCaptureNode',
    'bag_player': 'binaural_ssl.nodes.bag_player:BagPlayer',
    'audio_common_relay': 'binaural_ssl.nodes.audio_common_relay:AudioCommonRelay',
    'virtual_room_node': 'binaural_ssl.lab.virtual_room_node:VirtualRoomNode',
}
# Declared, but not in the YAML, on purpose.
OMITTED = {
    # NaN means "the engine's calibrated value" (docs/interfaces.md); worker: process or thread.
    'asr_bridge_node': {'reject_threshold', 'min_gap', 'min_margin', 'worker'},
    # bag is given on the command line; topics and wait_topics are unset string arrays.
    'bag_player': {'bag', 'topics', 'wait_topics'},
}
# (node, parameter) -> (YAML value, code default): the YAML's simulated neck lags and is
# noisy as a real one would be; the code's default joint is ideal, for in-process tests.
APART = {
    ('mock_neck_node', 'latency_s'): (0.02, 0.0),
    ('mock_neck_node', 'encoder_noise_deg'): (0.1, 0.0),
}
# Node methods that end the recording: whatever a node does once it has declared.
AFTER_DECLARING = ('get_parameter', 'get_parameters', 'get_parameter_or',
                   'get_parameters_by_prefix', 'create_publisher', 'create_subscription',
                   'create_timer', 'get_logger', 'get_clock', 'add_on_set_parameters_callback',
                   'add_post_set_parameters_callback')


class _Declared(Exception):
    """Raised by the first call after the declarations: the constructor stops there."""


def declared_defaults(node_class, monkeypatch) -> dict:
    """Return ``name -> default`` of what ``node_class()`` declares (no rclpy context)."""
    from rclpy.node import Node

    found = {}

    def declare_parameter(self, name, value=None, descriptor=None, ignore_override=False):
        found[name] = value

    def declare_parameters(self, namespace, parameters, ignore_override=False):
        for name, value, *_ in (p if isinstance(p, tuple) else (p, None) for p in parameters):
            found[f'{namespace}.{name}' if namespace else name] = value

    def stop(self, *args, **kwargs):
        raise _Declared

    monkeypatch.setattr(Node, '__init__', lambda self, *args, **kwargs: None)
    monkeypatch.setattr(Node, 'declare_parameter', declare_parameter)
    monkeypatch.setattr(Node, 'declare_parameters', declare_parameters)
    for method in AFTER_DECLARING:
        monkeypatch.setattr(Node, method, stop)
    with pytest.raises(_Declared):
        node_class()
    return found


def yaml_parameters(name: str) -> dict:
    """Return the ``ros__parameters`` of config/<name>.yaml (keyed by the node's name)."""
    document = yaml.safe_load((CONFIG / f'{name}.yaml').read_text(encoding='utf-8'))
    assert list(document) == [name] and list(document[name]) == ['ros__parameters']
    return document[name]['ros__parameters']


def _same(a, b) -> bool:
    """Tell if two parameter values are equal and of one ROS type (bool, int, float, ...)."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if type(a) is not type(b):
        return False
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


def differences(node: str, in_yaml: dict, declared: dict) -> list[str]:
    """Return one line per way the YAML and the declared defaults part (empty: they agree)."""
    lines = []
    for key, value in in_yaml.items():
        if key not in declared:
            lines.append(f'{key}: in the YAML, not declared by the node')
        elif (node, key) in APART:
            if (value, declared[key]) != APART[node, key]:
                lines.append(f'{key}: YAML {value!r}, code {declared[key]!r}; '
                             f'listed apart as {APART[node, key]!r}')
        elif not _same(value, declared[key]):
            lines.append(f'{key}: YAML {value!r} ({type(value).__name__}), code default '
                         f'{declared[key]!r} ({type(declared[key]).__name__})')
    for key in sorted(set(declared) - set(in_yaml) - OMITTED.get(node, set())):
        lines.append(f'{key}: declared (default {declared[key]!r}), missing from the YAML')
    return lines


def node_class(name: str):
    """Import and return the class of a node."""
    module, cls = NODES[name].split(':')
    return getattr(importlib.import_module(module), cls)


def test_every_yaml_in_config_is_a_node_here():
    """config/*.yaml are exactly the nodes this test reads (a new node's YAML joins NODES)."""
    assert sorted(p.stem for p in CONFIG.glob('*.yaml')) == sorted(NODES)


@pytest.mark.parametrize('name', sorted(NODES))
def test_the_yaml_holds_the_code_defaults(name, monkeypatch):
    """Same names, values and types, but what is listed as left out or set apart."""
    declared = declared_defaults(node_class(name), monkeypatch)
    assert differences(name, yaml_parameters(name), declared) == []
    assert OMITTED.get(name, set()) <= set(declared)


def test_a_changed_value_type_or_name_is_caught(monkeypatch):
    """A YAML edited in each way the check guards against gives one line per change."""
    declared = declared_defaults(node_class('ssl_node'), monkeypatch)
    in_yaml = yaml_parameters('ssl_node')
    assert differences('ssl_node', in_yaml, declared) == []
    edited = dict(in_yaml, window_s=0.4, sample_rate_hz=16000.0, hop_seconds=0.25)
    del edited['tracking']
    assert differences('ssl_node', edited, declared) == [
        'sample_rate_hz: YAML 16000.0 (float), code default 16000 (int)',
        'window_s: YAML 0.4 (float), code default 0.5 (float)',
        'hop_seconds: in the YAML, not declared by the node',
        'tracking: declared (default False), missing from the YAML']
    neck = declared_defaults(node_class('mock_neck_node'), monkeypatch)
    edited = dict(yaml_parameters('mock_neck_node'), latency_s=0.05)
    assert differences('mock_neck_node', edited, neck) == [
        'latency_s: YAML 0.05, code 0.0; listed apart as (0.02, 0.0)']


@pytest.mark.ros
@pytest.mark.parametrize('name', ['head_controller_node', 'mock_neck_node'])
def test_the_recording_is_what_a_real_node_declares(name, ros_harness, monkeypatch):
    """The recorded defaults equal the parameters of the node built in a real Context."""
    with monkeypatch.context() as patch:
        declared = declared_defaults(node_class(name), patch)
    node = ros_harness.add(node_class(name)(context=ros_harness.context))
    actual = {key: node.get_parameter(key).value for key in declared}
    assert [key for key in declared if not _same(declared[key], actual[key])] == []
