"""
Read rosbag2 bags (any rosbags-readable bag: mcap or sqlite3, metadata versions 4-9).

Every failure a user can cause (no such path, a directory without ``metadata.yaml``, a random
file, a truncated storage file, a message type outside ROS 2 Jazzy's interfaces) is raised as
one ``DataFormatError`` line, never a traceback from the storage library.
"""

from collections import Counter
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator

from binaural_ssl.bag.topics import jazzy_typestore
from binaural_ssl.errors import AuditionError, DataFormatError
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml

STORAGE_SUFFIXES = ('.mcap', '.db3')
# rosbag2 writes a few kB of metadata.yaml; a larger one than this is refused before it is
# parsed (`bag info` took 26 s on 16 MB, 1.7 s on a value just under this bound), and so is
# nesting deeper than rosbag2's (about 6 levels), which overflowed PyYAML's recursive composer.
MAX_METADATA_BYTES = 1 << 20
MAX_METADATA_DEPTH = 32


def _one_line(exc: BaseException) -> str:
    """Return an exception's message on one line."""
    text = ' '.join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + '...'


def _check_path(path: Path) -> None:
    """Raise ``DataFormatError`` unless ``path`` looks like a rosbag2."""
    if not path.exists():
        raise DataFormatError(f'no bag at {path}: no such file or directory')
    if path.is_dir():
        meta_path = path / 'metadata.yaml'
        if not meta_path.is_file():
            raise DataFormatError(
                f'{path} is not a rosbag2: no metadata.yaml in it (an interrupted recording '
                f'can be repaired with `ros2 bag reindex`)')
        if meta_path.stat().st_size > MAX_METADATA_BYTES:
            raise DataFormatError(
                f'{meta_path} is not rosbag2 metadata: {meta_path.stat().st_size} bytes, more '
                f'than the {MAX_METADATA_BYTES} a rosbag2 writes')
        for storage in path.iterdir():
            if storage.suffix in STORAGE_SUFFIXES and not storage.is_file():
                raise DataFormatError(f'{storage} is not a regular file (a FIFO or a device?): '
                                      'not a rosbag2 storage file')
    elif path.suffix not in STORAGE_SUFFIXES:
        raise DataFormatError(
            f'{path} is not a rosbag2: expected a bag directory with metadata.yaml, or a '
            f'.mcap/.db3 storage file')
    elif not path.is_file():     # reading a FIFO named *.mcap would block forever
        raise DataFormatError(f'{path} is not a regular file (a FIFO or a device?): not a '
                              'rosbag2 storage file')


@contextmanager
def open_bag(path: str | Path) -> Iterator[Reader]:
    """
    Open a bag with rosbags and yield the open ``Reader``.

    Errors while opening or reading inside the ``with`` block become ``DataFormatError``.
    """
    path = Path(path)
    _check_path(path)
    _metadata_yaml(path)     # bounded (depth, aliases) before rosbags parses it unbounded
    try:
        reader = Reader(path)
        reader.open()
    except AuditionError:
        raise
    except Exception as exc:  # rosbags, sqlite3, struct, yaml, zstd: all mean "cannot read"
        raise DataFormatError(
            f'cannot read bag {path} (damaged, truncated or not a rosbag2): {_one_line(exc)}'
        ) from None
    try:
        yield reader
    except AuditionError:
        raise
    except Exception as exc:
        raise DataFormatError(
            f'bag {path} is damaged or truncated: {_one_line(exc)}') from None
    finally:
        try:
            reader.close()
        except Exception:  # closing a damaged file must not hide the first error
            pass


def _select(reader: Reader, topics: Iterable[str] | None) -> list:
    """Return the connections of ``topics`` (all when None); unknown names are an error."""
    if topics is None:
        return list(reader.connections)
    wanted = list(topics)
    present = {c.topic for c in reader.connections}
    missing = [t for t in wanted if t not in present]
    if missing:
        raise DataFormatError(
            f'topic(s) {", ".join(missing)} not in the bag (it has {", ".join(sorted(present))})')
    return [c for c in reader.connections if c.topic in wanted]


def check_types(connections, typestore=None) -> None:
    """Raise ``DataFormatError`` naming every type that is not a ROS 2 Jazzy interface."""
    typestore = typestore or jazzy_typestore()
    unknown = sorted({f'{c.topic} ({c.msgtype})' for c in connections
                      if c.msgtype not in typestore.types})
    if unknown:
        raise DataFormatError(
            f'unknown message type(s), not in ROS 2 Jazzy interfaces: {", ".join(unknown)}; '
            f'leave them out with --topics')


def read_raw(path: str | Path, *, topics: Iterable[str] | None = None
             ) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield ``(topic, msgtype, stamp_ns, cdr_bytes)`` in bag-time order."""
    with open_bag(path) as reader:
        conns = _select(reader, topics)
        for conn, stamp, data in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, stamp, bytes(data)


def _with_bag_types(path: str | Path, connections):
    """
    Return Jazzy's typestore plus the types ``connections`` use that the bag itself defines.

    rosbag2 stores each topic's type definition (its ``.msg`` text and those it uses), so a
    driver's own messages (audio_common's) read without their package installed.
    """
    own = [c for c in connections if c.msgtype not in jazzy_typestore().types
           and c.msgdef.format == MessageDefinitionFormat.MSG]
    if not own:
        return jazzy_typestore()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for conn in own:
        try:
            types = get_types_from_msg(conn.msgdef.data, conn.msgtype)
            typestore.register({name: value for name, value in types.items()
                                if name not in typestore.types})
        except Exception as exc:  # rosbags' parser and code generator: a bad definition
            raise DataFormatError(f'bag {path}: the definition of {conn.msgtype} it holds does '
                                  f'not parse: {_one_line(exc)}') from None
    return typestore


def read_bag(path: str | Path, *, topics: Iterable[str] | None = None,
             bag_types: bool = False) -> Iterator[tuple[str, int, Any]]:
    """
    Yield ``(topic, stamp_ns, msg)`` in bag-time order, deserialized with rosbags.

    ``msg`` is a rosbags message dataclass (same field names as the ROS message; arrays of
    numbers are numpy arrays). Raises ``DataFormatError`` for types outside ROS 2 Jazzy, or
    with ``bag_types`` for those the bag does not define either.
    """
    with open_bag(path) as reader:
        conns = _select(reader, topics)
        typestore = _with_bag_types(path, conns) if bag_types else jazzy_typestore()
        check_types(conns, typestore)
        for conn, stamp, data in reader.messages(connections=conns):
            yield conn.topic, stamp, typestore.deserialize_cdr(data, conn.msgtype)


class _NoAliasLoader(yaml.SafeLoader):
    """
    ``yaml.safe_load`` without aliases and nesting at most ``MAX_METADATA_DEPTH`` deep.

    rosbag2 never writes aliases, and a billion laughs in ``custom_data`` would expand to
    gigabytes when printed; nesting 50,000 deep overflowed the stack (a RecursionError).
    """

    _depth = 0

    def compose_node(self, parent, index):
        """Refuse an alias (``*name``) before it is resolved, and too deep a nesting."""
        if self.check_event(yaml.AliasEvent):
            raise yaml.YAMLError('YAML aliases (*name) are not allowed in rosbag2 metadata')
        if self._depth >= MAX_METADATA_DEPTH:
            raise yaml.YAMLError(f'nested deeper than {MAX_METADATA_DEPTH} levels (rosbag2 '
                                 'writes about 6)')
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _metadata_yaml(path: Path) -> dict:
    """Return the ``rosbag2_bagfile_information`` mapping of a bag directory ({} if none)."""
    meta_path = path / 'metadata.yaml' if path.is_dir() else None
    if meta_path is None:
        return {}
    try:
        info = yaml.load(meta_path.read_text(encoding='utf-8'), Loader=_NoAliasLoader)
        return dict(info['rosbag2_bagfile_information'])
    except (yaml.YAMLError, KeyError, TypeError, ValueError, UnicodeDecodeError) as exc:
        raise DataFormatError(f'{meta_path} is not rosbag2 metadata: {_one_line(exc)}') from None


def _qos_text(profiles) -> str:
    """Summarise offered QoS profiles as e.g. ``best_effort/volatile/keep_last 5``."""
    if not profiles:
        return '-'
    parts = []
    for p in profiles:
        parts.append(f'{p.reliability.name.lower()}/{p.durability.name.lower()}/'
                     f'{p.history.name.lower()} {p.depth}')
    return ', '.join(sorted(set(parts)))


def bag_info(path: str | Path, *, verify: bool = True) -> dict:
    """
    Summarise a bag.

    Parameters
    ----------
    path
        Bag directory (or a single .mcap/.db3 file).
    verify
        Read every message and check the counts against the metadata (detects truncation).

    Returns
    -------
    dict
        ``path, storage, version, ros_distro, start_ns, end_ns, duration_s, message_count,
        size_bytes, custom_data, topics`` where ``topics`` is a list of dicts ``name, type,
        count, type_hash, qos, known_type``.

    """
    path = Path(path)
    _check_path(path)
    meta = _metadata_yaml(path)
    typestore = jazzy_typestore()
    with open_bag(path) as reader:
        topics = []
        for name, info in sorted(reader.topics.items()):
            conns = info.connections
            topics.append({
                'name': name,
                'type': info.msgtype,
                'count': info.msgcount,
                'type_hash': next((c.digest for c in conns if c.digest), ''),
                'qos': _qos_text([q for c in conns
                                  for q in getattr(c.ext, 'offered_qos_profiles', [])]),
                'known_type': info.msgtype in typestore.types,
            })
        count = reader.message_count
        start_ns = reader.start_time if count else 0
        end_ns = reader.end_time if count else 0
        if verify:
            seen = Counter(conn.topic for conn, _, _ in reader.messages(
                connections=reader.connections))
            for topic in topics:
                if seen[topic['name']] != topic['count']:
                    raise DataFormatError(
                        f'bag {path} is truncated or damaged: {topic["name"]} holds '
                        f'{seen[topic["name"]]} messages, its metadata says {topic["count"]}')
    files = [p for p in (path.iterdir() if path.is_dir() else [path]) if p.is_file()]
    storage = meta.get('storage_identifier') or (
        'mcap' if any(p.suffix == '.mcap' for p in files) else 'sqlite3')
    return {
        'path': str(path),
        'storage': storage,
        'version': meta.get('version'),
        'ros_distro': meta.get('ros_distro'),
        'start_ns': start_ns,
        'end_ns': end_ns,
        'duration_s': max(0, end_ns - start_ns) / 1e9,
        'message_count': count,
        'size_bytes': sum(p.stat().st_size for p in files),
        'custom_data': dict(meta.get('custom_data') or {}),
        'topics': topics,
    }


def format_info(info: dict) -> str:
    """Return a ``ros2 bag info``-like text summary of ``bag_info``'s result."""
    lines = [
        f'Files:             {info["path"]}',
        f'Bag size:          {info["size_bytes"] / 1024:.1f} KiB',
        f'Storage id:        {info["storage"]} (metadata version {info["version"]})',
        f'Duration:          {info["duration_s"]:.3f} s',
        f'Start (ns):        {info["start_ns"]}',
        f'Messages:          {info["message_count"]}',
    ]
    for key, value in sorted(info['custom_data'].items()):
        lines.append(f'Custom data:       {key} = {value}')
    width = max([len(t['name']) for t in info['topics']] + [5])
    lines.append('Topics:')
    for t in info['topics']:
        flag = '' if t['known_type'] else '  [type not in ROS 2 Jazzy]'
        lines.append(f'  {t["name"]:<{width}}  {t["type"]}  count {t["count"]}  '
                     f'qos {t["qos"]}{flag}')
    return '\n'.join(lines)
