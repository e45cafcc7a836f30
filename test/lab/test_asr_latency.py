"""The speech-latency benchmark's arithmetic: end of speech, the split, the load counts."""

from binaural_ssl.lab.benchmarks import asr_latency
import numpy as np
import pytest


def test_speech_end_is_the_last_frame_within_40_db_of_the_peak():
    """Trailing near-silence (TTS padding) is not speech; a soft tail above -40 dB is."""
    rate = 16000
    speech = np.sin(np.arange(rate) * 0.1).astype(np.float32)          # 1 s, peak 1
    tail = np.full(rate // 2, 0.02, np.float32)                        # -34 dB: speech
    padding = np.full(rate // 2, 1e-4, np.float32)                     # -80 dB: not
    mono = np.concatenate([speech, tail, padding])
    assert asr_latency.speech_end_s(mono, rate) == pytest.approx(1.5, abs=0.011)


def test_split_latency_adds_up_from_the_true_end_to_the_result():
    """Detection + queue + recognition alone span the true end to the receipt."""
    result = {'detected_at': 10.6, 'recognition_started_at': 10.7,
              'recognition_finished_at': 11.2, 'stages_s': {'encode': 0.2, 'beam': 0.25}}
    row = asr_latency.split_latency(8.0, 2.0, 11.25, result)
    assert row['end_to_result'] == pytest.approx(1.25)
    assert row['detection'] == pytest.approx(0.6)
    assert row['queue'] == pytest.approx(0.1)
    assert row['recognition'] == pytest.approx(0.65)
    assert row['publish'] == pytest.approx(0.05)
    assert row['encode'] == 0.2 and row['beam'] == 0.25
    assert row['detection'] + row['recognition'] == pytest.approx(row['end_to_result'])
    p50, p95, top, n = asr_latency.percentiles([1.0, 2.0, None, float('nan'), 3.0])
    assert (p50, top, n) == (2.0, 3.0, 3) and 2.0 < p95 <= 3.0


def test_load_counts_find_records_missing_for_detected_utterances():
    """Every detected utterance needs a record; drops are counted by reason."""
    results = [{'status': 'accepted'}, {'status': 'rejected'},
               {'status': 'dropped', 'reason': 'dropped: queue full (4 waiting)'}]
    figures = asr_latency.load_counts(5, results, {'utterances': 4})
    assert figures['accepted'] == 1 and figures['rejected'] == 1 and figures['dropped'] == 1
    assert figures['drop_reasons'] == {'queue full (4 waiting)': 1}
    assert figures['missing'] == 1 and figures['played'] == 5


def test_bad_rates_are_one_line(capsys):
    """A replay rate out of range is a one-line error, before any node starts."""
    assert asr_latency.main(['--rates', '50', '--parts', 'load']) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['benchmark asr-latency: error: --rates must be between 1 and 16, got 50']


def test_the_playlist_holds_prefix_pairs_hesitations_and_out_of_domain_speech():
    """Every short sentence of a pair is in the domain and begins a longer one added to it."""
    texts, longer = asr_latency.playlist(quick=False)
    assert len(texts) == len(set(texts)) == 30
    shorts = [short for short, _ in asr_latency.PREFIX_PAIRS]
    assert all(any(t.startswith(s + ' ') for t in longer) for s in shorts)
    assert sum(1 for t in texts if asr_latency.HESITATE in t) == 5 + 4 + 4
    quick, _ = asr_latency.playlist(quick=True)
    assert set(quick) <= set(texts)


def test_outcomes_count_wrong_early_ends_and_false_accepts():
    """An early end is wrong when its sentence is wrong or the speech was out of the domain."""
    rows = [{'in_domain': True, 'correct': True, 'early': True, 'status': 'accepted'},
            {'in_domain': True, 'correct': False, 'early': True, 'status': 'accepted'},
            {'in_domain': True, 'correct': True, 'early': False, 'status': 'accepted'},
            {'in_domain': False, 'correct': False, 'early': True, 'status': 'accepted'},
            {'in_domain': False, 'status': 'rejected'}]
    figures = asr_latency.outcome_figures(rows)
    assert figures['right'] == 2 and figures['in_domain'] == 3
    assert figures['false_accepts'] == 1 and figures['out_of_domain'] == 2
    assert figures['early'] == 3 and figures['wrong_early'] == 2
    share, low, high = figures['wrong_early_share']
    assert share == 0.4 and low < 0.4 < high


class ExactPipeline:
    """Recognize every utterance at once as 'turn left', read exactly, with a clear margin."""

    def recognize(self, audio, **kwargs):
        """Return the result (an object with ``to_dict``, as the pipeline's)."""
        result = {'start_s': kwargs['start_s'], 'end_s': kwargs['end_s'],
                  'sentence': 'turn left', 'candidate': 'turn left', 'status': 'accepted',
                  'hypotheses': ['turn left'], 'normalized_distance': 0.0, 'nbest_margin': 1.0}
        return type('Result', (), {'to_dict': lambda self: result})()


def test_the_replay_ends_a_safe_sentence_at_the_short_pause():
    """One recognizer on the audio clock: the early end answers about 0.35 s sooner."""
    from binaural_ssl.speech.endpoint import EarlyCommitRule, Endpointer
    from binaural_ssl.speech.worker import default_detector_factory
    from speech_test_utils import speech_like, stereo

    rng = np.random.default_rng(1)
    mono = np.concatenate([np.zeros(16000), 0.05 * speech_like(1.0, rng, syllable_hz=10.0),
                           np.zeros(32000)]).astype(np.float32)
    audio = stereo(mono, 1.0, 0.8) + 0.001 * rng.standard_normal((mono.size, 2))
    rule = EarlyCommitRule.for_domain(['turn left', 'turn right'])
    endpoints = [Endpointer(default_detector_factory, sample_rate_hz=16000, rule=rule,
                            **kwargs) for kwargs in ({}, {'early_pause_s': 0.15})]
    (late, _), (early, _) = asr_latency.replay_stream(audio.astype(np.float32), endpoints,
                                                      ExactPipeline())
    assert [(where, r['early']) for _, where, r in late] == [('result', False)]
    assert [(where, r['early']) for _, where, r in early] == [('early', True)]
    assert late[0][0] - early[0][0] == pytest.approx(0.35, abs=0.07)
    segment = type('Segment', (), {'start_s': 1.0, 'end_s': 2.0, 'text': 'turn left',
                                   'voice': 'v'})()
    [row] = asr_latency.replay_rows(early, [segment], {('turn left', 'v'): 1.0}, {'turn left'},
                                    rule)
    assert row['correct'] and row['early'] and row['would_end_early']
    assert 0.1 < row['end_to_result'] < 0.4    # the pause, the chunk and the smoothing
