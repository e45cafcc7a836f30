"""Domain sentence files as docs/interfaces.md defines them."""

from binaural_ssl.domain import default_domain_path, load_domain, normalize_sentence
from binaural_ssl.errors import DataFormatError
import pytest


def test_default_domain_has_the_corpus():
    sentences = load_domain()
    assert default_domain_path().name == 'domain_sentences.txt'
    assert 150 <= len(sentences) <= 250
    assert 'bring me the red cup' in sentences


def test_comments_blanks_and_case_are_ignored(tmp_path):
    path = tmp_path / 'd.txt'
    path.write_text('# a comment\n\nHello,  Robot!\nhello robot\nturn left\n', encoding='utf-8')
    assert load_domain(path) == ['hello robot', 'turn left']


@pytest.mark.parametrize('content, match', [
    (b'', 'no sentences'),
    (b'# only a comment\n\n', 'no sentences'),
    (b'caf\xe9 au lait\n', 'not UTF-8'),
])
def test_bad_domain_files(tmp_path, content, match):
    path = tmp_path / 'bad.txt'
    path.write_bytes(content)
    with pytest.raises(DataFormatError, match=match):
        load_domain(path)


def test_missing_domain_file(tmp_path):
    with pytest.raises(DataFormatError, match='no such domain file'):
        load_domain(tmp_path / 'nope.txt')


def test_normalize_keeps_apostrophes():
    assert normalize_sentence("  What's ON the TABLE? ") == "what's on the table"


def test_a_jsgf_grammar_is_refused_in_one_line(repo_root, tmp_path):
    """config/domain.jsgf given as a domain file is refused, not read as sentences."""
    with pytest.raises(DataFormatError, match=r'domain\.jsgf: a JSGF grammar, not a list of '
                                              'sentences'):
        load_domain(repo_root / 'config' / 'domain.jsgf')


def test_unicode_lines_are_normalised_kept_apart_or_refused_by_line():
    """NFKC + case-fold; accents kept (never merged with the bare word); CJK refused in a line."""
    from binaural_ssl.domain import parse_domain

    assert parse_domain('Café au lait\ncaf\nCAFÉ AU LAIT\nIt’s the ﬁrst\nStraße\n') == [
        'café au lait', 'caf', "it's the first", 'strasse']
    with pytest.raises(DataFormatError, match=r"^d.txt: line 2: '猫が好き' has letters the "
                                              r'recognizers cannot pronounce'):
        parse_domain('turn left\n猫が好き\n', source='d.txt')


def test_accented_words_are_pronounced_as_their_letters():
    """DOCKS phonemes fold accents: café and cafe have one pronunciation."""
    from binaural_ssl.speech.phonemes import default_dictionary

    dictionary = default_dictionary()
    assert dictionary.encode('café') == dictionary.encode('cafe') != ''
