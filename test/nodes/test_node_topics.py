"""The nodes' topics are relative: the contract's names in the root namespace, moved by another."""

from binaural_ssl.nodes import topics
from binaural_ssl.nodes.head_controller_node import HeadControllerNode
from binaural_ssl.nodes.mock_neck_node import MockNeckNode
from binaural_ssl.nodes.ssl_node import SslNode
import pytest

pytestmark = pytest.mark.ros


NAMES = [value for name, value in vars(topics).items() if name.isupper() and
         isinstance(value, str)]


def endpoint_topics(node) -> set[str]:
    """Return the resolved topic names of a node's publishers and subscriptions."""
    return {e.topic_name for e in list(node.publishers) + list(node.subscriptions)
            if not e.topic_name.endswith(('/rosout', '/parameter_events'))}


def test_every_name_is_relative():
    assert NAMES and all(not name.startswith('/') for name in NAMES)


@pytest.mark.parametrize('node_class', [MockNeckNode, HeadControllerNode, SslNode])
@pytest.mark.parametrize('namespace', ['', '/left_head'])
def test_a_namespace_moves_every_topic(ros, node_class, namespace):
    node = node_class(context=ros.context, namespace=namespace)
    try:
        resolved = endpoint_topics(node)
        # Private names (the ready state, ~/ready) move with the node's full name.
        expected = {f'{namespace}/{name}'.replace('/~', f'/{node.get_name()}') for name in NAMES}
        assert resolved and resolved <= expected
    finally:
        node.destroy_node()
