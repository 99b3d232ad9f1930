"""The core and learning do no I/O: no module there imports an I/O library.

CI also runs import-linter (`lint-imports`) with the full layer contract;
this test keeps the rule visible in the test suite itself.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "wristlinkd"
CORE = PACKAGE / "core"
LEARNING = PACKAGE / "learning"
FORBIDDEN = {
    "asyncio",
    "socket",
    "select",
    "time",
    "os",
    "threading",
    "subprocess",
    "websockets",
    "pymavlink",
    "mavsdk",
    "matplotlib",
    "io",
    "pathlib",
    "shutil",
}
#: What a module of each pure package may import of wristlinkd.
ALLOWED_INTERNAL = {
    CORE: ("wristlinkd.core",),
    LEARNING: ("wristlinkd.core", "wristlinkd.learning"),
}
PURE = [(root, p) for root in ALLOWED_INTERNAL for p in sorted(root.rglob("*.py"))]


@pytest.mark.parametrize(
    ("root", "path"), PURE, ids=lambda x: x.name if isinstance(x, Path) else str(x)
)
def test_pure_module_imports_no_io(root: Path, path: Path) -> None:
    """A core module imports no I/O library and nothing of wristlinkd outside
    core; a learning module no I/O library and only core and learning."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            top = name.split(".")[0]
            assert top not in FORBIDDEN, f"{path.name} imports {name}"
            if top == "wristlinkd":
                assert name.startswith(ALLOWED_INTERNAL[root]), f"{path} imports {name}"


def test_the_scan_sees_the_core() -> None:
    """The scan is not vacuous: it finds the core's modules."""
    names = {p.stem for p in CORE.rglob("*.py")}
    assert {"machine", "control", "haptics", "runner"} <= names
    learning = {p.stem for p in LEARNING.rglob("*.py")}
    assert {"training", "spotter_training", "crossval", "forearm"} <= learning
