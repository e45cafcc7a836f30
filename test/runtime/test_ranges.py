"""One source per parameter: the core's range tables validate every setting, with one message."""

import pickle

from binaural_ssl.errors import ParameterError
from binaural_ssl.localization.localizer import LocalizerConfig
from binaural_ssl.ranges import check_ranges, Range
from binaural_ssl.speech.calibration import CALIBRATED
from binaural_ssl.speech.pipeline import SpeechConfig
import pytest


def test_a_range_names_the_setting_its_bounds_and_the_value():
    """One message shape for every refused setting; int bounds make an integer setting."""
    gain = Range(0.1, 1.0, '', 'fraction corrected')
    assert gain.check('gain', 0.5) == 0.5
    for bad, message in ((1.5, 'gain must be between 0.1 and 1, got 1.5'),
                         (float('nan'), 'gain must be between 0.1 and 1, got nan'),
                         (True, 'gain must be a number, got True'),
                         ('x', "gain must be a number, got 'x'")):
        with pytest.raises(ParameterError, match=message):
            gain.check('gain', bad)
    count = Range(1, 20, '', 'estimates')
    assert count.integer and not gain.integer
    with pytest.raises(ParameterError, match='count must be an integer, got 2.5'):
        count.check('count', 2.5)
    hop = Range(0.01, 2.0, 's', 'hop')
    with pytest.raises(ParameterError, match='hop must be between 0.01 and 0.5 s, got 0.6'):
        hop.check('hop', 0.6, high=0.5)
    assert hop.describe() == 'hop (s)' and count.describe() == 'estimates'


def test_check_ranges_validates_every_field_it_names():
    """check_ranges stops at the first field outside its range."""
    class Settings:
        gain, count = 0.5, 30

    with pytest.raises(ParameterError, match='count must be between 1 and 20, got 30'):
        check_ranges(Settings(), {'gain': Range(0.0, 1.0), 'count': Range(1, 20)})


def test_localizer_config_is_the_ssl_node_default():
    """The gate threshold has one value (docs/results.md, 'The activity gate'); bounds hold."""
    assert LocalizerConfig().activity_db == 3.5
    with pytest.raises(ParameterError, match='hop_s must be between 0.01 and 0.5 s'):
        LocalizerConfig(hop_s=0.75)
    with pytest.raises(ParameterError, match='noise_floor_s must be between 0.5 and 60 s'):
        LocalizerConfig(noise_floor_s=0.2)


def test_the_calibrated_sentinel_survives_a_process_boundary():
    """The ASR bridge hands its config to a recognizer process: CALIBRATED stays itself."""
    config = SpeechConfig(min_gap=-3.0)
    copy = pickle.loads(pickle.dumps(config))
    assert copy == config and copy.reject_threshold is CALIBRATED
    assert repr(CALIBRATED) == 'CALIBRATED'
