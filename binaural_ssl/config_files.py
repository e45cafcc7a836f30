"""
Where the package's configuration files are: node parameter YAMLs, the default domain, scenes.

One lookup for every entry point, in this order: ``$BINAURAL_SSL_CONFIG_DIR``; the source
checkout's ``config/`` (an editable install, the tests); ``share/binaural_ssl/config`` below
the running interpreter's prefix (``pip install .`` puts the files there); the same below each
prefix of ``$AMENT_PREFIX_PATH`` (a colcon install).
"""

import os
from pathlib import Path
import sys

PACKAGE = 'binaural_ssl'
ENV = 'BINAURAL_SSL_CONFIG_DIR'


def config_candidates() -> list[Path]:
    """Return the directories searched for configuration files, first match wins."""
    candidates = [Path(os.environ[ENV])] if os.environ.get(ENV) else []
    candidates += [Path(__file__).resolve().parents[1] / 'config',
                   Path(sys.prefix) / 'share' / PACKAGE / 'config']
    candidates += [Path(prefix) / 'share' / PACKAGE / 'config'
                   for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                   if prefix]
    return candidates


def config_dir() -> Path | None:
    """Return the first existing configuration directory, or None."""
    return next((c for c in config_candidates() if c.is_dir()), None)


def config_file(name: str) -> Path:
    """
    Return the path of configuration file ``name`` (e.g. ``domain_sentences.txt``).

    The first directory of ``config_candidates`` that holds it; when none does, the path it
    would have in the first existing directory (the caller's error then names a real place).
    """
    for candidate in config_candidates():
        if (candidate / name).is_file():
            return candidate / name
    return (config_dir() or config_candidates()[0]) / name
