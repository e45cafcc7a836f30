"""
The lab: everything a robot does not need to hear, turn and recognize.

The binaural scene simulator (``sim``: KEMAR and other heads, rooms, fan noise, TTS voices),
training on simulated scenes and the CLI's lab commands (``cli``: simulate, synthesize, train,
experiment, benchmark, demo, bag record), the baselines (GCC-PHAT, SRP-PHAT, NormMUSIC), the
benchmarks, the paper's experiments, the closed-loop demo and its virtual room node. The lab
imports the runtime; the runtime never imports the lab (``test/architecture/test_two_floors.py``).
Its packages come with the ``lab`` extra: ``pip install '.[lab]'``.
"""

from importlib.util import find_spec


def require(*packages: str) -> None:
    """Raise ``ModuleNotFoundError`` for the first of ``packages`` that is not installed."""
    for name in packages:
        if find_spec(name) is None:
            raise ModuleNotFoundError(f'No module named {name!r}', name=name)
