"""
Ear-selected, domain-constrained speech recognition (the paper's DOCKS, Sec. III-C).

Pure core, no rclpy: ``UtteranceDetector`` cuts the binaural stream into utterances under
steady ego noise, ``select_channel`` picks the ear, a ``RecognizerEngine`` (pocketsphinx)
gives an N-best list and ``DocksMatcher`` maps it to the closest domain sentence in phoneme
space or rejects it as out of domain. ``SpeechPipeline`` chains them; by default it adds the
sentence of the grammar-constrained decode as one more DOCKS hypothesis (``pipeline``).
"""

from binaural_ssl.speech.channels import POLICIES, select_channel
from binaural_ssl.speech.detector import (detect_utterances, DetectorConfig, Utterance,
                                          UtteranceDetector)
from binaural_ssl.speech.docks import (DEFAULT_REJECT_THRESHOLD, DocksConfig, DocksMatcher,
                                       Match)
from binaural_ssl.speech.engine import (ENGINES, Hypothesis, make_engine, PocketSphinxConfig,
                                        PocketSphinxEngine, RecognizerEngine)
from binaural_ssl.speech.pipeline import (Decision, GRAMMAR_MIN_GAP, GRAMMAR_REJECT_THRESHOLD,
                                          RecognitionResult, recognize_audio, recognize_file,
                                          SpeechPipeline)

__all__ = [
    'DEFAULT_REJECT_THRESHOLD', 'Decision', 'DetectorConfig', 'DocksConfig', 'DocksMatcher',
    'ENGINES', 'GRAMMAR_MIN_GAP', 'GRAMMAR_REJECT_THRESHOLD', 'Hypothesis', 'Match', 'POLICIES',
    'PocketSphinxConfig', 'PocketSphinxEngine', 'RecognitionResult', 'RecognizerEngine',
    'SpeechPipeline', 'Utterance', 'UtteranceDetector', 'detect_utterances', 'make_engine',
    'recognize_audio', 'recognize_file', 'select_channel',
]
