"""The configuration schema: TOML text -> validated :class:`Config`.

``parse_config(text)`` has no side effects: it reads no file and no
environment. Every invalid field is reported at once, by dotted path
(:class:`wristlinkd.core.errors.ConfigError`), every bad element of a list
too; a refused field takes its default so that the cross-section rules still
run on everything else (:func:`validate_config`). What the values point at
(files, modules) is checked by ``wristlinkd.daemon.preflight``. The
documented default is ``config.toml`` at the repository root; every key there
is commented.

Only this module knows the schema; it maps onto the core's plain settings
types (:meth:`Config.runner_settings`), so the core never sees pydantic
models of the configuration.
"""

from __future__ import annotations

import ipaddress
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Literal, cast

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
)

from wristlinkd.core.control import (
    HARD_MAX_ACCEL_M_S2,
    HARD_MAX_SPEED_M_S,
    HARD_MAX_VERTICAL_SPEED_M_S,
    HARD_MAX_YAW_ACCEL_RAD_S2,
    HARD_MAX_YAW_RATE_RAD_S,
    ControlSettings,
    EnvelopeSettings,
)
from wristlinkd.core.endpoints import (
    Endpoint,
    HostPort,
    parse_endpoint,
    parse_host_port,
)
from wristlinkd.core.errors import ConfigError, ConfigIssue
from wristlinkd.core.haptics import HapticSettings
from wristlinkd.core.machine import MachineSettings
from wristlinkd.core.machine_types import Gesture
from wristlinkd.core.peers import PeerPolicy
from wristlinkd.core.protocol import DecodeLimits
from wristlinkd.core.runner import (
    DEFAULT_GESTURE_MAP,
    HARD_MAX_SETPOINT_RATE_HZ,
    RunnerSettings,
    SafetySettings,
)

__all__ = ["DEFAULT_TOKEN", "Config", "Validation", "parse_config", "validate_config"]

#: The shipped token: fine on loopback, never on a listener others can reach.
DEFAULT_TOKEN = "change-me-before-flying"


def _check_host_port(text: str) -> str:
    parse_host_port(
        text, allow_port_zero=True
    )  # raises ValueError with the form expected
    return text


def _check_endpoint(text: str) -> str:
    parse_endpoint(text)
    return text


HostPortText = Annotated[str, AfterValidator(_check_host_port)]
EndpointText = Annotated[str, AfterValidator(_check_endpoint)]
Positive = Annotated[float, Field(gt=0)]
# TOML has arrays, not tuples; accept a 3-element array for a point.
PointNed = Annotated[tuple[float, float, float], Field(strict=False)]


class _Section(BaseModel):
    # validate_default: the paired-field checks must also see defaulted fields.
    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        strict=True,
        allow_inf_nan=False,
        validate_default=True,
    )


class WatchConfig(_Section):
    """``[watch]``: where watches connect, and how they authenticate."""

    websocket: HostPortText | None = "127.0.0.1:8765"
    udp: HostPortText | None = "127.0.0.1:8766"
    http: HostPortText | None = "127.0.0.1:8767"
    token: str = Field(default=DEFAULT_TOKEN, min_length=8, max_length=256)
    tls_cert_file: str = ""
    tls_key_file: str = ""
    tls_self_signed: bool = False
    # Peer policy (wristlinkd.core.peers, watch-protocol.md section 3 and 6).
    second_pilot: Literal["observer", "refuse"] = "observer"
    max_peers: Annotated[int, Field(ge=1, le=64)] = 8
    max_sample_rate_hz: Annotated[float, Field(gt=0, le=2000)] = 250.0
    sample_burst: Annotated[int, Field(ge=1, le=4096)] = 128
    max_message_rate_hz: Annotated[float, Field(gt=0, le=2000)] = 100.0
    message_burst: Annotated[int, Field(ge=1, le=4096)] = 50
    error_limit: Annotated[int, Field(ge=1, le=1000)] = 10
    error_window_s: Annotated[float, Field(gt=0, le=3600)] = 10.0
    peer_timeout_s: Annotated[float, Field(gt=0, le=600)] = 5.0
    ban_s: Annotated[float, Field(gt=0, le=3600)] = 10.0
    hello_timeout_s: Annotated[float, Field(gt=0, le=60)] = 5.0
    max_message_bytes: Annotated[int, Field(ge=1024, le=1048576)] = 65536
    max_batch_samples: Annotated[int, Field(ge=1, le=255)] = 64
    # Existing apps (watch-protocol.md section 8).
    sensorserver_url: str = ""
    sensagram: Literal[""] | HostPortText = ""
    sensagram_peers: list[str] = Field(default_factory=list, max_length=16)

    @field_validator("sensorserver_url")
    @classmethod
    def _sensorserver(cls, url: str) -> str:
        if url and not (url.startswith("ws://") or url.startswith("wss://")):
            raise ValueError("must be ws://PHONE:PORT (the phone's address in the app)")
        return url

    @field_validator("sensagram_peers")
    @classmethod
    def _peers(cls, hosts: list[str]) -> list[str]:
        bad = []
        for i, host in enumerate(hosts):
            try:
                ipaddress.ip_address(host)
            except ValueError:
                bad.append(f"[{i}] {host!r}")
        if bad:  # every one, not the first
            raise ValueError(f"not IP addresses: {', '.join(bad)}")
        return hosts

    def listeners(self) -> list[tuple[str, HostPort]]:
        """Return every enabled listener as (config key, address)."""
        found = [
            ("watch.websocket", self.websocket_address),
            ("watch.udp", self.udp_address),
            ("watch.http", self.http_address),
            ("watch.sensagram", self.sensagram_address),
        ]
        return [(key, a) for key, a in found if a is not None]

    def peer_policy(self) -> PeerPolicy:
        """Return the core's peer policy for every watch server."""
        return PeerPolicy(
            token=self.token,
            second_pilot=self.second_pilot,
            max_peers=self.max_peers,
            max_sample_rate_hz=self.max_sample_rate_hz,
            sample_burst=self.sample_burst,
            max_message_rate_hz=self.max_message_rate_hz,
            message_burst=self.message_burst,
            error_limit=self.error_limit,
            error_window_s=self.error_window_s,
            peer_timeout_s=self.peer_timeout_s,
            ban_s=self.ban_s,
        )

    def decode_limits(self) -> DecodeLimits:
        """Return the decoder's size limits."""
        return DecodeLimits(
            max_text_bytes=self.max_message_bytes,
            max_batch_samples=self.max_batch_samples,
        )

    @property
    def sensagram_address(self) -> HostPort | None:
        """Return the SensaGram listener, if enabled."""
        if not self.sensagram:
            return None
        return parse_host_port(self.sensagram, allow_port_zero=True)

    @field_validator("tls_key_file")
    @classmethod
    def _tls_pair(cls, key: str, info: ValidationInfo) -> str:
        if bool(info.data.get("tls_cert_file")) != bool(key):
            raise ValueError("tls_cert_file and tls_key_file must be given together")
        return key

    @field_validator("tls_self_signed")
    @classmethod
    def _tls_one_way(cls, self_signed: bool, info: ValidationInfo) -> bool:
        if self_signed and info.data.get("tls_cert_file"):
            raise ValueError(
                "use either tls_self_signed or tls_cert_file and tls_key_file"
            )
        return self_signed

    @property
    def tls(self) -> bool:
        """Return whether the WebSocket and HTTP listeners speak TLS."""
        return bool(self.tls_cert_file) or self.tls_self_signed

    @property
    def websocket_address(self) -> HostPort | None:
        """Return the WebSocket listener, served at ``ws://HOST:PORT/v1/watch``."""
        return (
            None
            if self.websocket is None
            else parse_host_port(self.websocket, allow_port_zero=True)
        )

    @property
    def udp_address(self) -> HostPort | None:
        """Return the UDP listener."""
        return (
            None
            if self.udp is None
            else parse_host_port(self.udp, allow_port_zero=True)
        )

    @property
    def http_address(self) -> HostPort | None:
        """Return the HTTP POST listener."""
        return (
            None
            if self.http is None
            else parse_host_port(self.http, allow_port_zero=True)
        )


class VehicleConfig(_Section):
    """``[vehicle]``: the autopilot link."""

    autopilot: Literal["ardupilot", "px4"] = "ardupilot"
    url: EndpointText = "tcpout://127.0.0.1:5760"
    backend: Literal["mavlink", "mavsdk"] = "mavlink"
    setpoint_rate_hz: Annotated[float, Field(gt=0, le=HARD_MAX_SETPOINT_RATE_HZ)] = 20.0
    max_setpoint_rate_hz: Annotated[
        float, Field(gt=0, le=HARD_MAX_SETPOINT_RATE_HZ)
    ] = 50.0
    # Autopilots send heartbeats at 1 Hz: a shorter timeout would flap.
    heartbeat_timeout_s: Annotated[float, Field(ge=1.5, le=30)] = 2.0
    connect_timeout_s: Annotated[float, Field(gt=0, le=600)] = 30.0
    takeoff_height_m: Annotated[float, Field(gt=0, le=100)] = 2.5
    flips_enabled: bool = False
    flip_min_height_m: Annotated[float, Field(gt=0, le=100)] = 6.0
    flip_step_timeout_s: Annotated[float, Field(gt=0, le=30)] = 4.0
    signing_key_file: str = ""
    gcs_system_id: Annotated[int, Field(ge=1, le=255)] = 255
    command_timeout_s: Annotated[float, Field(gt=0, le=10)] = 1.0
    command_attempts: Annotated[int, Field(ge=1, le=10)] = 3
    telemetry_rate_hz: Annotated[float, Field(gt=0, le=50)] = 10.0
    tlog_enabled: bool = True
    tlog_directory: str = ""
    tlog_max_file_mb: Annotated[float, Field(ge=0.01, le=4096)] = 64.0
    tlog_keep_files: Annotated[int, Field(ge=1, le=10000)] = 20

    @field_validator("max_setpoint_rate_hz")
    @classmethod
    def _rates(cls, top: float, info: ValidationInfo) -> float:
        if top < info.data.get("setpoint_rate_hz", 0.0):
            raise ValueError("must not be below setpoint_rate_hz")
        return top

    @property
    def endpoint(self) -> Endpoint:
        """Return the typed vehicle endpoint."""
        return parse_endpoint(self.url)


class StatusConfig(_Section):
    """``[status]``: the HTTP status, metrics and dashboard endpoint."""

    listen: HostPortText | None = "127.0.0.1:8780"

    @property
    def address(self) -> HostPort | None:
        """Return the status listener."""
        return (
            None
            if self.listen is None
            else parse_host_port(self.listen, allow_port_zero=True)
        )


class ControlConfig(_Section):
    """``[control]``: SPEC eqs. 1-2 and their limits."""

    max_forearm_angle_rad: Annotated[float, Field(gt=0, le=math.pi / 2)] = 0.6
    deadband_rad: Annotated[float, Field(ge=0, lt=math.pi / 2)] = 0.08
    max_speed_m_s: Annotated[float, Field(gt=0, le=HARD_MAX_SPEED_M_S)] = 2.0
    k_yaw: Annotated[float, Field(gt=0, le=20)] = 1.2
    max_yaw_rate_rad_s: Annotated[float, Field(gt=0, le=HARD_MAX_YAW_RATE_RAD_S)] = 0.8
    climb_speed_m_s: Annotated[float, Field(gt=0, le=HARD_MAX_VERTICAL_SPEED_M_S)] = 0.6
    descent_speed_m_s: Annotated[float, Field(gt=0, le=HARD_MAX_VERTICAL_SPEED_M_S)] = (
        0.6
    )
    max_accel_m_s2: Annotated[float, Field(gt=0, le=HARD_MAX_ACCEL_M_S2)] = 3.0
    max_yaw_accel_rad_s2: Annotated[
        float, Field(gt=0, le=HARD_MAX_YAW_ACCEL_RAD_S2)
    ] = 3.0
    k_height: Annotated[float, Field(gt=0, le=20)] = 1.0
    zero_tilt_on_engage: bool = True

    @field_validator("deadband_rad")
    @classmethod
    def _deadband(cls, deadband: float, info: ValidationInfo) -> float:
        if deadband >= info.data.get("max_forearm_angle_rad", math.inf):
            raise ValueError("must be below max_forearm_angle_rad")
        return deadband


class EnvelopeConfig(_Section):
    """``[envelope]``: the altitude envelope hm < h < hM."""

    min_height_m: Annotated[float, Field(ge=0, le=500)] = 1.0
    max_height_m: Annotated[float, Field(gt=0, le=500)] = 10.0
    bounded_above: bool = True

    @field_validator("max_height_m")
    @classmethod
    def _order(cls, top: float, info: ValidationInfo) -> float:
        if top <= info.data.get("min_height_m", -math.inf):
            raise ValueError("must be above min_height_m")
        return top


class HapticsConfig(_Section):
    """``[haptics]``: SPEC eqs. 3-5 and how cues are rendered."""

    k_v: Positive = 0.5
    delta_fraction: Annotated[float, Field(gt=0, le=1)] = 0.3
    k_target: Positive = 0.2
    k_obstacle: Positive = 0.2
    targets_ned_m: list[PointNed] = Field(default_factory=list, max_length=64)
    obstacles_ned_m: list[PointNed] = Field(default_factory=list, max_length=64)
    min_level: Annotated[float, Field(ge=0, lt=1)] = 0.05
    pulse_min_hz: Annotated[float, Field(ge=0, le=50)] = 1.0
    pulse_max_hz: Annotated[float, Field(gt=0, le=50)] = 8.0
    period_s: Annotated[float, Field(gt=0, le=5)] = 0.25
    ack_duration_s: Annotated[float, Field(gt=0, le=2)] = 0.15
    ack_level: Annotated[float, Field(gt=0, le=1)] = 0.8
    alarm_pulse_hz: Annotated[float, Field(gt=0, le=50)] = 10.0
    alarm_period_s: Annotated[float, Field(gt=0, le=10)] = 1.0

    @field_validator("pulse_max_hz")
    @classmethod
    def _pulses(cls, top: float, info: ValidationInfo) -> float:
        if top < info.data.get("pulse_min_hz", 0.0):
            raise ValueError("must not be below pulse_min_hz")
        return top


class SafetyConfig(_Section):
    """``[safety]``: watch-loss deadlines and the shutdown behaviour."""

    watch_timeout_s: Annotated[float, Field(ge=0.02, le=5)] = 0.3
    land_after_s: Annotated[float, Field(gt=0, le=600)] = 10.0
    on_shutdown: Literal["land", "loiter"] = "land"
    shutdown_timeout_s: Annotated[float, Field(gt=0, le=120)] = 5.0
    flip_timeout_s: Annotated[float, Field(gt=0, le=30)] = 6.0
    takeoff_timeout_s: Annotated[float, Field(gt=0, le=600)] = 60.0
    landing_timeout_s: Annotated[float, Field(gt=0, le=600)] = 90.0


class RecognitionConfig(_Section):
    """``[recognition]``: which recogniser and model, and label -> gesture."""

    method: str = Field(default="default", min_length=1, max_length=64)
    model: str = ""
    gestures: dict[str, Annotated[Gesture, Field(strict=False)]] = Field(
        default_factory=lambda: dict(DEFAULT_GESTURE_MAP), max_length=64
    )


class RecordingConfig(_Section):
    """``[recording]``: per-session recordings next to the flight log."""

    enabled: bool = False
    directory: str = ""


class LoggingConfig(_Section):
    """``[logging]``: log level."""

    level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"


class Config(_Section):
    """The whole configuration."""

    watch: WatchConfig = Field(default_factory=WatchConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    status: StatusConfig = Field(default_factory=StatusConfig)
    control: ControlConfig = Field(default_factory=ControlConfig)
    envelope: EnvelopeConfig = Field(default_factory=EnvelopeConfig)
    haptics: HapticsConfig = Field(default_factory=HapticsConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    recognition: RecognitionConfig = Field(default_factory=RecognitionConfig)
    recording: RecordingConfig = Field(default_factory=RecordingConfig)
    logging: LoggingConfig = Field(default_factory=LoggingConfig)

    def cross_section_issues(
        self, usable: Callable[..., bool] = lambda *fields: True
    ) -> list[ConfigIssue]:
        """Return the problems that involve fields of two sections.

        Args:
            usable: whether the named fields (``"vehicle.backend"``) or
                sections (``"envelope"``) hold the operator's valid values; a
                rule that reads a refused one is skipped (its default would
                give a false or a missing issue). Default: all are.
        """
        issues: list[ConfigIssue] = []
        if usable("safety.watch_timeout_s", "vehicle.setpoint_rate_hz"):
            issues += self._timing_issues()
        if usable("vehicle.backend", "vehicle.autopilot", "vehicle.signing_key_file"):
            issues += self._backend_issues()
        if usable(
            "envelope",
            "vehicle.takeoff_height_m",
            "vehicle.flips_enabled",
            "vehicle.flip_min_height_m",
        ):
            issues += self._envelope_issues()
        if usable(
            "watch.token",
            "watch.websocket",
            "watch.udp",
            "watch.http",
            "watch.sensagram",
            "status.listen",
        ):
            issues += self._exposure_issues()
        return issues

    def _timing_issues(self) -> list[ConfigIssue]:
        if self.safety.watch_timeout_s < 1.0 / self.vehicle.setpoint_rate_hz:
            return [
                ConfigIssue(
                    "safety.watch_timeout_s",
                    "must be at least one setpoint period (1 / setpoint_rate_hz)",
                )
            ]
        return []

    def _backend_issues(self) -> list[ConfigIssue]:
        issues: list[ConfigIssue] = []
        v = self.vehicle
        if v.backend == "mavsdk" and v.autopilot != "px4":
            issues.append(
                ConfigIssue(
                    "vehicle.backend",
                    'the mavsdk backend drives PX4 only; use "mavlink" for ArduPilot',
                )
            )
        if v.backend == "mavsdk" and v.signing_key_file:
            issues.append(
                ConfigIssue(
                    "vehicle.signing_key_file",
                    'MAVSDK 4 cannot sign MAVLink: use backend = "mavlink"',
                )
            )
        return issues

    def _envelope_issues(self) -> list[ConfigIssue]:
        issues: list[ConfigIssue] = []
        e, v = self.envelope, self.vehicle
        if not e.min_height_m <= v.takeoff_height_m <= e.max_height_m:
            issues.append(
                ConfigIssue(
                    "vehicle.takeoff_height_m",
                    "must lie inside [envelope.min_height_m, envelope.max_height_m]",
                )
            )
        if v.flips_enabled and e.bounded_above and v.flip_min_height_m > e.max_height_m:
            issues.append(
                ConfigIssue(
                    "vehicle.flip_min_height_m",
                    "flips are enabled but need more height than envelope."
                    "max_height_m allows: no flip could ever fly",
                )
            )
        return issues

    def _exposure_issues(self) -> list[ConfigIssue]:
        """The shipped token on a listener other machines can reach."""
        if self.watch.token != DEFAULT_TOKEN:
            return []
        listeners = self.watch.listeners()
        if self.status.address is not None:
            listeners.append(("status.listen", self.status.address))
        exposed = [f"{key} {a}" for key, a in listeners if not a.is_loopback]
        if not exposed:
            return []
        return [
            ConfigIssue(
                "watch.token",
                f"is the shipped default but {', '.join(exposed)} listen beyond "
                "loopback: anyone on the network could fly (or HOLD) the "
                "vehicle; set a long random token (openssl rand -hex 16)",
            )
        ]

    def runner_settings(self) -> RunnerSettings:
        """Return the core's settings for one pilot session."""
        c, v, s, h = self.control, self.vehicle, self.safety, self.haptics
        return RunnerSettings(
            control=ControlSettings(**c.model_dump()),
            envelope=EnvelopeSettings(**self.envelope.model_dump()),
            haptics=HapticSettings(
                **{
                    **h.model_dump(),
                    "targets_ned_m": tuple(tuple(p) for p in h.targets_ned_m),
                    "obstacles_ned_m": tuple(tuple(p) for p in h.obstacles_ned_m),
                }
            ),
            machine=MachineSettings(
                takeoff_height_m=v.takeoff_height_m,
                flips_enabled=v.flips_enabled,
                flip_supported=v.autopilot == "ardupilot",
                flip_min_height_m=v.flip_min_height_m,
                takeoff_timeout_s=s.takeoff_timeout_s,
                landing_timeout_s=s.landing_timeout_s,
                flip_timeout_s=s.flip_timeout_s,
            ),
            safety=SafetySettings(
                watch_timeout_s=s.watch_timeout_s, land_after_s=s.land_after_s
            ),
            setpoint_rate_hz=v.setpoint_rate_hz,
            max_setpoint_rate_hz=v.max_setpoint_rate_hz,
            gesture_map=tuple(self.recognition.gestures.items()),
        )


def _dotted(loc: tuple[int | str, ...]) -> str:
    return ".".join(str(part) for part in loc) or "(top level)"


def _issues(error: ValidationError) -> list[ConfigIssue]:
    issues = []
    for e in error.errors():
        loc = tuple(
            p
            for p in e["loc"]
            if not (isinstance(p, str) and p.startswith("function-"))
        )
        reason = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
        reason = reason.removeprefix("Value error, ")
        issues.append(ConfigIssue(_dotted(loc), reason))
    return issues


@dataclass(frozen=True, slots=True)
class Validation:
    """What :func:`validate_config` found.

    Attributes:
        config: the configuration; a refused field takes its default.
        issues: every problem: the schema's, then the cross-section rules'.
        refused: the ``"section.field"`` paths (or whole ``"section"``
            names) whose values were refused.
    """

    config: Config
    issues: list[ConfigIssue]
    refused: frozenset[str] = frozenset()

    def usable(self, *fields: str) -> bool:
        """Return whether none of ``fields`` (or of the sections named) was refused."""
        return not any(
            bad == f or bad.startswith(f + ".") or f.startswith(bad + ".")
            for f in fields
            for bad in self.refused
        )


def _section(kind: type[_Section], name: str, raw: object) -> tuple[_Section, set[str]]:
    """Validate one section, dropping refused fields until the rest validates.

    Returns the section (refused fields at their defaults) and what was refused.
    """
    if not isinstance(raw, dict):
        return kind(), {name}
    values: dict[str, Any] = dict(raw)
    refused: set[str] = set()
    while True:
        try:
            return kind.model_validate(values), refused
        except ValidationError as e:
            bad = {str(err["loc"][0]) for err in e.errors() if err["loc"]} & set(values)
            if not bad:  # nothing left to drop: the section as a whole
                return kind(), {name}
            for field in bad:
                del values[field]
                refused.add(f"{name}.{field}")


def validate_config(text: str) -> Validation:
    """Validate configuration text and report every problem at once.

    The schema reports every invalid field (every bad element of a list);
    the cross-section rules then run on every section, skipping only the
    rules that read a refused field.
    """
    try:
        data: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        return Validation(
            Config(), [ConfigIssue("(toml)", str(e))], frozenset({"(toml)"})
        )
    try:
        config = Config.model_validate(data)
    except ValidationError as e:
        issues = _issues(e)
    else:
        return Validation(config, config.cross_section_issues())
    parts: dict[str, Any] = {}
    refused: set[str] = set()
    for name, field in Config.model_fields.items():
        kind = cast(type[_Section], field.annotation)
        parts[name], bad = _section(kind, name, data.get(name, {}))
        refused |= bad
    partial = Validation(Config(**parts), issues, frozenset(refused))
    issues += partial.config.cross_section_issues(partial.usable)
    return partial


def parse_config(text: str) -> Config:
    """Parse and validate configuration text.

    Raises:
        ConfigError: listing every invalid field by dotted path, or the TOML
            syntax error with its line.
    """
    checked = validate_config(text)
    if checked.issues:
        raise ConfigError(checked.issues)
    return checked.config
