"""The names a scene key accepts (render.method, render.mode, render.warp), filled by the registries that implement them.

The scene layer knows no implementation: the renderer's registries add a name here when a method, mode or
warp filter registers itself, so a scene accepts exactly what can render it (docs/design.md §4). The package
root installs the filler that imports those registries; a vocabulary runs it the first time it is read, so
reading a scene pays for the plugins' modules only then.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Entry:
    """One accepted name: what it is, where listings put it, and the scene keys it ignores (which warn), and why."""

    name: str
    summary: str
    position: float = 0.0
    ignores: tuple[str, ...] = ()
    ignores_because: str = ""


_fillers: list[Callable[[], None]] = []


def filled_by(filler: Callable[[], None]) -> None:
    """Run `filler` (which imports the registries, which add their names) before any vocabulary is first read."""
    _fillers.append(filler)


def _fill() -> None:
    while _fillers:
        _fillers.pop(0)()


class Vocabulary(Sequence):
    """The names of one scene key, in listing order (a tuple-like sequence of str)."""

    def __init__(self, key: str):
        self.key = key
        self._entries: dict[str, Entry] = {}

    def add(self, entry: Entry) -> None:
        """Accept entry.name for this key; a name registered twice is a programming error."""
        if entry.name in self._entries:
            raise ValueError(f"{self.key}: {entry.name!r} is registered twice")
        self._entries[entry.name] = entry

    def remove(self, name: str) -> None:
        """Stop accepting `name` (tests that register a plugin of their own take it back)."""
        del self._entries[name]

    def entry(self, name: str) -> Entry:
        _fill()
        return self._entries[name]

    def _names(self) -> tuple[str, ...]:
        _fill()
        return tuple(sorted(self._entries, key=lambda name: self._entries[name].position))

    def __getitem__(self, index):
        return self._names()[index]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        _fill()
        return name in self._entries

    def __eq__(self, other: object) -> bool:
        return tuple(self) == tuple(other) if isinstance(other, Sequence) else NotImplemented

    __hash__ = None

    def __repr__(self) -> str:
        return f"Vocabulary({self.key!r}: {', '.join(self._names())})"
