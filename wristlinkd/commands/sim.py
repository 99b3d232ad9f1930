"""``wristlinkd sim``: run the built-in quadrotor simulator as a MAVLink peer."""

from __future__ import annotations

import argparse
import asyncio
import logging
import math

from wristlinkd.commands._common import fail
from wristlinkd.core.errors import ExitCode

HELP = "run the built-in quadrotor simulator as a MAVLink peer"
DESCRIPTION = """\
A quadrotor that speaks MAVLink like ArduPilot or PX4 SITL, in its own
process. It prints `wristlinkd sim ready: ... mavlink=URL ...` with the
ports it actually bound (so port 0 works), then one status line per second,
and stops cleanly on SIGINT / SIGTERM.

defaults as the real SITLs: ArduPilot listens on tcpin://127.0.0.1:5760 and
boots when the first client connects; PX4 sends to udpout://127.0.0.1:14540.
ArduPilot refuses GUIDED and arming until its EKF uses GPS, about 42 s after
boot (--ready-delay); PX4 refuses arming for about 8 s.

The control socket (--control HOST:PORT) takes one command per line:
status, drop FRACTION [in|out|both], delay FRACTION SECONDS [in|out|both],
silent SECONDS, deny-next [RESULT], reboot, param NAME VALUE, speedup N.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    parser.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="which flight stack to impersonate (default ardupilot)",
    )
    parser.add_argument(
        "--mavlink",
        metavar="URL",
        help="MAVLink endpoint (default: the SITL's, see above)",
    )
    parser.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        metavar="N",
        help="simulated seconds per wall second, up to 50 (default 1)",
    )
    parser.add_argument(
        "--ready-delay",
        type=float,
        metavar="S",
        help="seconds until the position estimate (ArduPilot, 42) or the "
        "pre-arm check (PX4, 8) is ready",
    )
    parser.add_argument(
        "--boot-delay",
        type=float,
        metavar="S",
        help="seconds of silence before the first heartbeat (1.5 / 1.35)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seeds wind, noise, faults")
    parser.add_argument("--sysid", type=int, default=1, help="MAVLink system id")
    parser.add_argument(
        "--home",
        metavar="LAT,LON,ALT",
        help="home in degrees and metres AMSL (default: the SITL's)",
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a firmware parameter, e.g. GUID_TIMEOUT=1 (repeatable)",
    )
    parser.add_argument(
        "--wind",
        metavar="NORTH,EAST",
        help="steady wind in m/s toward north and east",
    )
    parser.add_argument(
        "--gust", type=float, default=0.0, metavar="M_S", help="gust strength"
    )
    parser.add_argument(
        "--noise",
        action="store_true",
        help="add sensor noise (5 cm position, 5 cm/s velocity, 0.3 deg)",
    )
    parser.add_argument(
        "--control",
        metavar="HOST:PORT",
        help="listen for control commands (port 0: any free port)",
    )
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key (32 raw bytes or 64 hex digits); "
        "unsigned input is then rejected",
    )
    parser.add_argument(
        "--drop",
        type=float,
        default=0.0,
        metavar="FRACTION",
        help="drop this share of messages both ways",
    )
    parser.add_argument(
        "--delay",
        type=float,
        default=0.0,
        metavar="S",
        help="delay --delay-fraction of messages by S seconds",
    )
    parser.add_argument("--delay-fraction", type=float, default=1.0, metavar="FRACTION")
    parser.add_argument(
        "--status-interval",
        type=float,
        default=1.0,
        metavar="S",
        help="seconds between status lines (0: none)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG")


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{what} must be {n} comma-separated numbers") from None
    if len(values) != n or not all(map(math.isfinite, values)):
        raise ValueError(f"{what} must be {n} comma-separated numbers")
    return values


def _read_key(path: str) -> bytes:
    """Read 32 raw bytes or 64 hex digits (the vehicle link's key format).

    Raises:
        ValueError: unreadable or malformed.
    """
    try:
        with open(path, "rb") as f:
            data = f.read(1024)
    except OSError as e:
        raise ValueError(f"cannot read signing key {path}: {e.strerror}") from None
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return data
    raise ValueError(f"signing key {path} must hold 32 raw bytes or 64 hex digits")


def run(args: argparse.Namespace) -> int:
    """Run the simulator until SIGINT / SIGTERM."""
    from wristlinkd.adapters.vehicle.transport import TransportUnavailable
    from wristlinkd.core.endpoints import parse_endpoint, parse_host_port
    from wristlinkd.sim import (
        Autopilot,
        AutopilotSettings,
        make_autopilot,
        make_vehicle,
    )
    from wristlinkd.sim.peer import DEFAULT_ENDPOINTS, Faults, SimOptions, run_peer
    from wristlinkd.sim.physics import Environment

    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    flavour = Autopilot(args.autopilot)
    try:
        endpoint = parse_endpoint(args.mavlink or DEFAULT_ENDPOINTS[flavour])
        control = (
            parse_host_port(args.control, allow_port_zero=True)
            if args.control
            else None
        )
        home = None
        if args.home:
            lat, lon, alt = _floats(args.home, 3, "--home")
            home = (lat, lon, alt)
        params: dict[str, float] = {}
        for item in args.param:
            name, eq, value = item.partition("=")
            if not eq:
                raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
            params[name.strip().upper()] = float(value)
        wind = _floats(args.wind, 2, "--wind") if args.wind else (0.0, 0.0)
        noise = args.noise
        environment = Environment(
            wind_north_m_s=wind[0],
            wind_east_m_s=wind[1],
            gust_m_s=args.gust,
            position_noise_m=0.05 if noise else 0.0,
            velocity_noise_m_s=0.05 if noise else 0.0,
            attitude_noise_rad=math.radians(0.3) if noise else 0.0,
            seed=args.seed,
        )
        for name, value in (
            ("--drop", args.drop),
            ("--delay-fraction", args.delay_fraction),
        ):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in 0..1")
        for name, value in (
            ("--delay", args.delay),
            ("--gust", args.gust),
            ("--status-interval", args.status_interval),
            ("--ready-delay", args.ready_delay or 0.0),
            ("--boot-delay", args.boot_delay or 0.0),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a number >= 0")
        faults = Faults(drop_in=args.drop, drop_out=args.drop)
        if args.delay > 0:
            faults.set_delay(args.delay_fraction, args.delay, "both")
        key = _read_key(args.signing_key) if args.signing_key else None
        options = SimOptions(
            autopilot=flavour,
            endpoint=endpoint,
            speedup=args.speedup,
            seed=args.seed,
            ready_delay_s=args.ready_delay,
            boot_delay_s=args.boot_delay,
            system_id=args.sysid,
            home=home,
            params=params,
            environment=environment,
            control=control,
            signing_key=key,
            faults=faults,
            status_interval_s=args.status_interval,
        )
        # Check the parameter names now, not after the first client connects.
        make_autopilot(
            AutopilotSettings(flavour, params=params), make_vehicle(flavour), 0.0
        )
    except ValueError as e:
        return fail(str(e), "see `wristlinkd sim --help`", ExitCode.USAGE)
    try:
        asyncio.run(run_peer(options, out=_print))
    except TransportUnavailable as e:
        return fail(
            str(e), "is another simulator or SITL using the port?", ExitCode.UNAVAILABLE
        )
    return int(ExitCode.OK)


def _print(line: str) -> None:
    print(line, flush=True)
