"""Tests of ``benchmark ear-snr``: the SII weights, the ears' SNRs and the table it prints."""

import json

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.benchmarks import ear_snr
from binaural_ssl.lab.sim.head import load_head
from binaural_ssl.lab.sim.room import RoomConfig
import numpy as np
import pytest

TINY = ['--heads', 'kemar', 'soundman', '--yaw-step', '90', '--talkers', '0', '45',
        '--utterances', '2', '--noise-s', '0.5']


def test_band_importance_is_the_sii_table_over_200_to_5000_hz():
    """15 third-octave bands 200-5000 Hz; the SII's table sums to 1 and so do its 15 bands."""
    assert ear_snr.BAND_CENTRES_HZ[0] == 200 and ear_snr.BAND_CENTRES_HZ[-1] == 5000
    assert ear_snr.BAND_CENTRES_HZ.size == ear_snr.BAND_IMPORTANCE.size == 15
    assert sum(ear_snr.SII_IMPORTANCE) == pytest.approx(1.0, abs=1e-9)
    assert ear_snr.BAND_IMPORTANCE.sum() == pytest.approx(1.0)
    assert np.all(ear_snr.BAND_IMPORTANCE > 0)


def test_band_snrs_are_clipped_and_the_better_ear_is_the_higher_one():
    """Band SNRs clip at +/-15 dB; per-band better ear >= better ear >= either ear."""
    speech = np.array([[1e3, 1.0, 1e-3] + [1.0] * 12, [1.0, 1e3, 1.0] + [0.5] * 12])
    snr = ear_snr.band_snr_db(speech, np.ones_like(speech))
    assert snr.max() == 15.0 and snr.min() == -15.0
    figures = ear_snr.ear_figures(snr)
    assert figures['better'] == max(figures['left'], figures['right'])
    assert figures['band_better'] >= figures['better']


def test_a_talker_on_the_left_is_heard_better_by_the_left_ear_with_noise_on_the_right():
    """Talker at +60 deg, steady noise at -90 deg, both in the room: left ear 3 dB better."""
    plan = ear_snr.Plan(utterances=1, noise_s=0.5)
    material = ear_snr.load_material(plan)
    head, room = load_head('kemar'), RoomConfig(rt60_s=0.3)
    speech = ear_snr.render_at(material.speech[0], head=head, room=room, world_deg=60.0,
                               yaw_deg=0.0, distance_m=1.6, db_spl=60.0, seed=1)
    noise = ear_snr.noise_at_ears('external 150', head=head, room=room, talker_deg=60.0,
                                  yaw_deg=0.0, material=material, db_spl=60.0, seed=2)
    figures = ear_snr.ear_figures(ear_snr.band_snr_db(ear_snr.band_powers(speech),
                                                      ear_snr.band_powers(noise)))
    assert figures['left'] > figures['right'] + 3.0
    assert figures['better'] == figures['left']


def test_the_fan_turns_with_the_head():
    """The fan is made at the ears: the same level at every yaw, only the speech changes."""
    plan = ear_snr.Plan(heads=('kemar',), yaws_deg=(-90.0, 0.0, 90.0), talkers_deg=(0.0,),
                        utterances=1, noise_s=0.5)
    results = ear_snr.measure(plan, ear_snr.load_material(plan))
    fan = results['kemar', 'fan']['noise_db']
    assert np.ptp(fan[0], axis=0).max() < 1e-9
    speech_db = ear_snr.ear_figures(results['kemar', 'fan']['band_snr'])['left'][0, :, 0]
    assert speech_db[0] > speech_db[2] + 1.0     # talker at +90 (yaw -90): left ear hears it


def test_the_benchmark_prints_a_row_per_head_field_and_offset(tmp_path, capsys):
    """A tiny run: tables, summary, per-band lines, wall time and the JSON of the numbers."""
    out = tmp_path / 'ear.json'
    assert ear_snr.main(TINY + ['--json', str(out)]) == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text(encoding='utf-8'))
    rows = data['table']
    assert len(rows) == 2 * len(ear_snr.FIELDS) * 3
    assert {(r['head'], r['field'], r['offset_deg']) for r in rows} == {
        (h, f, o) for h in ('kemar', 'soundman') for f in ear_snr.FIELDS for o in (90, 0, -90)}
    assert len(data['summary']) == 2 * len(ear_snr.FIELDS)
    for row in data['summary']:
        assert row['still'][0]['talker_deg'] == 45.0 and len(row['band_gain_db']) == 15
        assert row['gain_over_facing_db'][0] >= 0.0
    assert printed.count('## ') == 2 * len(ear_snr.FIELDS) + 2
    assert 'over still at yaw 0' in printed and 'wall time' in printed


def test_bad_options_are_one_line_errors(capsys):
    """A yaw step not dividing 90 deg, too many utterances, RT60 5 s: exit 1, one line."""
    assert ear_snr.main(['--yaw-step', '25']) == 1
    assert ear_snr.main(TINY[:-4] + ['--utterances', '999']) == 1
    assert ear_snr.main(['--rt60', '5']) == 1
    assert capsys.readouterr().err.count('error:') == 3
    assert ear_snr.parse_args(['--rt60', '0'])[0].rt60_s == 0.0
    with pytest.raises(ParameterError, match='divide 90'):
        ear_snr.parse_args(['--yaw-step', '7'])
