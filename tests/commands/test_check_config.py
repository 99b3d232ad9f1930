"""check-config validates everything `run` validates, and `run` exits 78 on it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from wristlinkd.cli import main

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "a-long-test-token"
#: Listeners on free ports, a vehicle nobody answers, the test token.
BASE = f"""
[watch]
websocket = "127.0.0.1:0"
udp = "127.0.0.1:0"
http = "127.0.0.1:0"
token = "{TOKEN}"
[status]
listen = "127.0.0.1:0"
[vehicle]
url = "tcpout://127.0.0.1:9"
connect_timeout_s = 30.0
tlog_enabled = false
"""


def openssl_pair(directory: Path, name: str) -> tuple[Path, Path]:
    """Make a throwaway self-signed certificate and key (the openssl CLI)."""
    cert, key = directory / f"{name}-cert.pem", directory / f"{name}-key.pem"
    subprocess.run(
        [
            "openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
            "-subj", "/CN=127.0.0.1", "-keyout", str(key), "-out", str(cert),
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )  # fmt: skip
    return cert, key


needs_openssl = pytest.mark.skipif(
    shutil.which("openssl") is None, reason="the openssl command-line tool is missing"
)


def config(tmp_path: Path, extra: str, base: str = BASE) -> Path:
    """Write BASE with ``extra`` merged in (later keys of a section win)."""
    sections: dict[str, list[str]] = {}
    current = ""
    for line in (base + "\n" + extra).splitlines():
        line = line.strip()
        if line.startswith("["):
            current = line
            sections.setdefault(current, [])
        elif line:
            key = line.split("=", 1)[0].strip()
            kept = [k for k in sections[current] if k.split("=", 1)[0].strip() != key]
            sections[current] = [*kept, line]
    path = tmp_path / "wristlinkd.toml"
    path.write_text(
        "".join(f"{s}\n" + "\n".join(ls) + "\n" for s, ls in sections.items())
    )
    return path


def check(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Run check-config on ``path``; return (exit code, stderr)."""
    code = main(["check-config", str(path)])
    return code, capsys.readouterr().err


def test_the_base_config_is_ok(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The tests' base configuration passes (each case below fails for its reason)."""
    assert check(config(tmp_path, ""), capsys) == (0, "")


@pytest.mark.parametrize(
    ("extra", "field", "named"),
    [
        ('[recognition]\nmethod = "nope"\n', "recognition.method", "nope"),
        (
            '[recognition]\nmodel = "MISSING/model.json"\n',
            "recognition.model",
            "MISSING/model.json",
        ),
        (
            '[watch]\ntls_cert_file = "MISSING/c.pem"\n'
            'tls_key_file = "MISSING/k.pem"\n',
            "watch.tls_cert_file",
            "MISSING/c.pem",
        ),
        (
            '[vehicle]\nsigning_key_file = "MISSING/key"\n',
            "vehicle.signing_key_file",
            "MISSING/key",
        ),
        (
            '[watch]\nwebsocket = "0.0.0.0:0"\ntoken = "change-me-before-flying"\n',
            "watch.token",
            "0.0.0.0",
        ),
        (
            '[status]\nlisten = "[::]:0"\n[watch]\ntoken = "change-me-before-flying"\n',
            "watch.token",
            "::",
        ),
    ],
    ids=[
        "unknown-method",
        "missing-model",
        "missing-tls",
        "missing-signing-key",
        "lan-listener-default-token",
        "lan-status-default-token",
    ],
)
def test_check_config_refuses_what_run_cannot_start(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: str,
    field: str,
    named: str,
) -> None:
    """Each configuration `run` cannot (or must not) start with is refused: 78,
    the field by dotted path and the offending file or address named."""
    extra = extra.replace("MISSING", str(tmp_path / "missing"))
    named = named.replace("MISSING", str(tmp_path / "missing"))
    code, err = check(config(tmp_path, extra), capsys)
    assert code == 78, err
    line = next((x for x in err.splitlines() if field in x), "")
    assert named in line, err


@needs_openssl
def test_tls_files_must_be_readable_and_match(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A certificate with another certificate's key is refused, naming both files."""
    cert, _ = openssl_pair(tmp_path, "a")
    _, other_key = openssl_pair(tmp_path, "b")
    code, err = check(
        config(
            tmp_path,
            f'[watch]\ntls_cert_file = "{cert}"\ntls_key_file = "{other_key}"\n',
        ),
        capsys,
    )
    assert code == 78
    assert str(cert) in err
    assert str(other_key) in err
    cert_b, key_b = tmp_path / "b-cert.pem", other_key
    matching = f'[watch]\ntls_cert_file = "{cert_b}"\ntls_key_file = "{key_b}"\n'
    assert check(config(tmp_path, matching), capsys)[0] == 0


def test_a_recording_directory_that_cannot_exist_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Recording on, into a path under a regular file: refused, naming both."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    extra = f'[recording]\nenabled = true\ndirectory = "{blocker}/sessions"\n'
    code, err = check(config(tmp_path, extra), capsys)
    assert code == 78
    assert "recording.directory" in err
    assert f"{blocker} is not a directory" in err
    ok = f'[recording]\nenabled = true\ndirectory = "{tmp_path}/new/sessions"\n'
    assert check(config(tmp_path, ok), capsys)[0] == 0
    assert not (tmp_path / "new").exists()  # checking creates nothing


def test_every_problem_is_listed_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Schema errors, every bad list element, missing files and unsafe
    combinations: all listed in one run."""
    missing = tmp_path / "missing"
    extra = f"""
[watch]
sensagram = "0.0.0.0:0"
sensagram_peers = ["10.0.0.1", "not-an-address", "also bad"]
token = "change-me-before-flying"
tls_cert_file = "{missing}/c.pem"
tls_key_file = "{missing}/k.pem"
[vehicle]
signing_key_file = "{missing}/key"
[recognition]
method = "nope"
[control]
k_yaw = -1.0
"""
    code, err = check(config(tmp_path, extra), capsys)
    assert code == 78
    for expected in (
        "control.k_yaw",
        "not-an-address",
        "also bad",
        "watch.token",
        "watch.tls_cert_file",
        "vehicle.signing_key_file",
        "recognition.method",
    ):
        assert expected in err, (expected, err)


@pytest.mark.parametrize(
    "extra",
    [
        '[watch]\ntls_cert_file = "MISSING/c.pem"\ntls_key_file = "MISSING/k.pem"\n',
        '[vehicle]\nsigning_key_file = "MISSING/key"\n',
        '[recognition]\nmodel = "MISSING/model.json"\n',
    ],
    ids=["missing-tls", "missing-signing-key", "missing-model"],
)
def test_run_exits_78_naming_the_file(tmp_path: Path, extra: str) -> None:
    """`run` refuses a configuration it cannot start with exit 78 (systemd's
    RestartPreventExitStatus) and names the file, before opening a socket."""
    extra = extra.replace("MISSING", str(tmp_path / "missing"))
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "wristlinkd",
            "run",
            "--config",
            str(config(tmp_path, extra)),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 78, done.stderr
    assert str(tmp_path / "missing") in done.stderr
    assert "listening" not in done.stderr
    assert "vehicle link on" not in done.stderr
