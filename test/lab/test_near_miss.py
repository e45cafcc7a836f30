"""Hard negatives made from a domain (``binaural_ssl.lab.benchmarks.near_miss``)."""

from binaural_ssl.domain import load_domain
from binaural_ssl.lab.benchmarks import asr_fan, near_miss
import numpy as np
import pytest

DOMAIN = load_domain()


def _one_word_apart(a: list[str], b: list[str]) -> bool:
    if len(a) == len(b):
        return sum(x != y for x, y in zip(a, b)) == 1
    short, long_ = sorted((a, b), key=len)
    return len(long_) == len(short) + 1 and any(long_[:i] + long_[i + 1:] == short
                                                for i in range(len(long_)))


def test_near_misses_change_one_content_word_and_are_never_domain_sentences():
    """Four classes, as many of each as asked; one word apart from their source."""
    misses = near_miss.near_misses(DOMAIN[:40], DOMAIN, per_class=5,
                                   rng=np.random.default_rng(3))
    assert sorted({kind for _, kind, _ in misses}) == sorted(near_miss.CLASSES)
    assert all(sum(k == kind for _, k, _ in misses) == 5 for kind in near_miss.CLASSES)
    vocab = set(near_miss.vocabulary(DOMAIN))
    for text, kind, source in misses:
        assert text not in DOMAIN and _one_word_apart(text.split(), source.split())
        changed = set(text.split()) - set(source.split())
        if kind == 'sub_in':
            assert changed <= vocab
        elif kind in ('sub_out', 'insert'):
            assert changed and not changed & vocab
        else:
            assert not changed
    with pytest.raises(ValueError, match='one of sub_in'):
        near_miss.near_miss('turn left', 'swap', domain=set(DOMAIN), vocab=sorted(vocab),
                            rng=np.random.default_rng(0))


def test_a_sentence_of_function_words_only_has_no_near_miss():
    """Nothing to change: None."""
    assert near_miss.near_miss('up the', 'delete', domain=set(), vocab=['cup'],
                               rng=np.random.default_rng(0)) is None


def test_babble_and_music_are_bounded_signals():
    """Peak 0.3, the longest talker's length; music of the asked duration."""
    rng = np.random.default_rng(1)
    talkers = [rng.standard_normal(n).astype(np.float32) for n in (8000, 12000, 10000)]
    mix = near_miss.babble(talkers, rng=rng)
    assert mix.shape == (12000,) and np.abs(mix).max() == pytest.approx(0.3)
    tune = near_miss.music(1.5, sample_rate_hz=16000, rng=rng)
    assert tune.shape == (24000,) and np.abs(tune).max() == pytest.approx(0.3)


def _row(text, kind, *, sentence, span, exact=False):
    result = {'sentence': sentence, 'candidate': sentence, 'docks_candidate': sentence,
              'normalized_distance': 0.0 if exact else 0.2, 'rescored': None,
              'span': None if span is None else {'margin': span}}
    return {'text': text, 'kind': kind, 'in_domain': kind == 'domain', 'result': result,
            'snr_db': 10.0}


def test_the_span_system_confirms_what_the_span_does_not_carry():
    """Exact matches pass; inexact ones need the span; an unweighed one is a confirm."""
    system = asr_fan.span_system(None, -3.0)
    assert asr_fan.status_outcome(_row('a', 'domain', sentence='a', span=None, exact=True),
                                  system) == 'right'
    assert asr_fan.status_outcome(_row('a', 'domain', sentence='a', span=-2.0), system) == 'right'
    assert asr_fan.status_outcome(_row('x', 'sub_in', sentence='a', span=-5.0),
                                  system) == 'confirm'
    assert asr_fan.status_outcome(_row('a', 'domain', sentence='a', span=None),
                                  system) == 'confirm'
    assert asr_fan.status_outcome(_row('a', 'domain', sentence=None, span=None),
                                  system) == 'rejected'


def test_the_calibrated_span_threshold_keeps_the_near_misses_out():
    """The threshold with most right at near-miss FAR <= 1 %: just above the near misses."""
    rows = [_row(f's{k}', 'domain', sentence=f's{k}', span=-2.0 + 0.1 * k) for k in range(10)]
    rows += [_row(f'n{k}', 'sub_out', sentence='s0', span=-9.0 + 0.5 * k) for k in range(10)]
    threshold = asr_fan.calibrate_span(rows, None, max_far=1.0)
    assert -4.5 < threshold <= -2.0
    outs = [asr_fan.status_outcome(r, asr_fan.span_system(None, threshold)) for r in rows]
    assert outs.count('right') == 10 and outs.count('confirm') == 10
    x, y = asr_fan.span_points(rows, None)
    intercept, slope = asr_fan.fit_logistic(x, y)
    assert slope > 0 and 1 / (1 + np.exp(-(intercept + slope * -1.0))) > 0.9


def test_near_misses_do_not_depend_on_the_order_of_a_set():
    """The same seed gives the same near misses in every process (no set iteration order)."""
    import subprocess
    import sys

    code = ('import numpy as np; from binaural_ssl.domain import load_domain; '
            'from binaural_ssl.lab.benchmarks.near_miss import near_misses; d = load_domain(); '
            'print(near_misses(d[:60], d, per_class=3, rng=np.random.default_rng(7)))')
    outputs = {subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                              check=True, env={**__import__('os').environ,
                                               'PYTHONHASHSEED': seed}).stdout
               for seed in ('1', '2', '3')}
    assert len(outputs) == 1
