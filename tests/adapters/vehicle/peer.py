"""A scripted MAVLink autopilot for the vehicle-link contract tests.

Run as its own process (``python -m tests.adapters.vehicle.peer``). It uses
pymavlink and the standard library only - nothing from wristlinkd - so what
it checks is checked independently of the code under test. It behaves as
FIRMWARE-NOTES.md says ArduCopter or PX4 SITL behave (readiness, mode
numbers, refusals, GUIDED take-off aborted by a velocity setpoint, FLIP only
from ALT_HOLD, RC overrides only from the GCS system id, PX4 offboard loss),
with simple kinematics, and records every raw frame it receives.

Control: JSON lines on stdin, replies as JSON lines on stdout. The first
line out is ``{"event": "listening", "port": N}``.

* ``{"op": "dump"}`` -> ``{"frames": [[monotonic_s, hex], ...]}``, every
  frame received (signed or not, before any check);
* ``{"op": "state"}`` -> mode, armed, height, velocity, RC channels...;
* ``{"op": "set", ...}``: ``ready``, ``heartbeats`` (bool), ``deny``
  ({command id: MAV_RESULT}), ``drop`` ([command ids never acked]),
  ``ignore_setpoints`` (bool: hold while echoing zero, a silent stop),
  ``mode`` (a custom_mode, as if the pilot switched modes);
* ``{"op": "statustext", "text": ...}``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

COPTER_STABILIZE, COPTER_ALT_HOLD, COPTER_GUIDED = 0, 2, 4
COPTER_LOITER, COPTER_LAND, COPTER_FLIP = 5, 9, 14
PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16
PX4_TAKEOFF = (4 << 16) | (2 << 24)
PX4_LOITER = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)
ON_GROUND, IN_AIR = 1, 2
HOME_AMSL_M = 488.0
TICK_S = 0.02


class Peer:
    """The simulated autopilot and its recorder."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.px4 = args.autopilot == "px4"
        self.speed = args.speed
        self.codec = mav.MAVLink(None, srcSystem=args.sysid, srcComponent=1)
        self.codec.robust_parsing = True
        self.key = bytes.fromhex(args.sign_key) if args.sign_key else None
        if self.key:
            self.codec.signing.secret_key = self.key
            self.codec.signing.sign_outgoing = True
            self.codec.signing.link_id = 0
            self.codec.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            # A telemetry port of a signing ArduPilot: unsigned traffic is
            # dropped, except RADIO_STATUS (GCS_Signing.cpp).
            self.codec.signing.allow_unsigned_callback = lambda _m, msg_id: (
                args.accept_unsigned or msg_id == 109
            )
        self.started = time.monotonic()
        self.frames: list[tuple[float, str]] = []
        self.rejected = 0
        self.send_fn: Any = None
        # Vehicle state.
        self.mode = PX4_LOITER if self.px4 else COPTER_STABILIZE
        self.armed = False
        self.ready = args.ready_after_s <= 0
        self.north = self.east = 0.0
        self.height = 0.0
        self.yaw = 0.0
        self.vel = (0.0, 0.0, 0.0)  # NED
        self.body_cmd = (0.0, 0.0, 0.0, 0.0)  # body NED + yaw rate
        self.last_setpoint_s = -math.inf
        self.setpoint_ok = False
        self.takeoff_target: float | None = None
        self.flip_until: float | None = None
        self.flip_dir = ""
        self.flips: list[str] = []
        self.touchdown_s: float | None = None
        self.armed_s = -math.inf
        self.flew = False
        self.rc = [0] * 8
        self.rc_time = -math.inf
        self.heartbeats = True
        self.deny: dict[int, int] = {}
        self.drop: set[int] = set()
        self.ignore_setpoints = False
        self.params = {"MIS_TAKEOFF_ALT": 2.5}
        self.intervals: dict[int, float] = {}
        self.defaults = {0: 1.0 * args.hb_hz, 1: 2.0, 30: 10.0, 32: 4.0, 33: 4.0}
        self.defaults.update({85: 4.0, 245: 1.0, 242: 0.2})
        if not self.px4:
            self.defaults[193] = 2.0
        self.next_due: dict[int, float] = {}
        self.seen_set_interval: list[tuple[int, float]] = []

    # -- output ---------------------------------------------------------------

    def send(self, msg: Any) -> None:
        if self.send_fn is None:
            return
        if self.key:
            self.codec.signing.timestamp = max(
                self.codec.signing.timestamp,
                int((time.time() - 1420070400) * 1e5),
            )
        data = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256
        self.send_fn(data)

    def statustext(self, text: str, severity: int = 4) -> None:
        self.send(self.codec.statustext_encode(severity, text.encode()))

    def ack(self, command: int, result: int) -> None:
        self.send(self.codec.command_ack_encode(command, result))

    # -- input ----------------------------------------------------------------

    def receive(self, data: bytes) -> None:
        now = time.monotonic()
        # Record raw frames as they arrived, before the signature check.
        raw = mav.MAVLink(None)
        raw.robust_parsing = True
        for m in raw.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                self.frames.append((now, bytes(m.get_msgbuf()).hex()))
        for m in self.codec.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                self.rejected += 1
                continue
            self.handle(m, now)

    def handle(self, m: Any, now: float) -> None:
        kind = m.get_type()
        target = getattr(m, "target_system", None)
        if target not in (None, 0, self.args.sysid):
            return
        if kind == "COMMAND_LONG":
            self.command(m, now)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoint(m, now)
        elif kind == "RC_CHANNELS_OVERRIDE":
            # ArduPilot takes RC overrides from its GCS only (sysid_is_gcs).
            if m.get_srcSystem() == self.args.gcs_sysid:
                values = [getattr(m, f"chan{i}_raw") for i in range(1, 9)]
                for i, v in enumerate(values):
                    if v != 65535:
                        self.rc[i] = v
                self.rc_time = now
        elif kind == "PARAM_SET":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            self.params[name] = m.param_value
            self.param_value(name)
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            if name in self.params:
                self.param_value(name)

    def param_value(self, name: str) -> None:
        names = sorted(self.params)
        self.send(
            self.codec.param_value_encode(
                name.encode(), self.params[name], 9, len(names), names.index(name)
            )
        )

    def setpoint(self, m: Any, now: float) -> None:
        frame_ok = m.coordinate_frame in (1, 7, 8, 9)
        # Velocity + yaw rate, nothing else ignored wrongly: 1479 (ArduCopter
        # stops silently on 1511 or frame 12).
        self.setpoint_ok = frame_ok and (m.type_mask & 0b111000) == 0
        if self.setpoint_ok and not self.ignore_setpoints:
            self.body_cmd = (m.vx, m.vy, m.vz, m.yaw_rate)
        else:
            self.body_cmd = (0.0, 0.0, 0.0, 0.0)
        self.last_setpoint_s = now
        if not self.px4 and self.mode == COPTER_GUIDED and self.takeoff_target:
            # mode_guided.cpp: a velocity target replaces the take-off.
            self.takeoff_target = None

    def command(self, m: Any, now: float) -> None:
        cmd = m.command
        if cmd in self.drop:
            return
        if cmd in self.deny:
            self.ack(cmd, self.deny[cmd])
            return
        p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        result = 3
        if cmd == 176:
            result = self.set_mode(p)
        elif cmd == 400:
            result = self.arm(p[0] == 1.0, now)
        elif cmd == 22:
            result = self.takeoff(p[6])
        elif cmd == 21 and self.px4:  # MAV_CMD_NAV_LAND: AUTO.LAND where it is
            result = self.set_mode([1, 4, 6])
        elif cmd == 511:
            msg_id, interval_us = int(p[0]), p[1]
            self.seen_set_interval.append((msg_id, interval_us))
            if self.px4 and msg_id == 0:
                result = 4
            else:
                self.intervals[msg_id] = (
                    0.0 if interval_us < 0 else 1e6 / max(interval_us, 1e4)
                )
                result = 0
        elif cmd == 512 and int(p[0]) == 148:
            result = 0
            self.ack(cmd, result)
            self.autopilot_version()
            return
        self.ack(cmd, result)

    def set_mode(self, p: list[float]) -> int:
        if self.px4:
            custom = (int(p[1]) << 16) | (int(p[2]) << 24)
            if custom not in (PX4_OFFBOARD, PX4_LOITER, PX4_LAND, PX4_POSCTL):
                return 4
            if custom == PX4_LAND and self.height <= 0:
                return 4
            self.mode = custom
            if custom != PX4_TAKEOFF:
                self.takeoff_target = None
            return 0
        mode = int(p[1])
        if mode == COPTER_GUIDED and not self.ready:
            return 4
        if mode == COPTER_FLIP:
            flying = self.armed and self.height > 0.2
            if self.mode not in (0, 1, COPTER_ALT_HOLD) or not flying:
                self.statustext("Mode change to FLIP failed: init failed")
                return 4
            self.flip_dir = "left" if 0 < self.rc[0] < 1500 else "right"
            self.flip_until = time.monotonic() + 1.23 / self.speed
        self.mode = mode
        self.takeoff_target = None
        return 0

    def arm(self, arm: bool, now: float) -> int:
        if not arm:
            self.armed = False
            return 0
        if not self.ready:
            if not self.px4:
                self.statustext("Arm: Need Position Estimate")
                return 4
            return 1
        if self.px4 and self.mode == PX4_OFFBOARD and now - self.last_setpoint_s > 0.5:
            return 1
        self.armed = True
        self.armed_s = now
        self.flew = False
        self.touchdown_s = None
        return 0

    def takeoff(self, alt: float) -> int:
        if not self.armed or self.height > 0.2:
            return 4
        if self.px4:
            rel = self.params["MIS_TAKEOFF_ALT"]
            if math.isfinite(alt):
                rel = alt - HOME_AMSL_M
            self.takeoff_target = rel
            self.mode = PX4_TAKEOFF
            return 0
        if self.mode != COPTER_GUIDED:
            return 4
        self.takeoff_target = alt
        return 0

    def autopilot_version(self) -> None:
        caps = 0xFFFF
        self.send(
            self.codec.autopilot_version_encode(
                caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0, [0] * 18
            )
        )

    # -- the vehicle ----------------------------------------------------------

    def step(self, now: float, dt: float) -> None:
        if not self.ready and now - self.started >= self.args.ready_after_s > 0:
            self.ready = True
        vn = ve = vd = 0.0
        yaw_rate = 0.0
        climb = 2.5 * self.speed
        flying = self.armed and (self.height > 0.05 or self.takeoff_target is not None)
        guided = self.mode == (PX4_OFFBOARD if self.px4 else COPTER_GUIDED)
        stale = now - self.last_setpoint_s > (1.0 if self.px4 else 3.0)
        if self.px4 and self.mode == PX4_OFFBOARD and stale and flying:
            self.statustext("Failsafe activated")
            self.mode = PX4_POSCTL
        if self.takeoff_target is not None:
            vd = -min(
                climb, max(0.0, self.takeoff_target - self.height) / max(dt, 1e-3)
            )
            if self.height >= self.takeoff_target:
                vd = 0.0
                self.height = self.takeoff_target
                if self.px4:
                    self.mode = PX4_LOITER
                    self.takeoff_target = None
        elif guided and flying and not stale:
            bx, by, bz, yaw_rate = self.body_cmd
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            vn, ve, vd = bx * c - by * s, bx * s + by * c, bz
        elif self.mode in (COPTER_LAND, PX4_LAND, PX4_POSCTL) and flying:
            vd = climb
        elif self.mode == COPTER_ALT_HOLD and flying:
            throttle = self.rc[2] if now - self.rc_time < 3.0 else 1000
            vd = 0.0 if 1400 <= throttle <= 1600 else 1.0
        elif self.mode == COPTER_FLIP and self.flip_until is not None:
            vd = 3.9 / (1.23 / self.speed)
            if now >= self.flip_until:
                self.flips.append(self.flip_dir)
                self.flip_until = None
                self.mode = COPTER_ALT_HOLD
        self.vel = (vn, ve, vd)
        self.north += vn * dt
        self.east += ve * dt
        self.height = max(0.0, self.height - vd * dt)
        if vd > 0 and self.height < 0.05:
            self.height = 0.0  # touchdown (below this it no longer counts as flying)
        self.yaw = math.remainder(self.yaw + yaw_rate * dt, math.tau)
        if self.height > 0.5:
            self.flew = True
        if self.armed and self.height <= 0.0 and self.takeoff_target is None:
            if self.touchdown_s is None:
                self.touchdown_s = now
            # Disarm after touchdown, or 10 s after arming without a flight.
            delay = self.args.disarm_after_s if self.flew else 10.0
            if now - self.touchdown_s >= delay / self.speed:
                self.armed = False
        else:
            self.touchdown_s = None
        self.telemetry(now)

    def rate(self, msg_id: int) -> float:
        return float(self.intervals.get(msg_id, self.defaults.get(msg_id, 0.0)))

    def due(self, msg_id: int, now: float) -> bool:
        hz = self.rate(msg_id)
        if hz <= 0:
            return False
        if now >= self.next_due.get(msg_id, 0.0):
            self.next_due[msg_id] = now + 1.0 / hz
            return True
        return False

    def telemetry(self, now: float) -> None:
        c = self.codec
        boot_ms = int((now - self.started) * 1000)
        if self.heartbeats and self.due(0, now):
            base = 1 | (128 if self.armed else 0)
            self.send(c.heartbeat_encode(2, 12 if self.px4 else 3, base, self.mode, 4))
        if not self.heartbeats:
            return
        if self.due(1, now):
            health = 0x10000000 if (self.px4 and self.ready) else 0
            self.send(
                c.sys_status_encode(0, 0, health, 0, 12000, -1, 87, 0, 0, 0, 0, 0, 0)
            )
        if self.due(30, now):
            self.send(c.attitude_encode(boot_ms, 0.0, 0.0, self.yaw, 0.0, 0.0, 0.0))
        if self.due(32, now):
            vn, ve, vd = self.vel
            self.send(
                c.local_position_ned_encode(
                    boot_ms, self.north, self.east, -self.height, vn, ve, vd
                )
            )
        if self.due(33, now):
            self.send(
                c.global_position_int_encode(
                    boot_ms,
                    473977420,
                    85455940,
                    int((HOME_AMSL_M + self.height) * 1000),
                    int(self.height * 1000),
                    0,
                    0,
                    0,
                    0,
                )
            )
        if self.due(245, now):
            landed = IN_AIR if self.height > 0.05 else ON_GROUND
            self.send(c.extended_sys_state_encode(0, landed))
        if not self.px4 and self.due(193, now):
            flags = 0x33F if self.ready else 0xA7
            self.send(c.ekf_status_report_encode(flags, 0, 0, 0, 0, 0))
        if self.due(85, now):
            bx, by, bz, _ = self.body_cmd if self.setpoint_ok else (0, 0, 0, 0)
            co, si = math.cos(self.yaw), math.sin(self.yaw)
            self.send(
                c.position_target_local_ned_encode(
                    boot_ms,
                    1,
                    3079,
                    0,
                    0,
                    0,
                    bx * co - by * si,
                    bx * si + by * co,
                    bz,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )

    # -- control ----------------------------------------------------------------

    def control(self, req: dict[str, Any]) -> dict[str, Any]:
        op = req.get("op")
        if op == "dump":
            return {"frames": self.frames, "rejected": self.rejected}
        if op == "state":
            return {
                "mode": self.mode,
                "armed": self.armed,
                "height": self.height,
                "body_cmd": list(self.body_cmd),
                "rc": self.rc,
                "flips": self.flips,
                "intervals": {str(k): v for k, v in self.intervals.items()},
                "set_interval": self.seen_set_interval,
                "params": self.params,
            }
        if op == "set":
            if "ready" in req:
                self.ready = bool(req["ready"])
            if "heartbeats" in req:
                self.heartbeats = bool(req["heartbeats"])
            if "heartbeat_hz" in req:  # heartbeats only: telemetry goes on
                self.defaults[0] = float(req["heartbeat_hz"])
            if "deny" in req:
                self.deny = {int(k): int(v) for k, v in req["deny"].items()}
            if "drop" in req:
                self.drop = {int(k) for k in req["drop"]}
            if "mode" in req:  # as if the pilot flipped the mode switch
                self.mode = int(req["mode"])
                self.takeoff_target = None
            if "ignore_setpoints" in req:
                self.ignore_setpoints = bool(req["ignore_setpoints"])
            return {"ok": True}
        if op == "statustext":
            self.statustext(str(req["text"]))
            return {"ok": True}
        return {"error": f"unknown op {op!r}"}


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, peer: Peer, remote: tuple[str, int] | None) -> None:
        self.peer = peer
        self.remote = remote
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.remote = addr
        self.peer.receive(data)

    def error_received(self, exc: Exception) -> None:
        pass

    def send(self, data: bytes) -> None:
        if self.transport is not None and self.remote is not None:
            self.transport.sendto(data, self.remote)


async def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    p.add_argument("--tcp-listen", type=int, help="listen on 127.0.0.1:PORT (0: any)")
    p.add_argument("--udp-to", type=int, help="send datagrams to 127.0.0.1:PORT")
    p.add_argument("--udp-listen", type=int, help="bind 127.0.0.1:PORT, reply back")
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--gcs-sysid", type=int, default=255)
    p.add_argument("--hb-hz", type=float, default=1.0)
    p.add_argument("--ready-after-s", type=float, default=0.0)
    p.add_argument("--disarm-after-s", type=float, default=1.0)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--sign-key", default="")
    p.add_argument("--accept-unsigned", action="store_true")
    args = p.parse_args()
    peer = Peer(args)
    loop = asyncio.get_running_loop()
    port = 0
    server = None
    if args.tcp_listen is not None:
        writers: list[asyncio.StreamWriter] = []

        async def client(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            for old in writers:
                old.close()
            writers[:] = [w]
            peer.send_fn = w.write
            try:
                while data := await r.read(65536):
                    peer.receive(data)
            except ConnectionError:
                pass
            finally:
                if writers == [w]:
                    peer.send_fn = None

        server = await asyncio.start_server(client, "127.0.0.1", args.tcp_listen)
        port = server.sockets[0].getsockname()[1]
    else:
        remote = ("127.0.0.1", args.udp_to) if args.udp_to else None
        local = ("127.0.0.1", args.udp_listen or 0)
        transport, proto = await loop.create_datagram_endpoint(
            lambda: _Udp(peer, remote), local_addr=local
        )
        port = transport.get_extra_info("sockname")[1]
        peer.send_fn = proto.send
    print(json.dumps({"event": "listening", "port": port}), flush=True)

    async def ticker() -> None:
        last = time.monotonic()
        while True:
            await asyncio.sleep(TICK_S)
            now = time.monotonic()
            peer.step(now, min(now - last, 0.1))
            last = now

    tick = asyncio.create_task(ticker())
    reader = asyncio.StreamReader()
    await loop.connect_read_pipe(
        lambda: asyncio.StreamReaderProtocol(reader), sys.stdin
    )
    while line := await reader.readline():
        try:
            reply = peer.control(json.loads(line))
        except Exception as e:  # report, keep running
            reply = {"error": repr(e)}
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()
    tick.cancel()
    if server is not None:
        server.close()


if __name__ == "__main__":
    asyncio.run(main())
