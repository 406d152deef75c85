"""The one sub-command lookup of the command line: ``blindkit NAME``, ``blindkit data ACTION``, ...

A :class:`SubCommand` names the function that runs it as ``module:function`` (imported only
when it runs, so ``--help`` stays fast and a command's imports never load for another); a
:class:`CommandGroup` is a table of sub-commands (or of further groups) with the help it
prints and the dispatch every level shares.

Example:
    >>> group = CommandGroup(
    ...     "demo", "ACTION", "action", {"show": SubCommand("blindkit.cli.plugins:main", "list")}
    ... )
    >>> print(group.usage())
    usage: demo ACTION [ARGS]
    <BLANKLINE>
    actions:
      show         list
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

__all__ = ["CommandGroup", "SubCommand"]

_HELP = ("-h", "--help")


@dataclass(frozen=True)
class SubCommand:
    """One sub-command.

    Args:
        target: ``module:function``; the function takes the remaining arguments and returns
            the exit status (``None`` counts as 0).
        help: its one-line description in the listing.
    """

    target: str
    help: str

    @property
    def available(self) -> bool:
        """Whether its module can be imported (it is listed and run only then)."""
        try:
            return importlib.util.find_spec(self.target.partition(":")[0]) is not None
        except ModuleNotFoundError:
            return False

    def run(self, argv: Sequence[str]) -> int:
        """Import the target and run it on ``argv``; returns the exit status."""
        module, _, func = self.target.partition(":")
        return int(getattr(importlib.import_module(module), func)(list(argv)) or 0)


@dataclass(frozen=True)
class CommandGroup:
    """``PROG METAVAR [ARGS]``: a table of sub-commands and the dispatch between them.

    Args:
        prog: the words that call it (``blindkit data``), the prefix of its messages.
        metavar: the placeholder of the sub-command in the usage line (``ACTION``).
        noun: what a sub-command is called in messages (``action``: "unknown action",
            "actions:").
        commands: name -> sub-command or nested group, listed in name order.
        help: its one-line description when it is itself listed in a parent group.
        width: the column the descriptions start at in the listing.
    """

    prog: str
    metavar: str
    noun: str
    commands: Mapping[str, SubCommand | CommandGroup] = field(default_factory=dict)
    help: str = ""
    width: int = 12

    @property
    def available(self) -> bool:
        """Whether any of its sub-commands is available."""
        return bool(self.names())

    def names(self) -> list[str]:
        """The available sub-commands, in the order of the table."""
        return [name for name, c in self.commands.items() if c.available]

    def find(self, name: str) -> SubCommand | CommandGroup | None:
        """The available sub-command ``name``, or ``None``."""
        command = self.commands.get(name)
        return command if command is not None and command.available else None

    def listing(self) -> list[str]:
        """One line per available sub-command (its name, then its help), in name order."""
        return [f"  {n:<{self.width}} {self.commands[n].help}" for n in sorted(self.names())]

    def usage(self) -> str:
        """The usage line and the listing."""
        head = f"usage: {self.prog} {self.metavar} [ARGS]\n\n{self.noun}s:"
        return "\n".join([head, *self.listing()])

    def run(self, argv: Sequence[str]) -> int:
        """Dispatch ``argv`` (``NAME ARGS...``); returns the exit status.

        No name or ``-h``/``--help`` prints the usage (status 0); an unknown name prints an
        ``error:`` line and the usage on stderr (status 2).
        """
        args = list(argv)
        command = self.find(args[0]) if args and args[0] not in _HELP else None
        if command is None:
            bad = bool(args) and args[0] not in _HELP
            out = sys.stderr if bad else sys.stdout
            if bad:
                print(f"{self.prog}: error: unknown {self.noun} {args[0]!r}", file=out)
            print(self.usage(), file=out)
            return 2 if bad else 0
        return command.run(args[1:])
