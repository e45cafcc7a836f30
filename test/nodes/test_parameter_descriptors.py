"""A node parameter's descriptor carries its core range: interval, integer-ness, text."""

from binaural_ssl.localization.localizer import RANGES as LOCALIZER_RANGES
from binaural_ssl.nodes.parameters import descriptor
from binaural_ssl.speech.docks import RANGES as DOCKS_RANGES


def test_descriptors_carry_the_core_bounds():
    """A parameter mirroring a field gets the field's interval, integer-ness and text."""
    window = descriptor(LOCALIZER_RANGES['window_s'])
    (interval,) = window.floating_point_range
    assert (interval.from_value, interval.to_value) == (0.05, 2.0)
    assert window.description == 'analysis window (s)' and not window.integer_range
    nbest = descriptor(DOCKS_RANGES['nbest'], read_only=True)
    assert nbest.read_only and nbest.integer_range[0].to_value == 100
    choice = descriptor(description='ear', choices=('left', 'right'))
    assert choice.additional_constraints == 'one of left, right'
