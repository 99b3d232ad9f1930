"""Flight logs in the standard ``.tlog`` format, rotated.

A .tlog is what MAVProxy and QGroundControl write and what pymavlink's
``mavlogdump.py``, MAVExplorer and UAV Log Viewer read: a sequence of
records, each an 8-byte big-endian count of microseconds since the Unix
epoch followed by one raw MAVLink frame, exactly as it was on the wire.
Both directions go in the same file.

Writing never raises into the link: a failing disk is logged once, counted,
and the writer stops.
"""

from __future__ import annotations

import logging
import os
import struct
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

__all__ = ["TlogStats", "TlogWriter", "default_tlog_directory"]

log = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")
#: Flush the file at least this often, so a crash loses little.
_FLUSH_EVERY_S = 1.0


def default_tlog_directory(environ: Mapping[str, str]) -> Path:
    """Return where flight logs go when the configuration names no directory.

    ``$STATE_DIRECTORY/tlogs`` under systemd (``StateDirectory=wristlinkd``),
    else ``$XDG_STATE_HOME/wristlinkd/tlogs``, else
    ``~/.local/state/wristlinkd/tlogs``.
    """
    state = environ.get("STATE_DIRECTORY", "").split(":")[0]
    if state:
        return Path(state) / "tlogs"
    xdg = environ.get("XDG_STATE_HOME", "")
    base = Path(xdg) if xdg else Path(environ.get("HOME", ".")) / ".local" / "state"
    return base / "wristlinkd" / "tlogs"


@dataclass(slots=True)
class TlogStats:
    """Counters of one writer."""

    records: int = 0
    bytes_written: int = 0
    files_opened: int = 0
    files_removed: int = 0
    errors: int = 0


class TlogWriter:
    """Append MAVLink frames to ``DIRECTORY/PREFIX-YYYYmmdd-HHMMSS-NNN.tlog``.

    A new file starts on :meth:`open` and whenever the current one would grow
    past ``max_file_bytes``; only the newest ``keep_files`` files are kept.
    """

    def __init__(
        self,
        directory: Path,
        *,
        prefix: str = "wristlinkd",
        max_file_bytes: int = 64 * 1024 * 1024,
        keep_files: int = 20,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        if max_file_bytes < 1024:
            raise ValueError("max_file_bytes must be at least 1024")
        if keep_files < 1:
            raise ValueError("keep_files must be at least 1")
        self.directory = directory
        self.stats = TlogStats()
        self._prefix = prefix
        self._max_bytes = max_file_bytes
        self._keep = keep_files
        self._wall = wall_clock
        self._file: BinaryIO | None = None
        self._path: Path | None = None
        self._size = 0
        self._serial = 0
        self._last_flush = 0.0
        self._failed = False

    @property
    def path(self) -> Path | None:
        """Return the file being written, if any."""
        return self._path

    def open(self) -> Path | None:
        """Start a new file; return its path (``None`` if that failed)."""
        self._close_file()
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(self._wall()))
            while True:
                self._serial += 1
                path = (
                    self.directory / f"{self._prefix}-{stamp}-{self._serial:03d}.tlog"
                )
                if not path.exists():
                    break
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            self._file = os.fdopen(fd, "wb", buffering=64 * 1024)
        except OSError as e:
            self._fail(f"cannot open a flight log in {self.directory}: {e}")
            return None
        self._path = path
        self._size = 0
        self._failed = False
        self.stats.files_opened += 1
        log.info("flight log %s", path)
        self._prune()
        return path

    def write(self, frame: bytes, time_s: float | None = None) -> None:
        """Append one raw MAVLink frame, stamped ``time_s`` (default: now)."""
        if self._file is None:
            return
        now = self._wall() if time_s is None else time_s
        if self._size + 8 + len(frame) > self._max_bytes and self._size > 0:
            if self.open() is None:
                return
            assert self._file is not None
        try:
            self._file.write(_STAMP.pack(int(now * 1e6)))
            self._file.write(frame)
            if now - self._last_flush >= _FLUSH_EVERY_S:
                self._file.flush()
                self._last_flush = now
        except OSError as e:
            self._fail(f"flight log {self._path} write failed: {e}")
            return
        self._size += 8 + len(frame)
        self.stats.records += 1
        self.stats.bytes_written += 8 + len(frame)

    def close(self) -> None:
        """Flush and close the current file."""
        self._close_file()

    def _close_file(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        try:
            f.close()
        except OSError as e:
            self._fail(f"flight log {self._path} close failed: {e}")

    def _fail(self, message: str) -> None:
        self.stats.errors += 1
        if not self._failed:
            log.warning("%s; flight logging stops", message)
        self._failed = True
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError:
                log.debug("closing a failed flight log also failed")

    def _prune(self) -> None:
        """Remove the oldest files beyond ``keep_files``."""
        try:
            # Names sort by time: a UTC stamp, then a zero-padded serial.
            files = sorted(self.directory.glob(f"{self._prefix}-*.tlog"))
        except OSError as e:
            log.warning("cannot list flight logs in %s: %s", self.directory, e)
            return
        for old in files[: max(0, len(files) - self._keep)]:
            if old == self._path:
                continue
            try:
                old.unlink()
                self.stats.files_removed += 1
            except OSError as e:
                log.warning("cannot remove old flight log %s: %s", old, e)
