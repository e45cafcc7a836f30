"""Early end of utterance: the detector's pause snapshots, the commit rule, the settling."""

from binaural_ssl.errors import ParameterError
from binaural_ssl.speech.detector import DetectorConfig, UtteranceDetector
from binaural_ssl.speech.endpoint import (EARLY, EarlyCommitRule, Endpointer, HELD,
                                          open_sentences, PARTIAL, RESULT)
from binaural_ssl.speech.worker import default_detector_factory, dropped_result
import numpy as np
import pytest
from speech_test_utils import DOMAIN, speech_like, stereo

SR = 16000


def talk(rng, *parts):
    """Return noise with speech: ``parts`` alternate seconds of noise and of speech."""
    pieces = [speech_like(s, rng, syllable_hz=10.0) * (0.05 if k % 2 else 0.0)
              for k, s in enumerate(parts)]
    mono = np.concatenate(pieces)
    return (stereo(mono, 1.0, 0.8) + 0.001 * rng.standard_normal((mono.size, 2))
            ).astype(np.float32)


def run(detector, audio, *, commit_at_pause=False):
    """Push ``audio`` in 64 ms chunks; commit at each pause snapshot if asked; return all."""
    out = []
    for k in range(0, audio.shape[0], 1024):
        for u in detector.push(audio[k:k + 1024]):
            out.append(u)
            if commit_at_pause and u.kind == 'pause':
                out.append(detector.commit(u))
    return out + detector.flush()


def test_a_pause_snapshot_ends_the_utterance_only_when_committed(rng):
    """Snapshots 0.15 s into each pause; a commit splits the utterance, none keeps it whole."""
    audio = talk(rng, 1.0, 1.0, 0.4, 0.6, 1.0)
    config = DetectorConfig(early_pause_s=0.15)
    kept = run(UtteranceDetector(sample_rate_hz=SR, config=config), audio)
    assert [u.kind for u in kept] == ['pause', 'pause', 'final']
    assert kept[0].end_s < 2.35 < 3.0 < kept[1].end_s < kept[2].end_s
    assert kept[0].start_s == kept[1].start_s == kept[2].start_s
    split = run(UtteranceDetector(sample_rate_hz=SR, config=config), audio, commit_at_pause=True)
    assert [getattr(u, 'kind', u) for u in split] == ['pause', True, 'pause', True]
    assert split[2].start_s > 2.0                                 # the rest, on its own
    plain = run(UtteranceDetector(sample_rate_hz=SR), audio)
    assert [u.kind for u in plain] == ['final'] and plain[0].end_s == kept[2].end_s


def test_a_commit_after_speech_resumed_is_refused(rng):
    """Speech after the snapshot, or an utterance already ended: the commit does nothing."""
    audio = talk(rng, 1.0, 1.0, 0.4, 0.6, 1.0)
    detector = UtteranceDetector(sample_rate_hz=SR, early_pause_s=0.15)
    snapshot = next(u for u in detector.push(audio[:int(2.35 * SR)]) if u.kind == 'pause')
    detector.push(audio[int(2.35 * SR):int(2.7 * SR)])             # the second part begins
    assert not detector.commit(snapshot)
    rest = detector.push(audio[int(2.7 * SR):]) + detector.flush()
    assert [u.kind for u in rest] == ['pause', 'final'] and rest[1].start_s == snapshot.start_s
    assert rest[1].speech_end_s == rest[0].speech_end_s > snapshot.speech_end_s
    assert not detector.commit(snapshot) and not detector.commit(rest[0])


def test_running_snapshots_and_config_bounds(rng):
    """partial_every_s snapshots an utterance while it lasts; NaN switches both off."""
    audio = talk(rng, 1.0, 2.0, 1.0)
    detector = UtteranceDetector(sample_rate_hz=SR, partial_every_s=0.5)
    kinds = [u.kind for u in run(detector, audio)]
    assert kinds.count('running') >= 3 and kinds[-1] == 'final'
    assert DetectorConfig(early_pause_s=float('nan')).early_pause_s is None
    with pytest.raises(ParameterError, match='early_pause_s must be between 0.02 and 0.5'):
        DetectorConfig(early_pause_s=0.6)


def accepted(sentence, *, first=None, margin=2.0, distance=0.0, start_s=1.0, kind='pause'):
    """Return an accepted ``/asr/result`` of a snapshot."""
    return {'start_s': start_s, 'end_s': start_s + 1.0, 'sentence': sentence,
            'candidate': sentence,
            'status': 'accepted', 'hypotheses': [first or sentence, 'something else'],
            'normalized_distance': distance, 'nbest_margin': margin, 'kind': kind}


def test_the_rule_keeps_the_long_pause_for_every_open_case():
    """Only the recognizer's exact first reading, complete and clear, may end early."""
    domain = [*DOMAIN, 'pick up the red cup on the table']
    assert open_sentences(domain) == {'pick up the red cup'}
    rule = EarlyCommitRule.for_domain(domain, min_margin=0.5)
    assert rule.why_not(accepted('turn left')) is None
    assert 'longer' in rule.why_not(accepted('pick up the red cup'))
    assert rule.why_not(accepted('pick up the red cup on the table')) is None
    assert 'first' in rule.why_not(accepted('turn left', first='turn lift'))
    assert 'first' in rule.why_not(accepted('turn left', distance=0.1))
    assert 'margin' in rule.why_not(accepted('turn left', margin=0.2))
    assert 'margin' in rule.why_not(accepted('turn left', margin=None))
    assert rule.why_not({**accepted('turn left'), 'sentence': None,
                         'status': 'rejected'}) == 'not accepted'


def test_settle_commits_a_safe_snapshot_once_and_the_rest_are_partial(rng):
    """A safe pause snapshot ends its utterance (EARLY); else partial, or dropped (nothing)."""
    audio = talk(rng, 1.0, 1.0, 0.4, 0.6, 1.0)
    endpoint = Endpointer(default_detector_factory, sample_rate_hz=SR,
                          rule=EarlyCommitRule.for_domain(DOMAIN), early_pause_s=0.15)
    (snapshot,), ready = endpoint.push(audio[:int(2.35 * SR)], anchor_s=100.0)
    assert snapshot.kind == 'pause' and not ready
    start = 100.0 + snapshot.start_s
    [(where, unsafe)] = endpoint.settle(accepted(
        'pick up the red cup', first='pick up the red cap', distance=0.1, start_s=start))
    assert where == PARTIAL and unsafe['final'] is False and unsafe['sentence'] is None
    assert unsafe['candidate'] == 'pick up the red cup' and unsafe['outcome'] == 'accepted'
    assert unsafe['early_end'] == 'not what the recognizer read first'
    assert endpoint.settle(dropped_result(start, start + 1, 'dropped: x', kind='pause')) == []
    [(where, result)] = endpoint.settle(accepted('turn left', start_s=start))
    assert where == PARTIAL and result['early_end'] == 'speech went on'   # no snapshot now
    rest, ready = endpoint.push(audio[int(2.35 * SR):int(3.3 * SR)], anchor_s=100.0)
    assert [u.kind for u in rest] == ['pause'] and rest[0].start_s == snapshot.start_s
    assert rest[0].speech_end_s > 3.0                    # the same utterance, after its end
    [(where, result)] = endpoint.settle(accepted('turn left', start_s=100.0 + rest[0].start_s))
    assert where == EARLY and result['early'] and result['final']
    assert endpoint.push(audio[int(3.3 * SR):], anchor_s=100.0) == ([], [])   # ended early
    [(where, result)] = endpoint.settle({'start_s': 3.0, 'sentence': None, 'kind': 'final'})
    assert where == RESULT and result['final'] and not result['early']


@pytest.mark.parametrize('result_first', [True, False])
def test_a_snapshot_without_speech_after_it_answers_its_utterance_once(rng, result_first):
    """Not safe to end early and no speech since: its recognition is the whole's result."""
    audio = talk(rng, 1.0, 1.0, 1.0)
    endpoint = Endpointer(default_detector_factory, sample_rate_hz=SR,
                          rule=EarlyCommitRule.for_domain(DOMAIN), early_pause_s=0.15)
    (snapshot,), _ = endpoint.push(audio[:int(2.3 * SR)], anchor_s=10.0)
    unsafe = accepted('turn left', margin=0.0, start_s=10.0 + snapshot.start_s)
    if result_first:
        assert endpoint.settle(unsafe)[0][0] == PARTIAL
    (whole,), ready = endpoint.push(audio[int(2.3 * SR):], anchor_s=10.0)
    assert whole.kind == HELD and whole.start_s == snapshot.start_s   # not to recognize
    if not result_first:
        assert not ready
        ready = endpoint.settle(unsafe)
    [(where, result)] = ready
    assert where == RESULT and result['sentence'] == 'turn left' and not result['early']
    assert result['end_s'] == round(10.0 + whole.end_s, 3) > unsafe['end_s'] - 1.0
    busy = Endpointer(default_detector_factory, sample_rate_hz=SR, early_pause_s=0.15)
    assert [u.kind for u in busy.push(audio, anchor_s=0.0, idle=False)[0]] == ['final']


@pytest.mark.parametrize('meanwhile', ['restart', 'next snapshot'])
def test_a_whole_utterance_waiting_for_its_snapshot_is_answered_whatever_comes_first(
        rng, meanwhile):
    """
    The whole (HELD) waits for its snapshot's recognition: a new stream or snapshot keeps it.

    Audio heard while the recognizer loads: the snapshot waits in its queue, the utterance
    ends, then a new stream (a long loss, the node stopping) or the next utterance's snapshot
    came first; the recognition, or its drop, answered nothing (an utterance counted, never
    answered: '2 utterances, 1 accepted, 0 rejected, 0 dropped').
    """
    audio = talk(rng, 1.0, 1.0, 1.0, 1.0, 0.3)
    endpoint = Endpointer(default_detector_factory, sample_rate_hz=SR,
                          rule=EarlyCommitRule.for_domain(DOMAIN), early_pause_s=0.15)
    (snapshot,), _ = endpoint.push(audio[:int(2.3 * SR)], anchor_s=10.0)
    (whole,), _ = endpoint.push(audio[int(2.3 * SR):int(2.95 * SR)], anchor_s=10.0)
    assert whole.kind == HELD
    if meanwhile == 'restart':
        assert endpoint.restart() == []
    else:
        (second,), _ = endpoint.push(audio[int(2.95 * SR):int(4.3 * SR)], anchor_s=10.0)
        assert second.kind == 'pause' and second.start_s > whole.end_s
    start = 10.0 + snapshot.start_s
    [(where, result)] = endpoint.settle(accepted('turn left', margin=0.0, start_s=start))
    assert where == RESULT and result['sentence'] == 'turn left'
    assert result['end_s'] == round(10.0 + whole.end_s, 3)
    assert endpoint.settle(dropped_result(start, start + 1, 'dropped: x', kind='pause')) == []
