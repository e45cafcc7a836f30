"""
False accepts per hour of continuous non-domain audio: ``binaural-ssl benchmark far-hour``.

The figure the wake-word world reports (issue 30): how often, in an hour of audio that holds
no domain sentence, the chain publishes one. A seeded stream of ``--minutes`` of audio is
made as it is heard: the head's fan runs throughout (``FanNoise``, one continuous stream at
``FAN_DB_SPL``), and over it come, in the time shares of ``SHARES``,

- ``speech``: a talker saying one to three out-of-domain sentences (the eval lines of
  ``config/out_of_domain.txt``, the negatives of ``benchmark asr``) in one eval voice with
  short pauses, as one would talk in the room;
- ``babble``: two to four babble items back to back (three of those sentences by three
  voices at once, ``near_miss.babble``): a TV or a group talking;
- ``music``: a music-like tone melody of 4-15 s (``near_miss.music``);
- ``silence``: the fan alone, 5-20 s, and the 1-2.5 s after every item.

Each source stands at a loudspeaker angle (-90..90 deg, 15 apart) in a room (KEMAR head,
RT60 0.3 s, 1.6 m) at an SNR drawn from 20, 10, 5 and 0 dB (its active level over the fan's
at the ear facing it). ``--inject N`` puts N held-out domain sentences (eval voices, 20 dB,
45-60 deg off the nose) into the stream, evenly spaced: their results are counted apart,
and their time is not counted as non-domain audio.

The stream goes block by block through the package's utterance detector and the ASR
bridge's default pipeline (``speech.worker.default_pipeline_factory``: Whisper tiny.en, pure
DOCKS, the calibrated decision) in this process: the detector and the recognizer chain of
the node, not the node itself (no DDS, no ``AudioInput``, no recognizer child process;
those are tested over DDS elsewhere). Each result is attributed to the segment it overlaps
most. Printed: per class the minutes, utterances and outcomes; false accepts (``accepted``
outside an injected sentence) and confirms per hour of non-domain audio with exact Poisson
95 % intervals; the injected sentences' outcomes; wall and CPU time (CPU of this process,
the recognizer's threads included).
"""

import argparse
from dataclasses import asdict, dataclass
import json
from pathlib import Path
import sys
import time

from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.ranges import Range
import numpy as np

RATE_HZ = 16000
KINDS = ('speech', 'babble', 'music', 'silence')
SHARES = {'speech': 0.5, 'babble': 0.15, 'music': 0.15, 'silence': 0.2}
"""Target share of the stream's time per class (gaps between items count as silence)."""
SNR_DB = (20.0, 10.0, 5.0, 0.0)
FAN_DB_SPL = 50.0
AZIMUTHS_DEG = tuple(range(-90, 91, 15))
RT60_S = 0.3
INJECT_SNR_DB = 20.0
MINUTES = Range(0.5, 600.0, 'min', 'minutes of audio in the stream')
PROGRESS_S = 300.0
"""Stream time between progress lines on stderr."""


@dataclass(frozen=True)
class Segment:
    """A stretch of the stream: its class (``KINDS`` or ``domain``), times and source."""

    kind: str
    start_s: float
    end_s: float
    text: str = ''
    voice: str = '-'
    snr_db: float | None = None
    azimuth_deg: float | None = None


def attribute(start_s: float, end_s: float, segments: list[Segment]) -> Segment | None:
    """Return the segment that overlaps ``[start_s, end_s]`` most (None: none does)."""
    best, most = None, 0.0
    for segment in segments:
        overlap = min(end_s, segment.end_s) - max(start_s, segment.start_s)
        if overlap > most:
            best, most = segment, overlap
    return best


class ContinuousStream:
    """
    The benchmark's stream: iterate for ``(n, 2)`` float32 blocks at 16 kHz.

    ``segments`` lists what was put where, each before its audio is yielded.
    """

    def __init__(self, *, minutes: float, inject: int = 0, seed: int = 2018) -> None:
        from binaural_ssl.config_files import config_file
        from binaural_ssl.domain import load_domain, parse_domain
        from binaural_ssl.lab.sim import tts
        from binaural_ssl.lab.sim.noise import fan_noise, FanNoise

        self.total_s = MINUTES.check('minutes', minutes) * 60.0
        self.rng = np.random.default_rng(seed)
        ood = parse_domain(config_file('out_of_domain.txt').read_text(encoding='utf-8'),
                           source='config/out_of_domain.txt')[0::2]
        self.voices = list(tts.EVAL_VOICES)
        self.talk = self._corpus(tts, ood)
        self.domain = self._corpus(tts, tts.sentence_split(load_domain())[1]) if inject else {}
        self.inject_at = [(k + 0.5) * self.total_s / inject for k in range(inject)]
        self.fan = FanNoise(sample_rate_hz=RATE_HZ, level_db_spl=FAN_DB_SPL, rng=self.rng)
        sample = fan_noise(10 * RATE_HZ, sample_rate_hz=RATE_HZ, level_db_spl=FAN_DB_SPL,
                           rng=np.random.default_rng(seed + 1))
        self.fan_rms = np.sqrt(np.mean(sample.astype(np.float64) ** 2, axis=0))
        self._irs: dict[float, np.ndarray] = {}
        self.segments: list[Segment] = []
        self.spent_s = dict.fromkeys(KINDS, 0.0)

    def _corpus(self, tts, sentences: list[str]) -> dict:
        """Return ``{voice: [(text, mono16 peak 0.3)]}`` of ``sentences`` in the eval voices."""
        from binaural_ssl.audio import resample

        out: dict[str, list] = {voice: [] for voice in self.voices}
        for text, voice, mono, rate in tts.corpus_audio(sentences, self.voices,
                                                        skip_missing=True):
            mono16 = resample(np.asarray(mono, np.float32), from_rate_hz=rate,
                              to_rate_hz=RATE_HZ)
            out[voice].append((text, mono16 / max(float(np.abs(mono16).max()), 1e-9) * 0.3))
        return {voice: items for voice, items in out.items() if items}

    def _ir(self, azimuth_deg: float) -> np.ndarray:
        from binaural_ssl.lab.sim.head import load_head
        from binaural_ssl.lab.sim.room import binaural_room_ir, RoomConfig

        if azimuth_deg not in self._irs:
            self._irs[azimuth_deg] = binaural_room_ir(
                load_head('kemar'), azimuth_deg=azimuth_deg, room=RoomConfig(rt60_s=RT60_S),
                sample_rate_hz=RATE_HZ, rng=self.rng).astype(np.float64)
        return self._irs[azimuth_deg]

    def _render(self, mono: np.ndarray, *, azimuth_deg: float, snr_db: float) -> np.ndarray:
        """Return the source at the ears, scaled to ``snr_db`` over the fan (facing ear)."""
        import scipy.signal

        from binaural_ssl.lab.sim.levels import active_rms

        ears = scipy.signal.fftconvolve(mono.astype(np.float64)[:, None], self._ir(azimuth_deg),
                                        axes=0)
        ear = 0 if azimuth_deg > 0 else 1
        level = active_rms(ears[:, ear], sample_rate_hz=RATE_HZ)
        return ears * (self.fan_rms[ear] * 10.0 ** (snr_db / 20.0) / max(level, 1e-12))

    def _source(self, kind: str) -> tuple[np.ndarray, str, str]:
        """Return ``(mono16, text, voice)`` of one item of ``kind``."""
        from binaural_ssl.lab.benchmarks import near_miss

        rng = self.rng
        if kind in ('speech', 'domain'):
            corpus = self.talk if kind == 'speech' else self.domain
            voice = str(rng.choice(list(corpus)))
            picks = [corpus[voice][int(i)] for i in rng.integers(
                0, len(corpus[voice]), size=1 if kind == 'domain' else int(rng.integers(1, 4)))]
            parts = []
            for _, mono in picks:
                parts += [mono, np.zeros(int(rng.uniform(0.1, 0.3) * RATE_HZ), np.float32)]
            return np.concatenate(parts[:-1]), ' / '.join(t for t, _ in picks), voice
        if kind == 'babble':
            voices = list(self.talk)
            items = []
            for _ in range(int(rng.integers(2, 5))):
                talkers = [self.talk[v][int(rng.integers(0, len(self.talk[v])))][1]
                           for v in (voices[int(i) % len(voices)] for i in rng.permutation(3))]
                items.append(near_miss.babble(talkers, rng=rng))
            return np.concatenate(items), '', '-'
        return near_miss.music(float(rng.uniform(4.0, 15.0)), sample_rate_hz=RATE_HZ,
                               rng=rng), '', '-'

    def _next_kind(self, now_s: float) -> str:
        if self.inject_at and now_s >= self.inject_at[0]:
            self.inject_at.pop(0)
            return 'domain'
        total = sum(self.spent_s.values()) + 10.0
        return max(KINDS, key=lambda k: SHARES[k] * total - self.spent_s[k])

    def _add(self, kind: str, start_s: float, frames: int, **source) -> float:
        end_s = start_s + frames / RATE_HZ
        self.segments.append(Segment(kind, start_s, end_s, **source))
        if kind in self.spent_s:
            self.spent_s[kind] += end_s - start_s
        return end_s

    def __iter__(self):
        """Yield the stream, one item (source plus the gap after it) per block."""
        now_s = 0.0
        while now_s < self.total_s:
            kind = self._next_kind(now_s)
            if kind == 'silence':
                audio = np.zeros((int(self.rng.uniform(5.0, 20.0) * RATE_HZ), 2))
                now_s = self._add('silence', now_s, audio.shape[0])
            else:
                mono, text, voice = self._source(kind)
                if kind == 'domain':
                    snr = INJECT_SNR_DB
                    azimuth = float(self.rng.choice([-1, 1]) * self.rng.choice([45, 60]))
                else:
                    snr = float(self.rng.choice(SNR_DB))
                    azimuth = float(self.rng.choice(AZIMUTHS_DEG))
                source = self._render(mono, azimuth_deg=azimuth, snr_db=snr)
                gap = np.zeros((int(self.rng.uniform(1.0, 2.5) * RATE_HZ), 2))
                audio = np.concatenate([source, gap])
                now_s = self._add(kind, now_s, source.shape[0], text=text, voice=voice,
                                  snr_db=snr, azimuth_deg=azimuth)
                now_s = self._add('silence', now_s, gap.shape[0])
            yield (audio + self.fan.generate(audio.shape[0])).astype(np.float32)


def run(*, minutes: float, inject: int, seed: int, progress=None) -> dict:
    """Recognize the stream; return ``{'rows', 'segments', 'wall_s', 'cpu_s', ...}``."""
    from binaural_ssl.domain import load_domain
    from binaural_ssl.speech.pipeline import recognize_stream
    from binaural_ssl.speech.worker import default_pipeline_factory

    wall0, cpu0 = time.perf_counter(), time.process_time()
    pipeline = default_pipeline_factory(domain=load_domain(), sample_rate_hz=RATE_HZ,
                                        channel='louder', nbest=10)
    stream = ContinuousStream(minutes=minutes, inject=inject, seed=seed)
    rows, next_report = [], PROGRESS_S
    for result in recognize_stream(stream, sample_rate_hz=RATE_HZ, pipeline=pipeline):
        segment = attribute(result.start_s, result.end_s, stream.segments)
        rows.append({'start_s': round(result.start_s, 3), 'end_s': round(result.end_s, 3),
                     'status': result.status, 'sentence': result.sentence,
                     'candidate': result.candidate,
                     'kind': segment.kind if segment else 'silence',
                     'text': segment.text if segment else '',
                     'snr_db': segment.snr_db if segment else None,
                     'decode_s': round(result.decode_s, 3)})
        if progress is not None and result.end_s >= next_report:
            next_report += PROGRESS_S
            outside = [r for r in rows if r['kind'] != 'domain']
            false = [r['kind'] for r in outside if r['status'] == 'accepted']
            confirms = sum(r['status'] == 'confirm' for r in outside)
            progress(f'{result.end_s / 60:.1f} of {minutes:g} min: {len(rows)} utterances, '
                     f'{len(false)} false accepts {false}, {confirms} confirms, '
                     f'{time.perf_counter() - wall0:.0f} s wall')
    return {'rows': rows, 'segments': [asdict(s) for s in stream.segments],
            'wall_s': time.perf_counter() - wall0, 'cpu_s': time.process_time() - cpu0,
            'minutes': minutes, 'inject': inject, 'seed': seed}


def summarize(run_out: dict) -> dict:
    """Return the figures of a ``run``: per class, per hour with Poisson intervals, injected."""
    from binaural_ssl.lab.stats import poisson_interval

    rows, segments = run_out['rows'], run_out['segments']
    per_class = {}
    for kind in KINDS + ('domain',):
        mine = [r for r in rows if r['kind'] == kind]
        per_class[kind] = {
            'minutes': sum(s['end_s'] - s['start_s'] for s in segments if s['kind'] == kind)
            / 60.0, 'items': sum(s['kind'] == kind for s in segments),
            'utterances': len(mine),
            **{status: sum(r['status'] == status for r in mine)
               for status in ('accepted', 'confirm', 'rejected')}}
    hours = sum(per_class[k]['minutes'] for k in KINDS) / 60.0

    def per_hour(count: int) -> dict:
        low, high = poisson_interval(count)
        return {'count': count, 'per_hour': count / hours, 'low': low / hours,
                'high': high / hours}

    injected = [s for s in segments if s['kind'] == 'domain']
    right = sum(any(r['status'] == 'accepted' and r['sentence'] == s['text']
                    and r['start_s'] < s['end_s'] and r['end_s'] > s['start_s'] for r in rows)
                for s in injected)
    return {'hours': hours, 'per_class': per_class,
            'false_accepts': per_hour(sum(per_class[k]['accepted'] for k in KINDS)),
            'confirms': per_hour(sum(per_class[k]['confirm'] for k in KINDS)),
            'injected': {'sentences': len(injected), 'accepted_right': right},
            'wall_s': run_out['wall_s'], 'cpu_s': run_out['cpu_s'],
            'decode_s': sum(r['decode_s'] for r in rows)}


def print_summary(summary: dict, run_out: dict) -> None:
    """Print the table, the per-hour figures and the cost."""
    print(f'# binaural-ssl benchmark far-hour --minutes {run_out["minutes"]:g} --seed '
          f'{run_out["seed"]}: {summary["hours"] * 60:.1f} min of non-domain audio, fan '
          f'{FAN_DB_SPL:g} dB SPL, RT60 {RT60_S:g} s, KEMAR, eval voices, the default chain '
          '(detector + Whisper pipeline, in process)')
    print('| class | minutes | items | utterances | accepted | confirm | rejected |')
    print('|---|---|---|---|---|---|---|')
    for kind, row in summary['per_class'].items():
        if kind == 'domain' and not row['items']:
            continue
        label = 'domain (injected)' if kind == 'domain' else kind
        print(f'| {label} | {row["minutes"]:.1f} | {row["items"]} | {row["utterances"]} | '
              f'{row["accepted"]} | {row["confirm"]} | {row["rejected"]} |')
    for name in ('false_accepts', 'confirms'):
        f = summary[name]
        print(f'{name.replace("_", " ")}: {f["count"]} in {summary["hours"]:.2f} h = '
              f'{f["per_hour"]:.2f} per hour [{f["low"]:.2f}-{f["high"]:.2f}] (Poisson 95 %)')
    injected = summary['injected']
    if injected['sentences']:
        print(f'injected domain sentences: {injected["accepted_right"]} of '
              f'{injected["sentences"]} accepted right')
    audio_s = run_out['minutes'] * 60.0
    print(f'wall {summary["wall_s"]:.0f} s, CPU {summary["cpu_s"]:.0f} s '
          f'({summary["cpu_s"] / audio_s:.3f} CPU s per s of audio), of the wall '
          f'{summary["decode_s"]:.0f} s inside the pipeline\'s recognize')


@one_line_errors('benchmark far-hour')
def main(argv: list[str] | None = None) -> int:
    """Run the stream through the chain, print the figures; return 0."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark far-hour',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=60.0,
                        help='minutes of audio (default 60)')
    parser.add_argument('--inject', type=int, default=0,
                        help='domain sentences put into the stream, counted apart (default 0)')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--json', type=Path, help='write the rows and the summary here')
    args = parser.parse_args(argv)
    if args.inject < 0:
        parser.error(f'--inject must be >= 0, got {args.inject}')
    out = run(minutes=args.minutes, inject=args.inject, seed=args.seed,
              progress=lambda line: print(line, file=sys.stderr, flush=True))
    summary = summarize(out)
    print_summary(summary, out)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'summary': summary, **out}, indent=1,
                                        default=_json_number) + '\n', encoding='utf-8')
    return 0


def _json_number(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f'not JSON serializable: {type(value).__name__}')


if __name__ == '__main__':
    sys.exit(main())
