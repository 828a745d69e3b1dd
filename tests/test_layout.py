"""The package layout shows the data flow: imports only go down the layers, no private name
crosses a module boundary, and the public API of ``import flatspin_jax as fs`` stays.

Layers, top to bottom (README.md, "Layout"): cli > reproduce > app > design > batch >
recovery > analytic > physics > programs (the compiled-program store, which imports nothing
of the package). A module may import from its own layer or any layer below.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "flatspin_jax"
LAYERS = ["programs", "physics", "analytic", "recovery", "batch", "design", "app", "reproduce",
          "cli"]


def _layer(module: str) -> int | None:
    """Layer index of a dotted module name inside the package (None: the package root)."""
    parts = module.split(".")
    if parts[0] != "flatspin_jax" or len(parts) == 1:
        return None
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else None


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        yield path, ".".join(parts), is_pkg


def _imports(path, module, is_pkg):
    """(target module, imported names, line) of every import in the file, absolute."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if is_pkg else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield target, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node.lineno


def test_imports_only_go_down_the_layers():
    bad = []
    for path, module, is_pkg in _modules():
        own = _layer(module)
        if own is None:  # the package root re-exports the public API
            continue
        for target, names, line in _imports(path, module, is_pkg):
            if not target.startswith("flatspin_jax"):
                continue
            # "from ..batch import zonemap" imports a module of that layer
            dest = _layer(target)
            if dest is None and target == "flatspin_jax" and names:
                dest = min((_layer(f"flatspin_jax.{n}") for n in names
                            if _layer(f"flatspin_jax.{n}") is not None), default=None)
            if dest is not None and dest > own:
                bad.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {target}")
    assert not bad, "imports up the layers:\n" + "\n".join(bad)


def test_no_private_name_crosses_a_module():
    bad = []
    for path, module, is_pkg in _modules():
        for target, names, line in _imports(path, module, is_pkg):
            if not target.startswith("flatspin_jax") or target == module:
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                bad.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {private} "
                           f"from {target}")
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


@pytest.mark.parametrize("name", [
    "simulate", "recovery_metrics", "Spacecraft", "SolverOptions", "Trajectory", "flat_spin",
    "nutated_state", "motion_name", "motion_code", "MOTION_NAMES", "Thruster", "polar_torque",
    "delta_E_max", "delta_E_sep", "analytic",
])
def test_public_api_is_kept(name):
    import flatspin_jax as fs

    assert hasattr(fs, name)


def test_code_cites_the_papers_and_the_repository_only():
    import re

    root = PACKAGE.parent
    pattern = re.compile(r"DESIGN\.md|STYLE\.md|STYLE [0-9]|\b[Ii]ssue [0-9]+")
    bad = []
    for folder in ("flatspin_jax", "tests", "experiments"):
        for path in sorted((root / folder).rglob("*.py")):
            for i, text in enumerate(path.read_text().splitlines(), 1):
                if pattern.search(text) and path.name != "test_layout.py":
                    bad.append(f"{path.relative_to(root)}:{i}: {text.strip()}")
    assert not bad, "citations of planning notes or issue numbers:\n" + "\n".join(bad)
