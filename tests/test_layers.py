"""The package's layers, as ``docs/design.md`` states them (section "Layers"), hold in the code.

The test reads every module of the package (``crowdnav_mz``, ``crowdnav_mz.agents``,
``crowdnav_mz.policies``, ``crowdnav_mz.scenarios``) as source, collects every import of a project
module — at the top of the file and inside functions alike — and fails on a module that no layer
names, on an import of a higher layer, on an import of a command module, and on any cycle.
"""

from __future__ import annotations

import ast
import fnmatch
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"crowdnav_mz": ROOT / "crowdnav_mz", "crowdnav_mz.agents": ROOT / "agents",
            "crowdnav_mz.policies": ROOT / "policies", "crowdnav_mz.scenarios": ROOT / "scenarios"}
DESIGN = ROOT / "docs" / "design.md"
COMMANDS_LAYER = "commands"


def project_modules() -> dict[str, Path]:
    mods = {}
    for pkg, folder in PACKAGES.items():
        for f in sorted(folder.glob("*.py")):
            mods[pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"] = f
    return mods


def imports_of(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """Project modules that ``name`` imports anywhere in its source (``from pkg import sub``
    counts as importing ``pkg.sub`` when that is a module)."""
    package = name if path.stem == "__init__" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(parts + ([target] if target else []))
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.add(sub if sub in mods else target)
    return {m for m in out if m in mods and m != name}


def documented_layers() -> list[tuple[str, list[str]]]:
    """``[(layer name, [module patterns])]`` from the numbered list under ``## Layers``."""
    text = DESIGN.read_text()
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    items: list[str] = []
    for line in section.splitlines():
        if re.match(r"^\d+\. \*\*", line):
            items.append(line)
        elif items and line.startswith(" ") and line.strip():
            items[-1] += " " + line.strip()
    layers = []
    for item in items:
        name = re.match(r"^\d+\. \*\*(.+?)\*\*", item).group(1)
        layers.append((name, [p for p in re.findall(r"`([\w.*]+)`", item)
                              if p.split(".")[0] == "crowdnav_mz"]))
    return layers


def layer_of(mods: dict[str, Path]) -> dict[str, int]:
    layers = documented_layers()
    where: dict[str, int] = {}
    for name in mods:
        hits = [i for i, (_, patterns) in enumerate(layers)
                if any(fnmatch.fnmatchcase(name, p) for p in patterns)]
        if hits:
            where[name] = hits[0]
    return where


def test_the_design_notes_state_the_layers():
    layers = documented_layers()
    assert len(layers) >= 6, layers
    assert layers[-1][0] == COMMANDS_LAYER


def test_every_module_has_a_layer():
    mods = project_modules()
    where = layer_of(mods)
    assert sorted(set(mods) - set(where)) == [], "modules that docs/design.md's Layers section does not place"


def test_every_import_goes_down_or_stays_in_its_layer():
    mods = project_modules()
    where = layer_of(mods)
    names = [n for n, _ in documented_layers()]
    upward = [f"{m} ({names[where[m]]}) imports {t} ({names[where[t]]})"
              for m, f in mods.items() for t in sorted(imports_of(m, f, mods))
              if m in where and t in where and where[t] > where[m]]
    assert upward == []


def test_nothing_imports_a_command_module():
    mods = project_modules()
    where = layer_of(mods)
    commands = {m for m, i in where.items() if documented_layers()[i][0] == COMMANDS_LAYER}
    assert commands, "the commands layer names no module"
    offenders = [f"{m} imports {t}" for m, f in mods.items()
                 for t in sorted(imports_of(m, f, mods) & commands)]
    assert offenders == []


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_cycles_not_even_inside_functions():
    mods = project_modules()
    # The root package's __init__ is the facade users import; a module importing
    # ``crowdnav_mz.x`` runs it first by Python's rules, not by choice, so it is not an edge.
    graph = {m: imports_of(m, f, mods) - {"crowdnav_mz"} for m, f in mods.items()}
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


@pytest.mark.parametrize("graph, cycle", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a", "b", "c", "a"]),
    ({"a": {"b"}, "b": set(), "c": {"c"}}, ["c", "c"]),
    ({"a": {"b", "c"}, "b": {"c"}, "c": set()}, None),
])
def test_the_cycle_finder_finds_cycles(graph, cycle):
    assert find_cycle(graph) == cycle


def test_imports_inside_functions_are_seen(tmp_path):
    mods = {"crowdnav_mz.x": tmp_path / "x.py", "crowdnav_mz.y": tmp_path / "y.py",
            "crowdnav_mz.agents": tmp_path / "agents" / "__init__.py",
            "crowdnav_mz.agents.z": tmp_path / "agents" / "z.py"}
    mods["crowdnav_mz.x"].write_text(
        "import numpy\n\ndef f():\n    from crowdnav_mz import y\n    from crowdnav_mz.agents.z import g\n")
    assert imports_of("crowdnav_mz.x", mods["crowdnav_mz.x"], mods) == {"crowdnav_mz.y",
                                                                        "crowdnav_mz.agents.z"}


def private_reads(name: str, path: Path, mods: dict[str, Path]) -> list[str]:
    """``_names`` that ``name`` takes from another project module: ``from m import _x`` (a
    private module itself, such as ``crowdnav_mz._kernels``, may be imported as a whole) and
    ``m._x`` through a name bound to a project module."""
    tree = ast.parse(path.read_text(), str(path))
    bound: dict[str, str] = {}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("crowdnav_mz"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                if sub in mods:
                    bound[a.asname or a.name] = sub
                elif a.name.startswith("_") and node.module != name:
                    found.append(f"from {node.module} import {a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name in mods and a.asname:
                    bound[a.asname] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in bound and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            found.append(f"{bound[node.value.id]}.{node.attr}")
    return found


def test_no_module_reads_another_modules_private_names():
    mods = project_modules()
    offenders = [f"{m}: {r}" for m, f in mods.items() for r in private_reads(m, f, mods)]
    assert offenders == []


def test_private_reads_are_seen(tmp_path):
    path = tmp_path / "x.py"
    path.write_text("from crowdnav_mz.env import _wrap, ROBOT\nfrom crowdnav_mz import _kernels as k\n"
                    "from crowdnav_mz import rendering\n\ndef f():\n    return rendering._font(3), k.observe\n")
    mods = {"crowdnav_mz.x": path, "crowdnav_mz.env": path, "crowdnav_mz._kernels": path,
            "crowdnav_mz.rendering": path}
    assert private_reads("crowdnav_mz.x", path, mods) == ["from crowdnav_mz.env import _wrap",
                                                          "crowdnav_mz.rendering._font"]
