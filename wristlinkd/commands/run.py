"""``wristlinkd run --config PATH``: the daemon, as systemd starts it."""

from __future__ import annotations

import argparse
import asyncio
import os

from wristlinkd.commands._common import load_config, setup_logging
from wristlinkd.core.errors import ConfigError, ExitCode

HELP = "run the daemon (watch servers, recogniser, vehicle link)"
DESCRIPTION = """\
Run the daemon in the foreground: bind the watch listeners ([watch]), connect
the vehicle ([vehicle] url, waiting up to connect_timeout_s for its first
heartbeat), and fly what the pilot's watch says. Under systemd it sends
READY=1, STATUS= on state changes and WATCHDOG=1 while the control loop ticks.

SIGTERM or SIGINT stops it safely: zero setpoint, hold, then land or loiter
([safety] on_shutdown), watches closed with a farewell, exit 0. A second
signal skips the draining but never the zero setpoint.

exit codes: 0 clean stop, 69 a port or the vehicle unavailable, 70 internal
error or shutdown overrun, 78 bad configuration (everything check-config
lists: a missing TLS, signing-key or model file too), which systemd does not
restart.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    parser.add_argument(
        "--config",
        required=True,
        metavar="PATH",
        help="configuration file (see config.toml)",
    )
    parser.add_argument(
        "--log-level",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="override [logging] level",
    )


def run(args: argparse.Namespace) -> int:
    """Validate the config, then run the daemon until stopped."""
    from wristlinkd.daemon.preflight import resource_issues
    from wristlinkd.daemon.root import DaemonOptions, run_daemon

    config = load_config(args.config)  # ConfigError -> exit 78 in cli.main
    issues = resource_issues(config)  # what check-config checks, before a socket
    if issues:
        raise ConfigError(issues)
    environ = dict(os.environ)
    setup_logging(args.log_level or config.logging.level, environ)
    try:
        return asyncio.run(run_daemon(config, DaemonOptions(environ=environ)))
    except KeyboardInterrupt:  # a signal before the handlers were installed
        return int(ExitCode.OK)
