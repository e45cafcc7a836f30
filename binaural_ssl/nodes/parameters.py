"""
ROS parameter descriptors built from the core's range tables (``binaural_ssl.ranges``).

A node declares a parameter that mirrors a configuration field with that field's ``Range``,
so its allowed interval, its integer-ness and its description come from the one table the
core validates against.
"""

from binaural_ssl.ranges import Range
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


def descriptor(bounds: Range | None = None, description: str | None = None, *,
               read_only: bool = False,
               choices: tuple[str, ...] | None = None) -> ParameterDescriptor:
    """
    Return the descriptor of one parameter.

    ``bounds`` gives the range (and, without ``description``, the text: its meaning and
    unit); ``choices`` lists the values of a string parameter. A range that admits NaN is
    not declared to ROS (its range check refuses NaN); the core checks it.
    """
    text = description if description is not None else bounds.describe() if bounds else ''
    out = ParameterDescriptor(description=text, read_only=read_only)
    if choices:
        out.additional_constraints = f'one of {", ".join(choices)}'
    if bounds is not None and bounds.integer:
        out.integer_range = [IntegerRange(from_value=bounds.low, to_value=bounds.high, step=1)]
    elif bounds is not None and not bounds.allow_nan:
        out.floating_point_range = [FloatingPointRange(
            from_value=float(bounds.low), to_value=float(bounds.high), step=0.0)]
    return out
