"""
One small error hierarchy for the whole package (as librosa's util/exceptions.py).

Every error a user can cause is an ``AuditionError``; command-line tools print its message
on one line and exit non-zero, nodes log it, count it and drop the input.
"""


class AuditionError(Exception):
    """Base class of every error binaural_ssl raises on purpose."""


class ParameterError(AuditionError, ValueError):
    """A parameter or configuration value is out of range or of the wrong kind."""


class AudioFormatError(AuditionError, ValueError):
    """Audio has the wrong shape, dtype, sample rate, or holds NaN/inf."""


class ModelError(AuditionError):
    """A model file is missing, corrupt, or made for another configuration."""


class DataFormatError(AuditionError, ValueError):
    """A file given by the user (domain, scene, bag, manifest) cannot be read."""


class DependencyError(AuditionError):
    """An installed Python package is outside the version range binaural_ssl is tested with."""
