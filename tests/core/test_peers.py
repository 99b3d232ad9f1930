"""The shared peer policy: tokens, pilot arbitration, order, rates, bad peers."""

from __future__ import annotations

import pytest

from wristlinkd.core.errors import PacketError, PacketErrorCode, UsageError
from wristlinkd.core.peers import (
    PeerPolicy,
    PeerRegistry,
    ReplayWindow,
    TokenBucket,
    WatchTransport,
)
from wristlinkd.core.protocol import Role

TOKEN = "pairing-token"
WS, UDP, HTTP = WatchTransport.WEBSOCKET, WatchTransport.UDP, WatchTransport.HTTP


def _reg(**kw: object) -> PeerRegistry:
    return PeerRegistry(PeerPolicy(token=TOKEN, **kw))  # type: ignore[arg-type]


def _code(fn: object, *args: object, **kw: object) -> PacketErrorCode:
    with pytest.raises(PacketError) as e:
        fn(*args, **kw)  # type: ignore[operator]
    return e.value.code


def test_policy_is_validated() -> None:
    """Short tokens, unknown modes and non-positive limits are usage errors."""
    for kw in (
        {"token": "short"},
        {"token": TOKEN, "second_pilot": "maybe"},
        {"token": TOKEN, "max_peers": 0},
        {"token": TOKEN, "replay_window": 0},
        {"token": TOKEN, "ban_s": float("nan")},
    ):
        with pytest.raises(UsageError):
            PeerPolicy(**kw)


def test_first_pilot_flies_and_a_second_observes() -> None:
    """The first pilot gets the role; a second is admitted as observer."""
    reg = _reg()
    assert reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN).role is Role.PILOT
    second = reg.admit("ws:b", "w2", WS, Role.PILOT, 0.1, token=TOKEN)
    assert second.role is Role.OBSERVER
    assert "observing" in second.message
    assert reg.pilot == "ws:a"
    assert reg.is_pilot("ws:a")
    assert not reg.is_pilot("ws:b")
    assert reg.role_of("ws:b") is Role.OBSERVER
    assert reg.role_of("nobody") is None
    assert reg.watch_id_of("ws:b") == "w2"
    assert reg.watch_id_of("x") is None
    assert reg.accept("ws:a", 1, 1, 0.2) is True
    assert reg.accept("ws:b", 1, 1, 0.2) is False
    status = reg.status()
    assert (status.samples_accepted, status.samples_ignored) == (1, 1)
    assert reg.leave("ws:a", 1.0)
    assert not reg.leave("ws:a", 1.0)
    assert reg.status().pilot is None
    third = reg.admit("udp:c", "w3", UDP, Role.PILOT, 1.1, token=None)
    assert third.role is Role.PILOT
    assert reg.peers(UDP) == ("udp:c",)
    assert set(reg.peers()) == {"ws:b", "udp:c"}


def test_second_pilot_can_be_refused() -> None:
    """With second_pilot = refuse the second watch gets pilot_taken."""
    reg = _reg(second_pilot="refuse")
    reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
    assert (
        _code(reg.admit, "ws:b", "w2", WS, Role.PILOT, 0.1, token=TOKEN)
        is PacketErrorCode.PILOT_TAKEN
    )
    assert (
        reg.admit("ws:c", "w3", WS, Role.OBSERVER, 0.2, token=TOKEN).role
        is Role.OBSERVER
    )
    assert reg.status().rejected == {("websocket", "pilot_taken"): 1}
    assert reg.status().events[-2].kind == "refused"


def test_same_watch_reconnecting_replaces_its_old_peer() -> None:
    """A reconnect under the same watch_id takes over the old peer's role."""
    reg = _reg()
    reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
    again = reg.admit("ws:a2", "w1", WS, Role.PILOT, 1.0, token=TOKEN)
    assert again.role is Role.PILOT
    assert again.replaced == "ws:a"
    assert reg.pilot == "ws:a2"
    # The same watch asking to observe gives the pilot slot up.
    down = reg.admit("ws:a3", "w1", WS, Role.OBSERVER, 2.0, token=TOKEN)
    assert down.role is Role.OBSERVER
    assert reg.status().pilot is None
    assert down.message == ""
    reg.admit("ws:o", "w2", WS, Role.PILOT, 3.0, token=TOKEN)
    obs = reg.admit("ws:a4", "w1", WS, Role.PILOT, 4.0, token=TOKEN)
    assert obs.role is Role.OBSERVER
    assert "observing" in obs.message


def test_bad_token_second_hello_and_busy_are_refused() -> None:
    """Wrong token, a repeated hello and a full house are refused."""
    reg = _reg(max_peers=1)
    assert (
        _code(reg.admit, "ws:a", "w1", WS, Role.PILOT, 0.0, token="wrong-token")
        is PacketErrorCode.BAD_TOKEN
    )
    reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
    assert (
        _code(reg.admit, "ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
        is PacketErrorCode.UNEXPECTED
    )
    assert (
        _code(reg.admit, "ws:b", "w2", WS, Role.PILOT, 0.0, token=TOKEN)
        is PacketErrorCode.BUSY
    )
    assert reg.check_token(TOKEN)
    assert not reg.check_token("x")


def test_sequence_must_increase_on_ordered_transports() -> None:
    """A repeated or older seq is out_of_order and changes nothing."""
    reg = _reg()
    assert _code(reg.accept, "ws:a", 1, 1, 0.0) is PacketErrorCode.HELLO_REQUIRED
    reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
    reg.accept("ws:a", 5, 1, 0.0)
    assert _code(reg.accept, "ws:a", 5, 1, 0.0) is PacketErrorCode.OUT_OF_ORDER
    assert _code(reg.accept, "ws:a", 4, 1, 0.0) is PacketErrorCode.OUT_OF_ORDER
    reg.accept("ws:a", 9, 1, 0.0)


def test_udp_replay_window_allows_reordering_not_repeats() -> None:
    """UDP accepts late packets inside the window once, and nothing older."""
    reg = _reg(replay_window=8)
    reg.admit("udp:a", "w1", UDP, Role.PILOT, 0.0, token=None)
    for seq in (10, 8, 9, 20):
        reg.accept("udp:a", seq, 1, 0.0)
    assert _code(reg.accept, "udp:a", 9, 1, 0.0) is PacketErrorCode.REPLAY
    assert (
        _code(reg.accept, "udp:a", 12, 1, 0.0) is PacketErrorCode.REPLAY
    )  # 20 - 12 >= 8
    reg.accept("udp:a", 13, 1, 0.0)
    assert _code(reg.accept, "udp:a", 13, 1, 0.0) is PacketErrorCode.REPLAY


def test_replay_window_matches_a_reference_set() -> None:
    """The bitmap window agrees with a plain set over a mixed sequence."""
    window, seen = ReplayWindow(16), set[int]()
    for seq in [3, 1, 2, 3, 40, 30, 25, 24, 41, 26, 30, 100, 85, 84, 99]:
        expected = seq in seen or (seen and max(seen) - seq >= 16)
        assert window.seen(seq) == bool(expected)
        if not expected:
            window.mark(seq)
            seen.add(seq)


def test_rates_are_limited_per_peer_by_token_buckets() -> None:
    """Messages and samples beyond the burst are refused until tokens refill."""
    reg = _reg(
        message_burst=3,
        max_message_rate_hz=10.0,
        sample_burst=10,
        max_sample_rate_hz=100.0,
    )
    reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
    for seq in range(3):
        reg.accept("ws:a", seq, 1, 0.0)
    assert _code(reg.accept, "ws:a", 3, 1, 0.0) is PacketErrorCode.RATE_LIMITED
    reg.accept("ws:a", 3, 1, 0.1)  # one message token back after 0.1 s
    assert _code(reg.accept, "ws:a", 4, 50, 10.0) is PacketErrorCode.RATE_LIMITED
    reg.accept("ws:a", 4, 10, 10.0)  # the refused batch took no message token
    bucket = TokenBucket(1.0, 2.0, 0.0)
    assert bucket.take(2, 0.0)
    assert not bucket.take(1, 0.5)
    assert bucket.take(1, 1.0)
    bucket.refund(5)
    assert bucket.take(2, 1.0)
    assert not bucket.take(1, 1.0)


def test_too_many_errors_close_the_peer_and_ban_connectionless_ones() -> None:
    """error_limit rejections within the window close; UDP addresses get banned."""
    reg = _reg(error_limit=3, error_window_s=1.0, ban_s=5.0)
    reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
    err = PacketError(PacketErrorCode.SCHEMA, "x")
    assert not reg.reject("ws:a", WS, err, 0.0)
    assert not reg.reject("ws:a", WS, err, 0.5)
    assert not reg.reject("ws:a", WS, err, 1.2)  # the first has left the window
    assert reg.reject("ws:a", WS, err, 1.3)
    assert reg.pilot is None
    assert reg.role_of("ws:a") is None
    for t in (0.0, 0.1, 0.2):
        closed = reg.reject("udp:x", UDP, err, t)
    assert closed
    assert reg.is_banned("udp:x", 1.0)
    assert not reg.is_banned("udp:x", 6.0)
    reg.expire(6.0, UDP)
    assert not reg.is_banned("udp:y", 0.0)
    reg.count(UDP, PacketErrorCode.BAD_TAG)
    assert reg.status().rejected[("udp", "bad_tag")] == 1
    kinds = [e.kind for e in reg.status().events]
    assert kinds.count("closed") == 2


def test_loose_error_tracking_is_bounded() -> None:
    """Errors from many unknown addresses keep bounded memory."""
    reg = _reg(max_peers=1, error_limit=100)
    err = PacketError(PacketErrorCode.MALFORMED, "x")
    for i in range(50):
        reg.reject(f"udp:{i}", UDP, err, 0.0)
    reg.reject("udp:49", UDP, err, 0.0)
    assert len(reg._loose_errors) <= 5


def test_connectionless_peers_expire_and_sessions_follow() -> None:
    """Idle UDP/HTTP peers leave after peer_timeout_s; WebSocket peers stay."""
    reg = _reg(peer_timeout_s=2.0)
    reg.admit("udp:a", "w1", UDP, Role.PILOT, 0.0, token=None)
    reg.admit("http:b", "w2", HTTP, Role.OBSERVER, 0.0, token=TOKEN)
    reg.admit("ws:c", "w3", WS, Role.OBSERVER, 0.0, token=TOKEN)
    reg.open_session("udp:a", 11)
    reg.open_session("udp:a", 12)  # a re-hello replaces the session
    assert reg.session_of("udp:a") == 12
    assert reg.session_of("ws:c") is None
    assert reg.session_of("nobody") is None
    assert reg.peer_of_session(11) is None
    assert reg.peer_of_session(12) == "udp:a"
    with pytest.raises(UsageError):
        reg.open_session("udp:a", 12)
    with pytest.raises(UsageError):
        reg.open_session("nobody", 13)
    reg.touch("http:b", 1.5)
    reg.touch("nobody", 1.5)
    assert reg.expire(2.5, WS) == []
    assert reg.expire(2.5, UDP) == ["udp:a"]
    assert reg.peer_of_session(12) is None
    assert reg.pilot is None
    assert reg.expire(4.0, HTTP) == ["http:b"]
    info = reg.status().peers
    assert [p.peer for p in info] == ["ws:c"]
    assert info[0].transport is WS


def test_departures_report_timeouts_and_peers_dropped_elsewhere() -> None:
    """A server learns which of its peers timed out and which were taken over."""
    reg = _reg(peer_timeout_s=2.0)
    reg.admit("udp:a", "w1", UDP, Role.PILOT, 0.0, token=None)
    reg.admit("udp:b", "w2", UDP, Role.OBSERVER, 0.0, token=None)
    reg.touch("udp:b", 1.9)
    reg.admit("ws:b", "w2", WS, Role.OBSERVER, 2.0, token=TOKEN)  # w2 moved to ws
    known = ["udp:a", "udp:b"]
    assert reg.departures(2.5, UDP, known) == [
        ("udp:a", "timed out"),
        ("udp:b", "replaced"),
    ]
    assert reg.departures(2.6, UDP, []) == []


def test_a_silent_connected_pilot_is_named_for_closing() -> None:
    """A WebSocket pilot with no valid data for peer_timeout_s is silent; others not."""
    reg = _reg(peer_timeout_s=2.0)
    assert reg.silent_pilot(10.0, WS) is None  # no pilot at all
    reg.admit("ws:a", "w1", WS, Role.PILOT, 0.0, token=TOKEN)
    reg.admit("ws:b", "w2", WS, Role.OBSERVER, 0.0, token=TOKEN)
    assert reg.silent_pilot(1.9, WS) is None
    assert reg.silent_pilot(2.1, WS) == "ws:a"  # never sent a sample since its hello
    assert reg.silent_pilot(2.1, UDP) is None  # not that server's peer
    assert reg.accept("ws:a", 1, 1, 3.0)
    assert reg.silent_pilot(4.9, WS) is None
    assert reg.silent_pilot(5.1, WS) == "ws:a"
    reg.leave("ws:a", 5.1, "timed out")
    assert reg.pilot is None
    assert reg.silent_pilot(60.0, WS) is None  # a silent observer is never named
