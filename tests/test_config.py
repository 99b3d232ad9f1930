"""The configuration schema and the shipped config.toml."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel

from wristlinkd.config import Config, parse_config
from wristlinkd.core.endpoints import Scheme
from wristlinkd.core.errors import ConfigError
from wristlinkd.core.machine_types import Gesture

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = (ROOT / "config.toml").read_text()


def test_shipped_config_is_valid_and_equals_the_defaults() -> None:
    """config.toml parses, and documents exactly the schema's defaults."""
    assert parse_config(SHIPPED) == parse_config("") == Config()


def _keys(model: type[BaseModel], prefix: str = "") -> set[str]:
    keys: set[str] = set()
    for name, field in model.model_fields.items():
        ann = field.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            keys |= _keys(ann, f"{prefix}{name}.")
        else:
            keys.add(prefix + name)
    return keys


def _toml_keys(data: dict[str, Any], prefix: str = "") -> set[str]:
    keys: set[str] = set()
    for k, v in data.items():
        if isinstance(v, dict) and k != "gestures":
            keys |= _toml_keys(v, f"{prefix}{k}.")
        else:
            keys.add(prefix + k)
    return keys


def test_config_toml_lists_every_key_with_a_comment() -> None:
    """Every schema key appears in config.toml, preceded by a comment."""
    assert _keys(Config) == _toml_keys(tomllib.loads(SHIPPED))
    lines = SHIPPED.splitlines()
    for i, line in enumerate(lines):
        if "=" in line and not line.startswith("#") and not line.startswith("["):
            j = i - 1
            while j >= 0 and "=" in lines[j] and not lines[j].startswith("#"):
                j -= 1  # keys documented as a group under one comment
            assert j >= 0
            assert lines[j].startswith("#") or lines[j].startswith("["), line


def test_listeners_default_to_loopback() -> None:
    """Every default listener binds to 127.0.0.1 only."""
    c = Config()
    for address in (
        c.watch.websocket_address,
        c.watch.udp_address,
        c.watch.http_address,
        c.status.address,
    ):
        assert address is not None
        assert address.is_loopback


def test_three_bad_fields_are_all_named() -> None:
    """A config with three bad fields lists all three dotted paths."""
    text = """
[control]
max_speed_m_s = 99.0
[vehicle]
url = "tcp://127.0.0.1:5760"
[safety]
watch_timeout_s = "soon"
"""
    with pytest.raises(ConfigError) as caught:
        parse_config(text)
    paths = [i.path for i in caught.value.issues]
    assert sorted(paths) == [
        "control.max_speed_m_s",
        "safety.watch_timeout_s",
        "vehicle.url",
    ]
    assert "control.max_speed_m_s" in str(caught.value)


def test_unknown_keys_rejected() -> None:
    """Unknown keys and sections are errors, by path."""
    with pytest.raises(ConfigError) as caught:
        parse_config("[watch]\ntokn = 'x'\n[nonsense]\na = 1\n")
    assert {(i.path, i.reason) for i in caught.value.issues} == {
        ("watch.tokn", "unknown key"),
        ("nonsense", "unknown key"),
    }


@pytest.mark.parametrize(
    ("text", "path"),
    [
        ("[control]\nmax_speed_m_s = nan\n", "control.max_speed_m_s"),
        (
            "[control]\ndeadband_rad = 0.7\nmax_forearm_angle_rad = 0.6\n",
            "control.deadband_rad",
        ),
        (
            "[envelope]\nmin_height_m = 5.0\nmax_height_m = 2.0\n",
            "envelope.max_height_m",
        ),
        (
            "[vehicle]\nsetpoint_rate_hz = 40.0\nmax_setpoint_rate_hz = 30.0\n",
            "vehicle.max_setpoint_rate_hz",
        ),
        ("[vehicle]\nsetpoint_rate_hz = 80.0\n", "vehicle.setpoint_rate_hz"),
        ("[haptics]\npulse_min_hz = 9.0\npulse_max_hz = 8.0\n", "haptics.pulse_max_hz"),
        ("[haptics]\ntargets_ned_m = [[1.0, 2.0]]\n", "haptics.targets_ned_m.0.2"),
        ("[watch]\ntls_cert_file = 'a.pem'\n", "watch.tls_key_file"),
        (
            "[watch]\ntls_cert_file = 'a.pem'\ntls_key_file = 'k.pem'\n"
            "tls_self_signed = true\n",
            "watch.tls_self_signed",
        ),
        ("[watch]\ntoken = 'short'\n", "watch.token"),
        ("[watch]\nwebsocket = '127.0.0.1'\n", "watch.websocket"),
        ("[vehicle]\nautopilot = 'inav'\n", "vehicle.autopilot"),
        ("[recognition.gestures]\nwave = 'jump'\n", "recognition.gestures.wave"),
        (
            "[vehicle]\nsetpoint_rate_hz = 2.0\nmax_setpoint_rate_hz = 2.0\n",
            "safety.watch_timeout_s",
        ),
        ("[vehicle]\ntakeoff_height_m = 20.0\n", "vehicle.takeoff_height_m"),
        ("[vehicle\n", "(toml)"),
    ],
)
def test_each_rule_reports_its_path(text: str, path: str) -> None:
    """Range, cross-field and syntax errors name the field."""
    with pytest.raises(ConfigError) as caught:
        parse_config(text)
    assert path in [i.path for i in caught.value.issues], caught.value.issues


def test_maps_onto_core_settings() -> None:
    """The schema maps onto the core's settings, endpoints typed."""
    c = parse_config("""
[vehicle]
autopilot = "px4"
url = "udpin://0.0.0.0:14540"
flips_enabled = true
[haptics]
targets_ned_m = [[1.0, 2.0, -3.0]]
[recognition.gestures]
swipe_up = "up"
""")
    s = c.runner_settings()
    assert c.vehicle.endpoint.scheme is Scheme.UDPIN
    assert not s.machine.flip_supported
    assert s.machine.flips_enabled
    assert s.haptics.targets_ned_m == ((1.0, 2.0, -3.0),)
    assert ("swipe_up", Gesture.UP) in s.gesture_map
    assert c.watch.websocket_address is not None
    disabled = parse_config("[watch]\n[status]\n")
    assert disabled.status.address is not None


def test_listeners_can_be_disabled() -> None:
    """A listener set to None (via the model) is off."""
    c = Config.model_validate({"watch": {"udp": None}, "status": {"listen": None}})
    assert c.watch.udp_address is None
    assert c.status.address is None


def test_a_refused_field_hides_no_other_problem() -> None:
    """A bad field takes its default; the cross-section rules still run on the
    rest, and every bad list element is named."""
    with pytest.raises(ConfigError) as caught:
        parse_config(
            "[vehicle]\nurl = 'x'\ntakeoff_height_m = 20.0\n"
            "[watch]\nsensagram_peers = ['10.0.0.1', 'bad one', 'bad two']\n"
            "websocket = '0.0.0.0:8765'\n"
        )
    paths = [i.path for i in caught.value.issues]
    assert paths == [
        "watch.sensagram_peers",
        "vehicle.url",
        "vehicle.takeoff_height_m",
        "watch.token",
    ], caught.value.issues
    assert "'bad one'" in caught.value.issues[0].reason
    assert "'bad two'" in caught.value.issues[0].reason


def test_a_rule_that_reads_a_refused_field_is_skipped() -> None:
    """A too-short token is refused; its default must not raise the exposure rule."""
    with pytest.raises(ConfigError) as caught:
        parse_config("[watch]\ntoken = 'short'\nwebsocket = '0.0.0.0:8765'\n")
    assert [i.path for i in caught.value.issues] == ["watch.token"]
    assert "at least 8" in caught.value.issues[0].reason


@pytest.mark.parametrize(
    ("text", "path"),
    [
        ("watch = 3\n[vehicle]\ntakeoff_height_m = 20.0\n", "vehicle.takeoff_height_m"),
        (
            "[vehicle]\nflips_enabled = true\nflip_min_height_m = 12.0\n",
            "vehicle.flip_min_height_m",
        ),
        ("[status]\nlisten = '192.168.1.2:8780'\n", "watch.token"),
    ],
    ids=["section-not-a-table", "flips-above-hM", "status-on-the-lan"],
)
def test_more_rules_across_sections(text: str, path: str) -> None:
    """A section that is not a table, flips that can never fly, the shipped
    token on a LAN status listener (its HOLD button takes the token)."""
    with pytest.raises(ConfigError) as caught:
        parse_config(text)
    assert path in [i.path for i in caught.value.issues], caught.value.issues


def test_a_lan_listener_with_a_real_token_is_fine() -> None:
    """Listening beyond loopback is allowed once the token is not the shipped one."""
    config = parse_config(
        "[watch]\nwebsocket = '0.0.0.0:8765'\ntoken = 'a-long-random-token'\n"
    )
    assert config.watch.websocket == "0.0.0.0:8765"
