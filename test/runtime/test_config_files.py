"""One lookup for configuration files: the override, the checkout, pip's and colcon's share/."""

from binaural_ssl import config_files
from binaural_ssl.config_files import config_file
from binaural_ssl.domain import default_domain_path


def test_the_default_domain_is_found_where_an_installation_puts_it(tmp_path, monkeypatch):
    """No checkout: the domain comes from a colcon prefix's share/; the override wins."""
    colcon = tmp_path / 'install' / 'binaural_ssl'
    share = colcon / 'share' / 'binaural_ssl' / 'config'
    share.mkdir(parents=True)
    (share / 'domain_sentences.txt').write_text('turn left\n', encoding='utf-8')
    monkeypatch.setattr(config_files, '__file__', str(tmp_path / 'site' / 'binaural_ssl' / 'x.py'))
    monkeypatch.setattr(config_files.sys, 'prefix', str(tmp_path / 'venv'))
    monkeypatch.delenv(config_files.ENV, raising=False)
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'/opt/ros/jazzy:{colcon}')
    assert default_domain_path() == share / 'domain_sentences.txt'
    own = tmp_path / 'mine'
    own.mkdir()
    (own / 'domain_sentences.txt').write_text('go\n', encoding='utf-8')
    monkeypatch.setenv(config_files.ENV, str(own))
    assert config_file('domain_sentences.txt') == own / 'domain_sentences.txt'
    # A file found nowhere: its path in the first directory that exists (errors name it).
    assert config_file('nothing.yaml') == own / 'nothing.yaml'
