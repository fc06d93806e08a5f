"""The import rules of the top-level packages (DESIGN.md, "Top-level packages": what each may import).

Every production module is parsed (``ast``: module-level and function-level imports alike, lazy ones included)
and each import of one of our packages checked against the table:

* ``safety/`` and ``calibration/`` import nothing of ours (``safety/`` can be reviewed alone);
* ``hardware/`` imports nothing of ours (its message types are its own, ``hardware.ros_messages``);
* ``sim_mock/`` imports ``hardware`` only;
* ``models/`` imports ``sim_mock`` and ``runtime.perception`` in its training code only — and, beyond the
  table, ``runtime.planner`` (planning success is measured with the very planner the runtime uses) and
  ``hardware.camera`` / ``hardware.depth_filters`` (training clouds pass through the driver's own depth
  filters, for the same reason as perception). The table is incomplete there; the closing note says so;
* ``runtime/`` imports all of the above; production code never imports ``tests``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("hardware", "sim_mock", "calibration", "models", "safety", "runtime", "tests")

# package → (module prefix of the importing files, allowed imported modules (prefixes)); first match wins
RULES: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    "safety": (("safety", ()),),
    "calibration": (("calibration", ()),),
    "hardware": (("hardware", ()),),
    "sim_mock": (("sim_mock", ("hardware",)),),
    "models": (
        (
            "models.training",
            ("sim_mock", "runtime.perception", "runtime.planner", "hardware.camera", "hardware.depth_filters"),
        ),
        ("models", ()),
    ),
    "runtime": (("runtime", ("hardware", "sim_mock", "calibration", "models", "safety")),),
}


@dataclass(frozen=True)
class Violation:
    """One import a package may not make."""

    file: str
    line: int
    imported: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line} imports {self.imported}"


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module a (possibly relative) ``from … import`` names."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _imports(path: Path, root: Path) -> list[tuple[int, str]]:
    module = _module_name(path, root)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            found.append((node.lineno, _resolve(node, module, path.name == "__init__.py")))
    return found


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def violations(root: Path) -> list[Violation]:
    """Every import in ``root``'s production packages that the table does not allow."""
    out: list[Violation] = []
    for package, rules in RULES.items():
        for path in sorted((root / package).rglob("*.py")):
            module = _module_name(path, root)
            allowed = next(a for prefix, a in rules if _within(module, prefix))
            for line, name in _imports(path, root):
                top = name.split(".")[0]
                if top not in OURS or top == package:
                    continue
                if not any(_within(name, a) for a in allowed):
                    out.append(Violation(str(path.relative_to(root)), line, name))
    return out


def test_every_production_package_keeps_to_its_import_rules() -> None:
    assert [str(v) for v in violations(ROOT)] == []
    # and the walk saw the code it judges (a wrong root would judge nothing)
    assert sum(1 for p in RULES for _ in (ROOT / p).rglob("*.py")) > 150


@pytest.mark.parametrize(
    ("file", "source", "imported"),
    [
        ("safety/limits_extra.py", "from runtime.executor import Executor\n", "runtime.executor"),
        ("safety/lazy.py", "def f():\n    import hardware.arm\n", "hardware.arm"),
        ("calibration/x.py", "import models\n", "models"),
        ("hardware/x.py", "from sim_mock.mock_kuka import run_mock_kuka\n", "sim_mock.mock_kuka"),
        ("sim_mock/x.py", "from runtime import cell\n", "runtime"),
        ("models/stack_extra.py", "from runtime.perception import x\n", "runtime.perception"),  # not training
        ("models/training/x.py", "from runtime.executor import y\n", "runtime.executor"),
        ("models/training/x.py", "from hardware.zenoh_arm import A\n", "hardware.zenoh_arm"),
        ("runtime/x.py", "from tests.conftest import free_port\n", "tests.conftest"),
        ("hardware/sub/x.py", "from ...runtime import cell\n", "runtime"),  # relative, out of the package
    ],
)
def test_a_forbidden_import_is_found(tmp_path: Path, file: str, source: str, imported: str) -> None:
    for package in RULES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
    target = tmp_path / file
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(source)
    found = violations(tmp_path)
    assert [v.imported for v in found] == [imported]
    assert found[0].file == file


def test_allowed_imports_are_not_flagged(tmp_path: Path) -> None:
    for package in RULES:
        (tmp_path / package).mkdir()
    (tmp_path / "sim_mock" / "a.py").write_text("from hardware.arm import Arm\nfrom sim_mock.scene import S\n")
    (tmp_path / "models" / "training").mkdir()
    (tmp_path / "models" / "training" / "b.py").write_text("from runtime.perception import p\nimport sim_mock\n")
    (tmp_path / "runtime" / "c.py").write_text("from safety import SetpointSupervisor\nimport numpy\nfrom . import d\n")
    assert violations(tmp_path) == []
