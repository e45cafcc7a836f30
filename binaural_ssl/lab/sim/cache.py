"""
Where the simulator keeps what it derives once and reuses (TTS renderings, the KEMAR table).

``.cache/`` of the source tree when that is writable, elsewhere ``~/.cache/binaural_ssl``;
the environment variable ``BINAURAL_SSL_CACHE_DIR`` overrides both. Everything in it can be
deleted: it is made again on first use.
"""

import os
from pathlib import Path


def cache_root() -> Path:
    """Return the simulator's cache folder (see the module docstring); it may not exist yet."""
    override = os.environ.get('BINAURAL_SSL_CACHE_DIR')
    if override:
        return Path(override)
    source_root = Path(__file__).resolve().parents[3]
    if (source_root / 'setup.py').is_file() and os.access(source_root, os.W_OK):
        return source_root / '.cache'
    return Path.home() / '.cache' / 'binaural_ssl'
