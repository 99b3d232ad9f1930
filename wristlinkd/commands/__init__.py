"""One module per ``wristlinkd`` subcommand.

Each module defines ``HELP`` (one line for ``wristlinkd --help``),
``DESCRIPTION`` (the subcommand's ``--help`` text), ``add_arguments(parser)``
and ``run(args) -> int`` (an exit code, :class:`wristlinkd.core.errors.ExitCode`).
Modules import heavy libraries inside ``run`` so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
from typing import Protocol

__all__ = ["COMMANDS", "Command"]


class Command(Protocol):
    """What :mod:`wristlinkd.cli` expects of a command module."""

    HELP: str
    DESCRIPTION: str

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


#: Subcommand name -> module, in the order ``--help`` lists them.
COMMANDS: dict[str, str] = {
    "demo": "wristlinkd.commands.demo",
    "run": "wristlinkd.commands.run",
    "sim": "wristlinkd.commands.sim",
    "check-config": "wristlinkd.commands.check_config",
    "record": "wristlinkd.commands.record",
    "enrol": "wristlinkd.commands.enrol",
    "train": "wristlinkd.commands.train",
    "evaluate": "wristlinkd.commands.evaluate",
    "stats": "wristlinkd.commands.stats",
    "replay": "wristlinkd.commands.replay",
    "bench": "wristlinkd.commands.bench",
}
