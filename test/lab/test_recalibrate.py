"""Thresholds for a domain of one's own, calibrated from recordings (binaural-ssl calibrate)."""

import csv

from binaural_ssl.audio import write_wav
from binaural_ssl.cli import main
import numpy as np
import pytest

pytestmark = pytest.mark.slow


def _recordings(folder):
    """Write every shipped utterance as a stereo wav; return (manifest, their sentences)."""
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances

    rows, texts = [], []
    for k, utterance in enumerate(shipped_utterances()):
        mono, rate = load_utterance(utterance)
        pad = np.zeros(rate // 2, np.float32)
        mono = 0.5 * np.concatenate([pad, mono, pad])
        name = f'u{k:02d}.wav'
        write_wav(folder / name, np.stack([mono, 0.8 * mono], axis=1), rate)
        rows.append({'file': name, 'text': utterance.text})
        texts.append(utterance.text)
    manifest = folder / 'recordings.csv'
    with manifest.open('w', newline='', encoding='utf-8') as out:
        writer = csv.DictWriter(out, fieldnames=['file', 'text'])
        writer.writeheader()
        writer.writerows(rows)
    return manifest, sorted(set(texts))


def test_a_domain_of_half_the_sentences_gets_its_own_thresholds(tmp_path, capsys):
    """The other half is out of domain: thresholds that keep FRR(ok) <= 5 % and reject it."""
    manifest, sentences = _recordings(tmp_path)
    domain = tmp_path / 'domain.txt'
    domain.write_text('\n'.join(sentences[::2]) + '\n', encoding='utf-8')
    assert main(['calibrate', str(manifest), '--domain', str(domain), '--eval',
                 str(manifest)]) == 0
    out = capsys.readouterr().out
    assert 'in domain' in out and 'out of domain' in out
    assert '  these thresholds: FAR' in out and '  the shipped ones: FAR' in out
    assert 'reject_threshold: 0.' in out and 'min_margin: -' in out
    rates = out.split('on these recordings ')[1]
    far = float(rates.split('FAR ')[1].split(' %')[0])
    frr_ok = float(rates.split('FRR(ok) ')[1].split(' %')[0])
    assert frr_ok <= 5.0 and far < 50.0, out


def test_a_manifest_without_out_of_domain_speech_is_refused(tmp_path, capsys):
    """Nothing out of domain: one line says what is missing."""
    manifest, sentences = _recordings(tmp_path)
    domain = tmp_path / 'domain.txt'
    domain.write_text('\n'.join(sentences) + '\n', encoding='utf-8')
    assert main(['calibrate', str(manifest), '--domain', str(domain)]) == 1
    assert 'need at least 2 in-domain recordings recognized right and 1 out of domain' in \
        capsys.readouterr().err
