"""The bench's kernel UDP drop figure reads Linux's RcvbufErrors, or says nothing."""

from __future__ import annotations

from pathlib import Path

from wristlinkd.scenario.flood import udp_receive_buffer_drops

SNMP = """\
Ip: Forwarding DefaultTTL
Ip: 1 64
Udp: InDatagrams NoPorts InErrors OutDatagrams RcvbufErrors SndbufErrors
Udp: 972243 8097 407224 1390141 407211 0
UdpLite: InDatagrams NoPorts InErrors OutDatagrams RcvbufErrors SndbufErrors
UdpLite: 0 0 0 0 0 0
"""


def test_rcvbuf_errors_are_read_from_the_udp_row(tmp_path: Path) -> None:
    """The Udp row's RcvbufErrors, not UdpLite's, not InErrors."""
    path = tmp_path / "snmp"
    path.write_text(SNMP)
    assert udp_receive_buffer_drops(str(path)) == 407211


def test_no_counter_is_none_not_zero(tmp_path: Path) -> None:
    """No file, or no such column: unknown (None), never a false 0."""
    assert udp_receive_buffer_drops(str(tmp_path / "missing")) is None
    path = tmp_path / "snmp"
    path.write_text("Udp: InDatagrams\nUdp: 5\n")
    assert udp_receive_buffer_drops(str(path)) is None
