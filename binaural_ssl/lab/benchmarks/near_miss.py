"""
Hard negatives made from a domain itself: near misses, unrelated speech and non-speech noise.

A near miss is a domain sentence with one content word changed, the worst case of a
domain-constrained recognizer (issue 30): the chain should say nothing, and a forced rescoring
over the domain is drawn to the sentence it resembles. For any domain file ``near_misses``
makes four classes, each never itself a domain sentence:

- ``sub_in``: a content word replaced by another word of the domain's own vocabulary, one
  used at the same place of another sentence when there is one (another object, place, verb);
- ``sub_out``: replaced by a word outside it (``OUTSIDE_WORDS``: a verb for the first word, a
  noun for the last, a colour otherwise);
- ``delete``: a content word left out (not the last, when the sentence has another);
- ``insert``: a word from outside (``INSERTED_WORDS``) put before the last word.

Content words are the words not in ``FUNCTION_WORDS``. ``babble`` and ``music`` make the
non-speech negatives (several voices at once, a tone melody). Used by ``binaural-ssl benchmark
asr --condition fan --negatives near-miss`` (``asr_fan``).
"""

import numpy as np

FUNCTION_WORDS = frozenset(
    'a an the to of in on at by for from with into onto me my your you i it is are be this '
    'that these those and or up down please now there here what where which'.split())
OUTSIDE_WORDS = {
    'verb': ('throw', 'wash', 'open', 'paint', 'hide', 'drop', 'clean', 'fetch'),
    'noun': ('hat', 'lamp', 'spoon', 'phone', 'plate', 'shoe', 'garden', 'garage'),
    'modifier': ('purple', 'orange', 'black', 'white', 'pink', 'brown', 'silver', 'grey'),
}
"""Outside words by the slot they replace: the first word (verb), the last (noun), others."""
INSERTED_WORDS = ('big', 'small', 'old', 'other', 'dark', 'little', 'new', 'heavy')
CLASSES = ('sub_in', 'sub_out', 'delete', 'insert')
NOISE_CLASSES = ('babble', 'music')


def content_positions(words: list[str]) -> list[int]:
    """Return the indices of the content words of a sentence (not ``FUNCTION_WORDS``)."""
    return [i for i, w in enumerate(words) if w not in FUNCTION_WORDS]


def vocabulary(domain: list[str]) -> list[str]:
    """Return the domain's content words, in order of first use."""
    return list(dict.fromkeys(w for s in domain for w in s.split() if w not in FUNCTION_WORDS))


def near_miss(sentence: str, kind: str, *, domain: set[str], vocab: list[str],
              rng: np.random.Generator) -> str | None:
    """
    Return ``sentence`` with one content word changed as ``kind`` says; None: none possible.

    ``domain`` holds every domain sentence (the result is never one), ``vocab`` the domain's
    content words (``vocabulary``). Up to 20 draws.
    """
    if kind not in CLASSES:
        raise ValueError(f'near-miss class must be one of {", ".join(CLASSES)}, got {kind!r}')
    words = sentence.split()
    positions = content_positions(words)
    if not positions:
        return None
    if kind == 'delete' and len(positions) > 1 and positions[-1] == len(words) - 1:
        positions = positions[:-1]
    for _ in range(20):
        i = int(rng.choice(positions))
        if kind == 'sub_in':
            slot = [w for s in sorted(domain) for w in s.split()[i:i + 1]
                    if w in vocab and w != words[i]]
            fits = [w for w in dict.fromkeys(slot)
                    if ' '.join(words[:i] + [w] + words[i + 1:]) not in domain]
            pool = fits or [w for w in vocab if w != words[i]]
            new = words[:i] + [str(rng.choice(pool))] + words[i + 1:]
        elif kind == 'sub_out':
            slot = 'verb' if i == 0 else 'noun' if i == len(words) - 1 else 'modifier'
            pool = [w for w in OUTSIDE_WORDS[slot] if w not in vocab]
            new = words[:i] + [str(rng.choice(pool))] + words[i + 1:]
        elif kind == 'delete':
            new = words[:i] + words[i + 1:]
        else:
            i = len(words) - 1
            pool = [w for w in INSERTED_WORDS if w not in vocab]
            new = words[:i] + [str(rng.choice(pool))] + words[i:]
        text = ' '.join(new)
        if len(new) >= 2 and text not in domain:
            return text
    return None


def near_misses(sentences: list[str], domain: list[str], *, per_class: int,
                rng: np.random.Generator) -> list[tuple[str, str, str]]:
    """
    Return ``(near miss, kind, the domain sentence it came from)``, ``per_class`` per class.

    The sources are drawn from ``sentences`` (e.g. the held-out domain sentences) without
    repetition within a class; duplicates across classes are dropped.
    """
    whole, vocab = set(domain), vocabulary(domain)
    out, seen = [], set()
    for kind in CLASSES:
        made = 0
        for k in rng.permutation(len(sentences)):
            if made == per_class:
                break
            text = near_miss(sentences[k], kind, domain=whole, vocab=vocab, rng=rng)
            if text is not None and text not in seen:
                seen.add(text)
                out.append((text, kind, sentences[k]))
                made += 1
    return out


def babble(voices: list[np.ndarray], *, rng: np.random.Generator) -> np.ndarray:
    """
    Return several talkers at once: ``voices`` (mono, one rate) summed at equal RMS.

    Each starts at a random offset within the first 0.3 of the longest; the sum is as long as
    the longest talker and peaks at 0.3.
    """
    length = max(v.size for v in voices)
    out = np.zeros(length + length // 3, np.float64)
    for v in voices:
        start = int(rng.integers(0, length // 3 + 1))
        out[start:start + v.size] += v / max(float(np.sqrt(np.mean(v ** 2))), 1e-9)
    out = out[:length]
    return (out / max(float(np.abs(out).max()), 1e-9) * 0.3).astype(np.float32)


def music(duration_s: float, *, sample_rate_hz: int, rng: np.random.Generator) -> np.ndarray:
    """
    Return a cheap music-like signal: a melody of harmonic tones (4 harmonics) over a drone.

    Notes of 0.15-0.4 s on a pentatonic scale from 220 Hz, with a 10 ms fade; peak 0.3.
    """
    n = int(round(duration_s * sample_rate_hz))
    out = np.zeros(n, np.float64)
    t = np.arange(n) / sample_rate_hz
    out += 0.3 * np.sin(2 * np.pi * 110.0 * t)
    start = 0
    fade = int(0.01 * sample_rate_hz)
    while start < n:
        length = int(rng.uniform(0.15, 0.4) * sample_rate_hz)
        f0 = 220.0 * 2 ** (int(rng.choice([0, 2, 4, 7, 9, 12])) / 12)
        tt = np.arange(min(length, n - start)) / sample_rate_hz
        note = sum(np.sin(2 * np.pi * f0 * h * tt) / h for h in range(1, 5))
        ramp = np.minimum(1.0, np.minimum(np.arange(tt.size), tt.size - 1 - np.arange(tt.size))
                          / max(fade, 1))
        out[start:start + tt.size] += note * ramp
        start += length
    return (out / max(float(np.abs(out).max()), 1e-9) * 0.3).astype(np.float32)
