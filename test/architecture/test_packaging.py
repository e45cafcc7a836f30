"""setup.py, package.xml and the docs name the same dependencies, with keys the rosdistro has."""

from pathlib import Path

from binaural_ssl import dependencies

ROOT = Path(__file__).resolve().parents[2]


def test_setup_py_reads_the_same_ranges():
    source = (ROOT / 'setup.py').read_text()
    namespace = {'__file__': str(ROOT / 'setup.py')}
    exec(source.split('\nNODES = ')[0], namespace)
    for table in ('REQUIRED', 'LAB', 'TEST'):
        assert namespace['requirements'](table) == [
            f'{name}{spec}' for name, spec in getattr(dependencies, table).items()]


def _package_xml_keys(*tags: str) -> list[str]:
    """Return the text of package.xml's elements with these tags, in order."""
    import xml.etree.ElementTree as ElementTree

    root = ElementTree.parse(ROOT / 'package.xml').getroot()
    return [e.text.strip() for e in root if e.tag in tags]


def test_package_xml_lists_every_runtime_dependency():
    keys = set(_package_xml_keys('depend', 'exec_depend', 'buildtool_depend'))
    assert set(dependencies.ROSDEP_KEYS) == set(dependencies.REQUIRED) | set(dependencies.LAB)
    with_key = {key for key in dependencies.ROSDEP_KEYS.values() if key is not None}
    assert with_key <= keys
    comments, docs = (ROOT / 'package.xml').read_text(), (ROOT / 'docs' / 'install.md').read_text()
    ranges = {**dependencies.REQUIRED, **dependencies.LAB}
    for name, key in dependencies.ROSDEP_KEYS.items():
        if key is None:     # no key in the rosdistro: named in a comment, pip step in the docs
            assert name in comments and f"'{name}{ranges[name]}'" in docs


def test_every_package_xml_key_exists_in_the_rosdistro():
    listed = {}
    for line in (ROOT / 'test' / 'data' / 'rosdep_keys_jazzy.txt').read_text().splitlines():
        if line and not line.startswith('#'):
            key, *only = line.split()
            listed[key] = only
    keys = _package_xml_keys('depend', 'exec_depend', 'test_depend', 'build_depend',
                             'buildtool_depend')
    assert len(keys) > 20
    unknown = [key for key in keys if key not in listed]
    assert not unknown, f'not rosdep keys of Jazzy: {unknown}'
    partial = [f'{key} ({listed[key][0]} only)' for key in keys if listed[key]]
    assert not partial, f'keys that do not resolve on both noble and bookworm: {partial}'


def test_the_generic_console_names_carry_the_package_prefix():
    """
    The console scripts teleop and bag_player share a bin/ with every package (issue 36).

    Each gets the package's prefix; the old name stays one release, saying it is deprecated.
    """
    text = (ROOT / 'setup.py').read_text()
    for name in ('teleop', 'bag_player'):
        assert f"'binaural_ssl_{name}=binaural_ssl.nodes.{name}:main'" in text
        assert f"'{name}=binaural_ssl.nodes.{name}:main_by_old_name'" in text
