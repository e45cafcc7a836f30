"""The gate benchmark's window labels and rates (the rendering is tested with the simulator)."""

from dataclasses import dataclass

from binaural_ssl.lab.benchmarks.activity_gate import gate_figures, label_windows, LEAD_S
import numpy as np


@dataclass
class Window:
    """The fields of an Estimate the benchmark reads."""

    t_end_s: float
    azimuth_deg: float
    excess_db: float


def test_windows_are_labelled_by_the_dry_source_and_rated_per_threshold():
    """Speech windows inside an utterance, pause windows clear of its tail; the rest unscored."""
    utterances = [(LEAD_S + 1.0, LEAD_S + 2.0, 30.0)]
    windows = [Window(LEAD_S - 0.1, 0.0, 9.0),           # the lead-in: not scored
               Window(LEAD_S + 0.5, 0.0, 1.0),           # a pause before the utterance
               Window(LEAD_S + 1.5, 32.0, 7.0),          # speech, right
               Window(LEAD_S + 2.0, -40.0, 4.0),         # speech, wrong
               Window(LEAD_S + 2.4, 30.0, 5.0),          # a little speech, then tail: neither
               Window(LEAD_S + 3.5, float('nan'), 2.5)]  # a pause after the tail
    speech, pause = label_windows(windows, utterances, 0.5)
    assert [(k, e) for k, e, _ in speech] == [(0, 7.0), (0, 4.0)]
    assert [round(err) for *_, err in speech] == [2, 70]
    assert pause == [(0, 1.0), (1, 2.5)]
    rng = np.random.default_rng(0)
    low = gate_figures(speech, pause, 2.0, rng)
    assert low['speech'][0] == 100.0 and low['correct'][0] == 50.0 and low['pause'][0] == 50.0
    high = gate_figures(speech, pause, 6.0, rng)
    assert high['speech'][0] == 50.0 and high['correct'][0] == 100.0 and high['pause'][0] == 0.0
