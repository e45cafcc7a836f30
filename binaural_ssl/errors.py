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


def missing_package(exc: ModuleNotFoundError, *, lab: bool) -> AuditionError:
    """
    Return the one-line error for a third-party package that is not installed.

    ``lab``: the package comes with the lab extra (the message says how to get it). A missing
    module of binaural_ssl itself is a bug, not a user's error: ``exc`` is raised again.
    """
    if exc.name is None or exc.name.split('.')[0] == 'binaural_ssl':
        raise exc
    extra = " (the lab's: pip install 'binaural_ssl[lab]')" if lab else ''
    return AuditionError(f'the Python package {exc.name!r} is not installed{extra}: {exc}')
