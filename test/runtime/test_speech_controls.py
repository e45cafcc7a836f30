"""The ASR bridge's run-time controls without ROS: domain swaps and muting (speech.controls)."""

from binaural_ssl.errors import DataFormatError
from binaural_ssl.speech import SpeechConfig, SpeechPipeline
from binaural_ssl.speech.controls import DomainControl, MuteGate
from binaural_ssl.speech.worker import DomainSwap
import pytest
from speech_test_utils import DOMAIN, FixedEngine, speech_like, stereo


class Recognizer:
    """Takes swaps as a recognizer does (``refuse``: why it will not)."""

    def __init__(self, refuse=None):
        self.swaps, self.refuse = [], refuse

    def swap_domain(self, swap):
        """Keep the swap; return None or why it is refused."""
        if self.refuse is None:
            self.swaps.append(swap)
        return self.refuse


def test_a_domain_file_is_checked_then_sent_and_in_use_once_answered(tmp_path):
    """Sent with serial 1: pending until the recognizer answers, then in use and counted."""
    path = tmp_path / 'd.txt'
    path.write_text('turn left\nturn right\n', encoding='utf-8')
    control, recognizer = DomainControl(DOMAIN, ''), Recognizer()
    sent, line = control.request(str(path), recognizer)
    assert sent and line.startswith('2 domain sentences from ')
    assert recognizer.swaps == [DomainSwap(1, ['turn left', 'turn right'])]
    assert control.status['domain_pending'] and control.status['domain_sentences'] == 6
    assert control.applied(1, None) == (True, f'recognizing 2 domain sentences from {path}')
    assert control.status == {'domain_path': str(path), 'domain_sentences': 2,
                              'domain_pending': False, 'domain_swaps': 1, 'domain_refused': 0,
                              'domain_error': None}


def test_a_bad_file_or_a_refusing_recognizer_leaves_the_old_domain(tmp_path):
    """Refused in one line by the file check, by the recognizer now, or by its answer."""
    control = DomainControl(DOMAIN, 'first.txt')
    sent, line = control.request(str(tmp_path / 'missing.txt'), Recognizer())
    assert not sent and line.endswith('missing.txt: no such domain file')
    (tmp_path / 'd.txt').write_text('turn left\n', encoding='utf-8')
    sent, line = control.request(str(tmp_path / 'd.txt'), Recognizer(refuse='it is failed'))
    assert (sent, line) == (False, 'domain refused, the old one stays: it is failed')
    assert control.request(str(tmp_path / 'd.txt'), Recognizer())[0]
    applied, line = control.applied(1, 'too many sentences')
    assert not applied and 'the old one stays: too many sentences' in line
    assert control.status['domain_path'] == 'first.txt' and control.status['domain_refused'] == 3
    assert control.status['domain_error'] == 'too many sentences'


def test_an_answer_for_a_later_swap_settles_the_earlier_ones():
    """A recognizer rebuilt after a restart answers with its recipe's serial only."""
    control, recognizer = DomainControl(DOMAIN, ''), Recognizer()
    for _ in range(2):
        assert control.request('', recognizer)[0]
    assert control.applied(2, None)[0]
    assert not control.status['domain_pending'] and control.status['domain_swaps'] == 1
    assert control.applied(1, None) == (True, '')       # settled already: nothing to say


def test_mute_admits_only_utterances_wholly_in_unmuted_time():
    """Times on the detector's clock: before the mute, across it, while muted, after unmute."""
    gate = MuteGate()
    gate.heard(2.0)
    assert gate.set_muted(True).startswith('muted') and gate.set_muted(True) == 'already muted'
    gate.heard(1.0)
    gate.heard(1.0)
    assert gate.admits(0.5, 1.9)                 # heard before the mute, closed after it
    assert not gate.admits(1.5, 2.5)             # across the mute
    assert not gate.admits(2.5, 3.5)             # while muted
    assert gate.set_muted(False).startswith('unmuted')
    gate.heard(1.0)
    assert not gate.admits(3.5, 4.5)             # started before the unmute
    assert gate.admits(4.0, 5.0)
    assert gate.status == {'muted': False, 'muted_chunks': 2, 'muted_s': 2.0,
                           'muted_utterances': 3}


def test_a_new_detector_restarts_the_clock_muted_or_not():
    """After ``new_stream`` every utterance counts from 0: refused while muted, else taken."""
    gate = MuteGate()
    gate.heard(10.0)
    gate.set_muted(True)
    gate.new_stream()
    assert not gate.admits(0.0, 1.0)
    gate.set_muted(False)
    gate.new_stream()
    assert gate.admits(0.0, 1.0)


def test_with_domain_shares_the_engine_and_leaves_the_old_pipeline_as_it_was(rng):
    """The new domain decides; the old pipeline keeps its own; a bad domain raises."""
    config = SpeechConfig(grammar_hypothesis=False, min_gap=None, min_margin=None,
                          rescore_min_margin=None, span_min_margin=None, denoise=None)
    pipeline = SpeechPipeline(DOMAIN, config, engine=FixedEngine(['turn left']))
    swapped = pipeline.with_domain(['turn right', 'go to the kitchen'])
    assert swapped.engine is pipeline.engine
    assert swapped.domain == ['turn right', 'go to the kitchen']
    assert swapped.verifier._phones is pipeline.verifier._phones
    audio = stereo(speech_like(1.0, rng), 1.0, 0.8)
    assert pipeline.recognize(audio).sentence == 'turn left'
    assert swapped.recognize(audio).candidate == 'turn right'
    assert pipeline.domain == DOMAIN
    with pytest.raises(DataFormatError, match='no sentences'):
        pipeline.with_domain([])
