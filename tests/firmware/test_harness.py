"""The firmware harness itself: skip or fail, the PX4 links, exclusive slots."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import firmware
from tests.support.firmware import (
    REQUIRE_ENV,
    SITL_DIR_ENV,
    firmware_missing,
    px4_command_links,
    require_firmware,
)

pytestmark = pytest.mark.firmware


def test_missing_firmware_skips_with_the_reason(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Without the SITLs the tests skip, saying what is missing and how to fix it."""
    monkeypatch.setenv(SITL_DIR_ENV, str(tmp_path / "nowhere"))
    monkeypatch.delenv(REQUIRE_ENV, raising=False)
    reason = firmware_missing()
    assert reason is not None
    assert "arducopter-sitl is missing" in reason
    assert SITL_DIR_ENV in reason
    with pytest.raises(pytest.skip.Exception, match="no real firmware"):
        require_firmware()


def test_missing_firmware_fails_when_required(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """With WRISTLINKD_REQUIRE_FIRMWARE=1 (CI) a missing firmware fails instead."""
    monkeypatch.setenv(SITL_DIR_ENV, str(tmp_path / "nowhere"))
    monkeypatch.setenv(REQUIRE_ENV, "1")
    with pytest.raises(pytest.fail.Exception, match="requires it"):
        require_firmware()


def _fake_px4_bin(tmp_path: Path) -> Path:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "px4").write_text('#!/bin/sh\necho "$(basename "$0") $*"\n')
    (bin_dir / "px4").chmod(0o755)
    (bin_dir / "px4-alias.sh").write_text("# aliases\n")
    return bin_dir


def test_flattened_px4_links_are_replaced_by_symlinks(tmp_path: Path) -> None:
    """3-byte, non-executable px4-<module> files get real symlinks, first in PATH."""
    bin_dir = _fake_px4_bin(tmp_path)
    for name in ("px4-param", "px4-commander"):
        (bin_dir / name).write_text("px4")
        (bin_dir / name).chmod(0o444)
    links = px4_command_links(bin_dir, tmp_path / "links")
    assert links == tmp_path / "links"
    assert sorted(p.name for p in links.iterdir()) == ["px4-commander", "px4-param"]
    out = subprocess.run(
        [str(links / "px4-param"), "set", "X", "1"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "px4-param set X 1"


def test_working_px4_links_are_left_alone(tmp_path: Path) -> None:
    """A build whose px4-<module> entries are symlinks to px4 needs nothing."""
    bin_dir = _fake_px4_bin(tmp_path)
    (bin_dir / "px4-param").symlink_to("px4")
    assert px4_command_links(bin_dir, tmp_path / "links") is None
    assert not (tmp_path / "links").exists()


def test_the_shared_build_is_detected(tmp_path: Path) -> None:
    """The shared PX4 build, if present, is either fixed here or already fine."""
    bin_dir = firmware.sitl_dir() / "px4" / "bin"
    if not (bin_dir / "px4").exists():
        pytest.skip(f"no PX4 build at {bin_dir}")
    links = px4_command_links(bin_dir, tmp_path / "links")
    commands = [p for p in bin_dir.glob("px4-*") if p.name != "px4-alias.sh"]
    assert commands
    if links is not None:
        for command in commands:
            assert (links / command.name).resolve() == (bin_dir / "px4").resolve()


_HOLD = """
import sys, time
sys.path.insert(0, {root!r})
from tests.support.firmware import _allocate
with _allocate({name!r}, {candidates!r}, lambda v: True) as slot:
    print(slot, flush=True)
    sys.stdin.readline()
"""


def test_slots_are_exclusive_across_processes(tmp_path: Path) -> None:
    """A slot held by one process is skipped by another until it is released."""
    name = f"test-{tmp_path.name}"
    candidates = (1, 2, 3)
    code = _HOLD.format(root=str(firmware.ROOT), name=name, candidates=candidates)
    holder = subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None
        assert holder.stdin is not None
        assert holder.stdout.readline().strip() == "1"
        with firmware._allocate(name, candidates, lambda v: True) as mine:
            assert mine == 2
        holder.stdin.write("\n")
        holder.stdin.flush()
        assert holder.wait(10) == 0
        with firmware._allocate(name, candidates, lambda v: True) as again:
            assert again == 1
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
        for stream in (holder.stdin, holder.stdout):
            if stream is not None:
                stream.close()


def test_a_slot_whose_ports_are_taken_is_skipped(tmp_path: Path) -> None:
    """A free lock is not enough: the slot's ports must bind too."""
    name = f"test-{tmp_path.name}"
    with firmware._allocate(name, (1, 2), lambda v: v != 1) as slot:
        assert slot == 2
