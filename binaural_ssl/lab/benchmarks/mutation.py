"""
In-memory mutants of one function, for a mutation check (``benchmark faults --mutations``).

``Mutation(target, old, new)`` names a function or method (``'package.module:Class.method'``)
and a piece of its source to replace. ``mutate`` compiles the edited source and puts it in
place of the original in this process only (on its owner and on every loaded module that
imported it by name); no file is written. ``python_command`` gives ``python -c`` that applies a
mutation (or none) and then runs a statement, so a case's command runs a mutant.
"""

from dataclasses import dataclass
import importlib
import inspect
import sys
import textwrap
from typing import Callable


@dataclass(frozen=True)
class Mutation:
    """Replace ``old`` (found exactly once) by ``new`` in the source of ``target``."""

    target: str
    old: str
    new: str

    def __str__(self) -> str:
        """Return ``target: old -> new`` on one line."""
        return f'{self.target}: {self.old!r} -> {self.new!r}'


def mutate(target: str, old: str, new: str) -> Callable[[], None]:
    """
    Compile ``target`` with ``old`` replaced by ``new`` and put it in place of the original.

    Returns a function that puts the original back.
    """
    module_name, qualname = target.split(':')
    module = importlib.import_module(module_name)
    owner = module
    *path, name = qualname.split('.')
    for part in path:
        owner = getattr(owner, part)
    original = inspect.getattr_static(owner, name)
    source = textwrap.dedent(inspect.getsource(inspect.unwrap(getattr(owner, name))))
    if source.count(old) != 1:
        raise ValueError(f'{target}: {old!r} occurs {source.count(old)} times in its source')
    # Built inside a function with a ``__class__`` argument, so that a method's zero-argument
    # ``super()`` still finds its class.
    factory = ('def __mutant__(__class__):\n' + textwrap.indent(source.replace(old, new), '    ')
               + f'\n    return {name}\n')
    scope: dict = {}
    exec(compile(factory, f'<mutant of {target}>', 'exec'), module.__dict__, scope)
    mutant = scope['__mutant__'](owner if inspect.isclass(owner) else None)
    holders = [owner]
    if owner is module:   # modules that imported it by name before now
        holders += [other for other in list(sys.modules.values())
                    if other is not module and vars(other).get(name) is original]
    for holder in holders:
        setattr(holder, name, mutant)

    def undo() -> None:
        for holder in holders:
            setattr(holder, name, original)
    return undo


def python_command(statement: str, mutation: Mutation | None = None) -> list[str]:
    """Return ``python -c`` running ``statement`` after applying ``mutation`` (if any)."""
    head = '' if mutation is None else (
        'from binaural_ssl.lab.benchmarks.mutation import mutate; '
        f'mutate({mutation.target!r}, {mutation.old!r}, {mutation.new!r}); ')
    return [sys.executable, '-c', head + statement]
