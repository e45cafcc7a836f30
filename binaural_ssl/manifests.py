"""
Manifests of recordings: a CSV with a header, or a JSON list of objects, one row per file.

File paths are relative to the manifest's folder; the text is UTF-8, with or without the
byte-order mark Excel writes. Used by ``train --manifest`` (``file``, ``azimuth_deg``) and
``calibrate`` (``file``, ``text``).
"""

import csv
import json
from pathlib import Path

from binaural_ssl.errors import DataFormatError


def read_rows(path: str | Path, required: tuple[str, ...]) -> list[tuple[int, dict, Path]]:
    """
    Return ``(entry number, row, the row's file)`` of every row; each must hold ``required``.

    Raises ``DataFormatError`` with one line for a missing or unreadable manifest, a row
    without a required field, a file that does not exist, or no rows.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f'{path}: no such manifest')
    try:
        if path.suffix.lower() == '.json':
            rows = json.loads(path.read_text(encoding='utf-8-sig'))
            if not isinstance(rows, list):
                raise DataFormatError(f'{path}: the JSON manifest must be a list of objects')
        else:
            with path.open(newline='', encoding='utf-8-sig') as handle:   # Excel writes a BOM
                rows = list(csv.DictReader(handle))
    except (ValueError, RecursionError, csv.Error) as exc:   # bad text, JSON, nesting
        raise DataFormatError(f'{path}: unreadable manifest ({exc})') from None
    out = []
    fields = ' and '.join(f'"{name}"' for name in required)
    for n, row in enumerate(rows, start=1):
        if not isinstance(row, dict) or any(name not in row for name in required):
            raise DataFormatError(f'{path}: entry {n} needs {fields}')
        file = path.parent / str(row['file'])
        if not file.is_file():
            raise DataFormatError(f'{path}: entry {n}: {file} does not exist')
        out.append((n, row, file))
    if not out:
        raise DataFormatError(f'{path}: the manifest lists no recordings')
    return out
