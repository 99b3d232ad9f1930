"""``wristlinkd check-config PATH``: validate a configuration file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from wristlinkd.config import validate_config
from wristlinkd.core.errors import ConfigIssue, ExitCode

HELP = "validate a configuration file (prints ok, or every problem)"
DESCRIPTION = """\
Validate a configuration file as `wristlinkd run` would before it opens a
socket: the schema (every invalid field by dotted path, every bad element of
a list), the rules across sections (take-off height inside the envelope, the
shipped token on a listener beyond loopback...), and what the values point
at (the recogniser's method and model file, the TLS certificate and key and
whether they match, the signing key, the recording directory).

Prints "ok" and exits 0, or lists every problem at once and exits 78
(EX_CONFIG), the code systemd's RestartPreventExitStatus= is set to: `run`
refuses the same file with the same code.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    parser.add_argument("path", metavar="PATH", help="the TOML file to check")


def run(args: argparse.Namespace) -> int:
    """Check the file; return 0 or 78."""
    from wristlinkd.daemon.preflight import resource_issues

    try:
        text = Path(args.path).read_text(encoding="utf-8")
    except OSError as e:
        issues = [ConfigIssue("(file)", f"cannot read {args.path}: {e.strerror}")]
    else:
        checked = validate_config(text)
        issues = checked.issues + resource_issues(checked.config, checked.usable)
    if issues:
        print(f"{args.path}: {len(issues)} problem(s):", file=sys.stderr)
        for issue in issues:
            print(f"  {issue.path}: {issue.reason}", file=sys.stderr)
        return int(ExitCode.CONFIG)
    print("ok")
    return int(ExitCode.OK)
