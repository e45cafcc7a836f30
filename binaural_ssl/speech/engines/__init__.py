"""
Recognizer engines, chosen by name: the domain-independent part of DOCKS (paper Sec. III-C).

An engine turns 16 kHz mono audio into an N-best list of hypotheses with scores. Engines share
``RecognizerEngine`` (``base``: it validates the audio and calls ``_decode``). Only real
engines live here: ``pocketsphinx`` (CMU PocketSphinx 5, ``engines.pocketsphinx``) and
``whisper`` (OpenAI Whisper tiny.en through CTranslate2, ``engines.whisper``). This module is
the registry: each engine's module is imported when it is first asked for, so choosing one does
not load the other.
"""

from collections.abc import Callable

from binaural_ssl.errors import ParameterError
from binaural_ssl.speech.engines.base import (engine_pcm, ENGINE_SAMPLE_RATE_HZ, Hypothesis,
                                              PathScore, RecognizerEngine, to_pcm16)

# The package's domain-independent recognizer: Whisper tiny.en. With it DOCKS picks the right
# sentence as often as pocketsphinx with the grammar hypothesis does, and out-of-domain speech
# keeps its own words, far from every domain sentence (docs/results.md, 'Table I').
DEFAULT_ENGINE = 'whisper'


def _pocketsphinx() -> type[RecognizerEngine]:
    from binaural_ssl.speech.engines.pocketsphinx import PocketSphinxEngine

    return PocketSphinxEngine


def _whisper() -> type[RecognizerEngine]:
    from binaural_ssl.speech.engines.whisper import WhisperEngine

    return WhisperEngine


# Engine name -> the function that imports and returns its class. Every class takes
# ``config=`` and ``domain=`` and has ``general(nbest=)``, the engine as DOCKS's
# domain-independent recognizer.
ENGINES: dict[str, Callable[[], type[RecognizerEngine]]] = {
    'pocketsphinx': _pocketsphinx, 'whisper': _whisper}


def engine_class(name: str) -> type[RecognizerEngine]:
    """Return the class of engine ``name``, or raise ``ParameterError`` naming the known ones."""
    if name not in ENGINES:
        raise ParameterError(f'unknown recognizer engine {name!r}; known: {sorted(ENGINES)}')
    return ENGINES[name]()


def make_engine(name: str = 'pocketsphinx', **kwargs) -> RecognizerEngine:
    """Return an engine by name (``ENGINES``), built with ``kwargs`` (``config=``, ``domain=``)."""
    return engine_class(name)(**kwargs)


def check_whisper_model(name: str, whisper_model_path: str) -> None:
    """
    Check a Whisper model folder of one's own (the bridge's ``whisper_model_path``; '' = none).

    It needs engine whisper and a folder holding the model's files (``ParameterError`` or
    ``ModelError``, one line), checked before anything loads.
    """
    if not whisper_model_path:
        return
    if name != 'whisper':
        raise ParameterError(f'whisper_model_path needs engine whisper, got {name!r}')
    from binaural_ssl.model_files import whisper_model_folder

    whisper_model_folder(whisper_model_path)


def general_engine(name: str = DEFAULT_ENGINE, *, nbest: int = 10,
                   whisper_model_path: str = '') -> RecognizerEngine:
    """
    Return engine ``name`` as DOCKS's domain-independent recognizer, with an ``nbest`` list.

    pocketsphinx with its general en-US language model, or Whisper tiny.en (at most 64
    hypotheses: its beam, at least 10 wide), or another CTranslate2 Whisper model folder
    (``whisper_model_path``, ``check_whisper_model``). An unknown name is ``engine_class``'s
    error.
    """
    if not whisper_model_path:
        return engine_class(name).general(nbest=nbest)
    check_whisper_model(name, whisper_model_path)
    return engine_class(name).general(nbest=nbest, model_path=whisper_model_path)


__all__ = ['DEFAULT_ENGINE', 'ENGINE_SAMPLE_RATE_HZ', 'ENGINES', 'Hypothesis', 'PathScore',
           'RecognizerEngine', 'check_whisper_model', 'engine_class', 'engine_pcm',
           'general_engine', 'make_engine',
           'to_pcm16']
