"""``benchmark far-hour``: the continuous non-domain stream and its false accepts per hour."""

import json

from binaural_ssl.lab.benchmarks import far_per_hour
from binaural_ssl.lab.stats import poisson_interval
import numpy as np
import pytest


def test_a_result_goes_to_the_segment_it_overlaps_most():
    """Most overlap wins; a result in no segment has none."""
    segments = [far_per_hour.Segment('speech', 0.0, 2.0), far_per_hour.Segment('music', 2.0, 5.0)]
    assert far_per_hour.attribute(1.5, 3.0, segments).kind == 'music'
    assert far_per_hour.attribute(0.5, 2.2, segments).kind == 'speech'
    assert far_per_hour.attribute(6.0, 7.0, segments) is None


def test_the_poisson_interval_is_exact():
    """Garwood's interval: 0 events -> [0, 3.69]; 10 events -> [4.80, 18.39]."""
    assert poisson_interval(0) == (0.0, pytest.approx(3.689, abs=1e-3))
    assert poisson_interval(10) == (pytest.approx(4.795, abs=1e-3), pytest.approx(18.39, abs=1e-2))


def test_the_stream_is_continuous_and_holds_each_class():
    """Segments tile the stream with no gap; the blocks add up to them; the shares roughly hold."""
    stream = far_per_hour.ContinuousStream(minutes=3.0, seed=4)
    frames = sum(block.shape[0] for block in stream)
    segments = stream.segments
    assert all(a.end_s == pytest.approx(b.start_s) for a, b in zip(segments, segments[1:]))
    assert frames / far_per_hour.RATE_HZ == pytest.approx(segments[-1].end_s)
    assert segments[-1].end_s >= 180.0
    shares = {kind: spent / sum(stream.spent_s.values()) for kind, spent in stream.spent_s.items()}
    assert all(abs(shares[kind] - far_per_hour.SHARES[kind]) < 0.15 for kind in far_per_hour.KINDS)
    assert {s.voice for s in segments if s.kind == 'speech'} <= set(stream.voices)


@pytest.mark.slow
def test_a_minute_with_injected_domain_sentences_counts_them_apart(tmp_path, capsys):
    """Injected domain sentences are heard as themselves and never counted as false accepts."""
    out = tmp_path / 'far.json'
    assert far_per_hour.main(['--minutes', '1', '--inject', '2', '--json', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'false accepts: ' in printed and 'per hour [' in printed
    run = json.loads(out.read_text())
    summary, rows = run['summary'], run['rows']
    assert summary['injected'] == {'sentences': 2, 'accepted_right': 2}
    accepted = [r for r in rows if r['status'] == 'accepted']
    assert sum(r['kind'] == 'domain' for r in accepted) == 2     # attributed to the injection
    assert summary['false_accepts']['count'] == sum(r['kind'] != 'domain' for r in accepted)
    assert 0.9 < summary['hours'] * 60 < 1.1
    assert np.isclose(summary['false_accepts']['per_hour'],
                      summary['false_accepts']['count'] / summary['hours'])
