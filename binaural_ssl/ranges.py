"""
The bounds of numeric settings: one table per configuration, for validation and ROS parameters.

A configuration lists its bounds as ``RANGES`` (field name -> ``Range``). ``check_ranges``
validates the configuration against it, and ``binaural_ssl.nodes.parameters.descriptor`` builds
a node's ``ParameterDescriptor`` from the same entry: a value refused at start-up, by the core
and at run time gets one message, and each bound is written once.
"""

from dataclasses import dataclass
import math

from binaural_ssl.errors import ParameterError


@dataclass(frozen=True)
class Range:
    """
    The closed interval ``[low, high]`` of one setting, its unit and what it means.

    Two ``int`` bounds make the setting an integer (``integer``); ``allow_nan`` lets NaN
    stand for "none" (a ROS parameter has no null).
    """

    low: float
    high: float
    unit: str = ''
    meaning: str = ''
    allow_nan: bool = False

    @property
    def integer(self) -> bool:
        """Return True when the setting takes whole numbers only."""
        return isinstance(self.low, int) and isinstance(self.high, int)

    def check(self, name: str, value, *, low: float | None = None,
              high: float | None = None):
        """
        Return ``value``, or raise ``ParameterError`` naming the setting and its bounds.

        ``low`` and ``high`` narrow the bounds for one check (a bound that depends on another
        setting, e.g. a hop no longer than its window).
        """
        low = self.low if low is None else max(self.low, low)
        high = self.high if high is None else min(self.high, high)
        suffix = f' {self.unit}' if self.unit else ''
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{name} must be a number, got {value!r}')
        if self.integer and not isinstance(value, int):
            raise ParameterError(f'{name} must be an integer, got {value!r}')
        if self.allow_nan and math.isnan(value):
            return value
        if not (math.isfinite(value) and low <= value <= high):
            raise ParameterError(
                f'{name} must be between {low:g} and {high:g}{suffix}, got {value:g}')
        return value

    def describe(self) -> str:
        """Return the meaning with its unit, for a parameter's description."""
        return f'{self.meaning} ({self.unit})' if self.unit else self.meaning


def check_ranges(config, ranges: dict[str, Range]) -> None:
    """Check every field of ``config`` that ``ranges`` names; raise the first violation."""
    for name, bounds in ranges.items():
        bounds.check(name, getattr(config, name))
