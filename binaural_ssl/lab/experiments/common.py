"""
Helpers shared by the experiments and the SSL benchmark: progress, output files, material.

Nothing here is specific to one experiment: a progress line on stderr, CSV writing, the
evaluation conditions of the paper's two heads (Sec. III-B), and the choice of speech material
held apart from what the SSL model was trained on.
"""

import csv
from dataclasses import dataclass, replace
import json
from pathlib import Path
import re
import sys
import time

from binaural_ssl.errors import DataFormatError, ParameterError

OUT_DIR = Path('out')
"""Root of generated results (ignored by git)."""
PROGRESS_EVERY_S = 60.0
"""Longest silence of a progress indicator that is not on a terminal (s)."""


@dataclass(frozen=True)
class Condition:
    """
    One acoustic condition of an evaluation.

    Attributes
    ----------
    name : str
        Short key ('soundman', 'icub', 'hard').
    label : str
        What the condition stands for, for tables and legends.
    rt60_s : float
        Reverberation time of the room (s).
    speech_db_spl : float
        Speech level at the head (dB SPL).
    ego_noise_db_spl : float or None
        Fan ego noise level at the ears (dB SPL), None for a silent head.
    room_size_m, head_position_m : tuple of float or None
        The room's box and the head's centre (``RoomConfig``); None = the simulator's default
        room, whose box the default training recipe renders too (with random head poses, and
        once at this very pose).

    """

    name: str
    label: str
    rt60_s: float
    speech_db_spl: float
    ego_noise_db_spl: float | None
    room_size_m: tuple[float, float, float] | None = None
    head_position_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        """Check the room and the levels are physically sensible."""
        if not 0.0 <= self.rt60_s <= 2.0:
            raise ParameterError(f'rt60_s must be between 0 and 2 s, got {self.rt60_s}')
        if not 20.0 <= self.speech_db_spl <= 110.0:
            raise ParameterError(
                f'speech_db_spl must be between 20 and 110 dB SPL, got {self.speech_db_spl}')

    @property
    def snr_db(self) -> float | None:
        """Return the speech-to-ego-noise ratio (dB), None without ego noise."""
        if self.ego_noise_db_spl is None:
            return None
        return self.speech_db_spl - self.ego_noise_db_spl

    def room(self):
        """Return the simulator's ``RoomConfig`` (None for an anechoic condition)."""
        from binaural_ssl.lab.sim.room import RoomConfig

        if self.rt60_s <= 0.0:
            return None
        geometry = {} if self.room_size_m is None else {'size_m': self.room_size_m,
                                                        'head_position_m': self.head_position_m}
        return RoomConfig(rt60_s=self.rt60_s, **geometry)


CONDITIONS = {
    # Soundman: a wooden dummy head, no ego noise, speech at ~60 dB SPL (Sec. III-B).
    'soundman': Condition('soundman', 'Soundman-like (no ego noise, 60 dB SPL, RT60 0.25 s)',
                          0.25, 60.0, None),
    # iCub ON: fan ego noise ~60 dB SPL, speech raised to ~80 dB SPL (Sec. III-A, III-B).
    'icub': Condition('icub', 'iCub-like (fan 60 dB SPL, speech 80 dB SPL, RT60 0.4 s)',
                      0.4, 80.0, 60.0),
    # Beyond the paper: the talker only 5 dB above the fan, the most reverberant room.
    'hard': Condition('hard', 'hard (SNR 5 dB, RT60 0.5 s)', 0.5, 65.0, 60.0),
}
"""The evaluation conditions by name."""

EXTRA_CONDITIONS = {
    # The iCub-like condition with one of its two impairments removed (SSL benchmark only):
    # which of them, or their sum, makes its off-grid error.
    'icub-room': Condition('icub-room', 'iCub-like room without the fan (speech 80 dB SPL, '
                           'RT60 0.4 s)', 0.4, 80.0, None),
    'icub-fan': Condition('icub-fan', 'iCub-like fan without the room (fan 60 dB SPL, '
                          'speech 80 dB SPL, anechoic)', 0.0, 80.0, 60.0),
    # The same conditions in rooms of other boxes than the default one, which the training
    # recipe renders (even at the evaluation's pose): how the figures carry over to a room the
    # model has never heard.
    'soundman-room-b': Condition('soundman-room-b', 'Soundman-like in another room (7 x 4.5 x '
                                 '3.2 m, RT60 0.25 s)', 0.25, 60.0, None, (7.0, 4.5, 3.2)),
    'icub-room-b': Condition('icub-room-b', 'iCub-like in another room (7 x 4.5 x 3.2 m, '
                             'RT60 0.4 s)', 0.4, 80.0, 60.0, (7.0, 4.5, 3.2)),
    'icub-room-c': Condition('icub-room-c', 'iCub-like in another room (5 x 6 x 2.8 m, head at '
                             '2.1, 2.4, 1.2 m, RT60 0.4 s)', 0.4, 80.0, 60.0, (5.0, 6.0, 2.8),
                             (2.1, 2.4, 1.2)),
}
"""Conditions beyond ``CONDITIONS`` by name (SSL benchmark only, not run by default)."""


def condition_in_room(name: str, rt60_s: float | None = None) -> Condition:
    """
    Return the named condition, in a room of ``rt60_s`` seconds when given.

    The paper's experiments ran both heads in the same VR lab (RT60 0.25-0.5 s), so the
    experiments put both heads in one room by default while the SSL benchmark keeps the
    conditions of ``CONDITIONS`` as they are.
    """
    if name not in CONDITIONS:
        raise ParameterError(f'unknown condition {name!r}; choose from {", ".join(CONDITIONS)}')
    base = CONDITIONS[name]
    if rt60_s is None or rt60_s == base.rt60_s:
        return base
    label = re.sub(r'RT60 [0-9.]+ s', f'RT60 {rt60_s:g} s', base.label)
    return replace(base, rt60_s=float(rt60_s), label=label)


class Progress:
    """
    A one-line progress indicator on stderr.

    Not on a terminal, it writes a new line every 10 %, and at least once a minute.

    Parameters
    ----------
    total : int
        Number of steps.
    label : str
        Shown before the counter.
    stream : file, optional
        Where to write (stderr by default).

    """

    def __init__(self, total: int, label: str, *, stream=None) -> None:
        self.total = max(1, int(total))
        self.label = label
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self._tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self._start = time.monotonic()
        self._last_decile = -1
        self._last_line = self._start

    def step(self, note: str = '') -> None:
        """Count one step and show ``note`` (e.g. the trial just finished)."""
        self.done += 1
        elapsed = time.monotonic() - self._start
        eta = elapsed / self.done * (self.total - self.done)
        line = (f'{self.label}: {self.done}/{self.total} ({100 * self.done // self.total}%) '
                f'{elapsed:.0f}s elapsed, ~{eta:.0f}s left {note}')
        if self._tty:
            self.stream.write('\r' + line[:119].ljust(119))
            if self.done >= self.total:
                self.stream.write('\n')
        else:
            decile = 10 * self.done // self.total
            now = time.monotonic()
            if decile != self._last_decile or self.done >= self.total or \
                    now - self._last_line >= PROGRESS_EVERY_S:
                self._last_decile, self._last_line = decile, now
                self.stream.write(line + '\n')
        self.stream.flush()


def is_true(value) -> bool:
    """Return whether a trial row's flag is set: a bool, or its text read back from a CSV."""
    return value in (True, 'True', 'true', '1', 1)


def write_csv(path: Path, rows: list[dict]) -> Path:
    """Write dict rows (the union of their keys as columns, first-seen order)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    columns: list[str] = []
    for row in rows:
        columns.extend(key for key in row if key not in columns)
    with path.open('w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({key: _csv_value(row.get(key)) for key in columns})
    return path


def _csv_value(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, (list, tuple)):
        return ' '.join(str(v) for v in value)
    return '' if value is None else value


def save_figure(fig, path: Path) -> Path:
    """Lay out, write (PNG, 110 dpi) and close a matplotlib figure; return its path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_json(path: Path, data) -> Path:
    """Write ``data`` as indented JSON."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, default=float))
    return path


def model_training_material(metadata: dict | None) -> tuple[set[str], set[str]]:
    """
    Return the voices and (normalised) sentences a model's metadata says it was trained on.

    Looks in ``metadata`` and its ``training``/``recipe`` sub-dicts for lists named
    ``voices`` and ``sentences`` (or ``train_voices`` / ``train_sentences``).
    """
    from binaural_ssl.domain import normalize_sentence

    voices: set[str] = set()
    sentences: set[str] = set()
    if not isinstance(metadata, dict):
        return voices, sentences
    scopes = [metadata] + [metadata[k] for k in ('training', 'recipe', 'train')
                           if isinstance(metadata.get(k), dict)]
    for scope in list(scopes):
        scopes.extend(v for k, v in scope.items()
                      if isinstance(v, dict) and k in ('speech', 'material', 'corpus'))
    for scope in scopes:
        for key in ('voices', 'train_voices', 'training_voices'):
            if isinstance(scope.get(key), (list, tuple)):
                voices.update(str(v) for v in scope[key])
        for key in ('sentences', 'train_sentences', 'training_sentences'):
            if isinstance(scope.get(key), (list, tuple)):
                sentences.update(normalize_sentence(str(s)) for s in scope[key])
    return voices, sentences


def read_manifest(folder: Path, required: tuple[str, ...]) -> list[dict]:
    """
    Read ``manifest.csv`` of a recordings folder: one row per file, ``file`` plus ``required``.

    Raises ``DataFormatError`` with one line for a missing manifest, a missing column, a
    missing file or an empty manifest.
    """
    folder = Path(folder)
    manifest = folder / 'manifest.csv'
    if not folder.is_dir():
        raise DataFormatError(f'{folder}: no such recordings folder')
    if not manifest.is_file():
        raise DataFormatError(f'{folder}: no manifest.csv (columns: file, {", ".join(required)})')
    with manifest.open(newline='', encoding='utf-8') as handle:
        reader = csv.DictReader(handle)
        missing = [c for c in ('file',) + required if c not in (reader.fieldnames or [])]
        if missing:
            raise DataFormatError(f'{manifest}: missing column(s) {", ".join(missing)}')
        rows = [dict(row) for row in reader]
    if not rows:
        raise DataFormatError(f'{manifest}: no rows')
    for number, row in enumerate(rows, start=2):
        if not (folder / row['file']).is_file():
            raise DataFormatError(f'{manifest}:{number}: no such file {row["file"]!r}')
        row['path'] = folder / row['file']
    return rows
