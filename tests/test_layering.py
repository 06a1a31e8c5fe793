"""The package's layering: every import points down the pipeline, and no two modules import each other.

Reads every module's imports with ``ast`` (module-level and function-local alike: a local import
is still a dependency) and checks them against the layer table below, which is the one in
``docs/architecture.md``.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "torchmocap"

LAYERS = [  # bottom to top: a module may import from its own layer's package and from lower layers
    ["torchmocap._version", "torchmocap.schema"],
    ["torchmocap.geometry"],
    ["torchmocap.body", "torchmocap.imaging", "torchmocap.cues", "torchmocap.filters", "torchmocap.metrics"],
    ["torchmocap.blobs", "torchmocap.sources", "torchmocap.synth"],
    ["torchmocap.tracking"],
    ["torchmocap.config"],
    ["torchmocap.outputs"],
    ["torchmocap.viz"],
    ["torchmocap.pipeline", "torchmocap.refine"],  # refine: the refinement library (track passes it to the pipeline)
    ["torchmocap.evaluation"],
    ["torchmocap.cli_common"],  # the commands' shared options and error handling
    ["torchmocap.track", "torchmocap.evaluate", "torchmocap.export", "torchmocap.colors", "torchmocap.calibrate",
     "torchmocap.refine.__main__"],  # a package's `python -m` entry (__main__) is a command of its own
    ["torchmocap", "torchmocap.calibration"],  # the public API re-exports; the old name of `calibrate stereo`
]
RANK = {unit: rank for rank, units in enumerate(LAYERS) for unit in units}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def unit_of(module: str) -> str:
    """The layer unit of a module: ``torchmocap.x`` for ``torchmocap.x.y.z``."""
    if module.endswith(".__main__"):  # a package's command (`python -m torchmocap.refine`): its own unit
        return module
    parts = module.split(".")
    return ".".join(parts[:2])


def imports_of(path: Path) -> set[str]:
    """The torchmocap modules ``path`` imports (``from a.b import c`` gives ``a.b.c`` when that is
    a module, else ``a.b``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.split(".")[0] != "torchmocap":
                continue
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                out.add(sub if sub in MODULES else node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "torchmocap"}
        elif isinstance(node, ast.ImportFrom) and node.level:
            raise AssertionError(f"{path}: relative import (the package uses absolute imports)")
    return out


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}
GRAPH = {name: imports_of(path) for name, path in MODULES.items()}


def test_every_module_has_a_layer():
    missing = sorted({unit_of(m) for m in MODULES} - set(RANK))
    assert not missing, f"modules outside the layer table: {missing}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module):
    rank = RANK[unit_of(module)]
    upward = [dep for dep in GRAPH[module] if unit_of(dep) != unit_of(module) and RANK[unit_of(dep)] >= rank]
    assert not upward, f"{module} (layer {rank}) imports from the same or a higher layer: {upward}"


def test_no_import_cycles():
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    cycles = []

    def visit(node, stack):
        state[node] = 1
        for dep in sorted(GRAPH.get(node, ())):
            if dep == node or dep not in GRAPH:
                continue
            if state.get(dep) == 1:
                cycles.append(stack[stack.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, stack + [dep])
        state[node] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_the_table_catches_an_upward_import(tmp_path):
    """The checker itself: a body module importing the tracker is reported."""
    fake = tmp_path / "torchmocap" / "body" / "bad.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("from torchmocap.tracking.tracker import Tracker\n")
    deps = imports_of(fake)
    assert any(RANK[unit_of(d)] > RANK["torchmocap.body"] for d in deps)


def test_no_module_is_over_400_lines():
    long = {name: n for name, path in MODULES.items() if (n := len(path.read_text().splitlines())) > 420}
    assert not long, f"modules over ~400 lines (split them along their seams): {long}"
