"""The strong ego-noise benchmark's pieces (``binaural_ssl.lab.benchmarks.asr_fan``)."""

import math

from binaural_ssl.lab.benchmarks import asr_fan
from binaural_ssl.lab.benchmarks.asr_table import main
from binaural_ssl.lab.sim.levels import active_rms, rms
import numpy as np
import pytest


@pytest.mark.parametrize('azimuth, ear', [(50.0, 0), (-55.0, 1)])
def test_the_fan_is_set_to_the_snr_at_the_ear_facing_the_talker(rng, azimuth, ear):
    """Active speech level over the fan's level at the facing ear is the condition's SNR."""
    t = np.arange(32000) / 16000
    tone = 0.1 * np.sin(2 * np.pi * 300 * t) * (np.sin(2 * np.pi * 2 * t) > 0)
    speech = np.stack([tone, 0.5 * tone] if ear == 0 else [0.5 * tone, tone], axis=1)
    mix = asr_fan.add_fan(speech, azimuth_deg=azimuth, snr_db=5.0, rng=rng)
    fan = mix.astype(np.float64) - speech
    snr = 20 * np.log10(active_rms(speech[:, ear], sample_rate_hz=16000) / rms(fan[:, ear]))
    assert snr == pytest.approx(5.0, abs=0.01)


def _row(text, in_domain, *, sentence=None, docks=None, docks_accepted=None, margin=None):
    rescored = None if margin is None else {'sentence': sentence, 'margin': margin, 'size': 10,
                                            'docks_accepted': docks_accepted}
    result = {'sentence': sentence, 'docks_candidate': docks,
              'rescored': rescored}
    return {'text': text, 'in_domain': in_domain, 'result': result, 'cpu_s': 0.1,
            'audio_s': 1.0}


def test_a_recorded_row_is_decided_again_at_any_rescoring_margin():
    """Rescored and passing: its sentence; failing: DOCKS's when DOCKS accepted, else none."""
    plain = _row('turn left', True, sentence='turn left')
    rescued = _row('turn left', True, sentence='turn left', docks='turn right',
                   docks_accepted=False, margin=0.3)
    kept = _row('turn left', True, sentence='turn right', docks='turn left',
                docks_accepted=True, margin=-0.5)
    assert [asr_fan.outcome(r, 0.0) for r in (plain, rescued, kept)] == ['right'] * 3
    assert [asr_fan.outcome(r, 0.5) for r in (plain, rescued, kept)] == ['right', 'rejected',
                                                                         'right']
    assert asr_fan.outcome(kept, -1.0) == 'wrong'
    # None: DOCKS alone (the rescoring never says anything).
    assert asr_fan.outcome(rescued, None) == 'rejected'
    assert asr_fan.outcome({'text': 'x', 'result': None}, 0.0) == 'rejected'


def test_the_calibrated_margin_keeps_far_at_5_percent():
    """The margin with most right among those with FAR <= 5 %: between the two kinds' margins."""
    rows = [_row(f's{k}', True, sentence=f's{k}', docks='x', docks_accepted=False,
                 margin=0.2 + 0.01 * k) for k in range(20)]
    rows += [_row(f'o{k}', False, sentence='s0', docks='s0', docks_accepted=False,
                  margin=-1.0 + 0.05 * k) for k in range(20)]
    # Every margin from the out-of-domain's largest (-0.05, 1 of 20 = 5 % passes) to the
    # in-domain's smallest (0.2) keeps all 20 right: the safest of them wins.
    margin = asr_fan.calibrate_margin(rows, max_far=5.0)
    assert margin == pytest.approx(0.2)
    summary = asr_fan.summarize(rows, np.random.default_rng(0), margin)
    assert summary['right'][0] == 100.0 and summary['far'][0] == 0.0
    # One in-domain margin among the out-of-domain ones: keeping it would cost FAR 30 %.
    rows[0]['result']['rescored']['margin'] = -0.3
    assert asr_fan.calibrate_margin(rows, max_far=5.0) == pytest.approx(0.21)
    assert asr_fan.calibrate_margin([_row('o', False, sentence='s', docks_accepted=False,
                                          margin=3.0)]) == math.inf
    # The default limit is stricter (1 %): one in 20 out-of-domain passing is too many.
    assert asr_fan.calibrate_margin(rows) == pytest.approx(0.21)


@pytest.mark.parametrize('argv, message', [
    (['--policies', 'ssl'], "unknown or azimuth-bound policy 'ssl'"),
    (['--snr', '99'], '--snr must be between -20 and 60 dB'),
    (['--rt60', '5'], 'rt60_s must be between 0.1 and 2.0 s')])
def test_bad_options_are_one_line(capsys, argv, message):
    """A wrong policy, SNR or RT60 stops before any rendering with one line, exit 1."""
    assert main(['--condition', 'fan', *argv]) == 1
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_observation_adding_policies_keep_the_ear_and_add_the_noisy_share():
    """``EAR+oa`` is ear policy EAR with OA_SHARE of the noisy ear; plain names are unchanged."""
    from binaural_ssl.speech.pipeline import SpeechConfig

    assert asr_fan.ear_policy('bands+oa') == ('bands', True)
    assert asr_fan.ear_policy('louder') == ('louder', False)
    base = SpeechConfig()
    adding = asr_fan.policy_config(base, 'louder+oa')
    assert adding.channel == 'louder' and adding.denoise.noisy_share == asr_fan.OA_SHARE
    assert adding.denoise.over_subtraction == base.denoise.over_subtraction
    plain = asr_fan.policy_config(base, 'bands')
    assert plain.channel == 'bands' and plain.denoise == base.denoise
    assert main(['--condition', 'fan', '--policies', 'ssl+oa']) == 1


def test_word_accuracy_and_paired_differences():
    """1 - WER of the first hypothesis; the differences pair renderings by text, voice, seed."""
    def row(text, hypothesis, sentence, seed):
        return {'text': text, 'voice': 'v', 'seed': seed, 'in_domain': True, 'detected': True,
                'result': {'hypotheses': [hypothesis], 'sentence': sentence,
                           'docks_candidate': sentence, 'rescored': None}}

    assert asr_fan.word_accuracy(row('pick up the cup', 'pick up a cup', None, 0)) == 75.0
    assert asr_fan.word_accuracy(row('pick up the cup', 'pick up the cup', None, 0)) == 100.0
    assert asr_fan.word_accuracy({'text': 'a b', 'result': None, 'detected': False}) == 0.0
    baseline = [row('a b', 'a b', 'a b', 1), row('c d', 'x', None, 2)]
    better = [row('c d', 'c d', 'c d', 2), row('a b', 'a b', 'a b', 1)]
    d = asr_fan.paired_difference(better, baseline, np.random.default_rng(0), None)
    assert d['right'][0] == 50.0 and d['words'][0] == 50.0 and d['wrong'][0] == 0.0
    assert math.isnan(d['far'][0])
    # Unpaired renderings (another seed) are left out.
    assert asr_fan.paired_difference([row('c d', 'c d', 'c d', 9)], baseline,
                                     np.random.default_rng(0), None)['right'][0] != 50.0


def test_a_missing_whisper_model_folder_is_one_line(capsys, tmp_path):
    """--whisper-model DIR without model.bin stops before any rendering."""
    assert main(['--condition', 'fan', '--whisper-model', str(tmp_path)]) == 1
    assert 'model.bin: Whisper model file missing' in capsys.readouterr().err
