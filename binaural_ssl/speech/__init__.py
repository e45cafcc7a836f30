"""
Ear-selected, domain-constrained speech recognition (the paper's DOCKS, Sec. III-C).

Pure core, no rclpy: ``UtteranceDetector`` cuts the binaural stream into utterances under
steady ego noise, ``select_channel`` picks the ear, a ``RecognizerEngine`` (``engines``:
Whisper or pocketsphinx) gives an N-best list and ``DocksMatcher`` maps it to the closest
domain sentence in phoneme space or rejects it as out of domain. ``SpeechPipeline`` chains
them (``pipeline``): by default Whisper's N-best and the free phone loop's phones are matched
(pure DOCKS with a second witness), DOCKS's shortlist is rescored by Whisper when no sentence
matches exactly, and the sentence is rejected by its phoneme distance or its N-best margin;
with pocketsphinx the sentence of the grammar-constrained decode joins the
N-best as one more DOCKS hypothesis. Each engine's calibrated defaults: ``calibration``.

The names below are imported on first use (PEP 562): ``from binaural_ssl.speech.engines import
DEFAULT_ENGINE`` (the demo's and the nodes' command lines) then does not pay for scipy.signal
and the rest of the pipeline, about a second of start-up.
"""

import importlib

POLICIES = ('louder', 'left', 'right', 'mix', 'ssl', 'beam', 'bands')
"""The ear policies of ``select_channel`` (here, not in ``channels``: the ASR bridge checks its
``channel`` parameter before it loads scipy)."""

_MODULE_OF = {
    'select_channel': 'channels',
    'detect_utterances': 'detector', 'DetectorConfig': 'detector', 'Utterance': 'detector',
    'UtteranceDetector': 'detector',
    'CALIBRATED': 'calibration', 'CALIBRATION': 'calibration', 'Thresholds': 'calibration',
    'EngineCalibration': 'calibration',
    'DocksConfig': 'docks', 'DocksMatcher': 'docks',
    'Match': 'docks',
    'ENGINES': 'engines', 'Hypothesis': 'engines', 'make_engine': 'engines',
    'PocketSphinxConfig': 'engines.pocketsphinx', 'PocketSphinxEngine': 'engines.pocketsphinx',
    'RecognizerEngine': 'engines',
    'Decision': 'pipeline', 'SpeechConfig': 'pipeline',
    'RecognitionResult': 'pipeline', 'iter_recognize_file': 'pipeline',
    'SpeechPipeline': 'pipeline',
}

__all__ = sorted({'POLICIES', *_MODULE_OF})


def __getattr__(name: str):
    """Import the submodule that defines ``name`` and return it (PEP 562)."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'{__name__}.{module}'), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """List the package's names, the lazily imported ones included."""
    return sorted(set(globals()) | set(__all__))
