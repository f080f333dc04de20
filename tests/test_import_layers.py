"""The package graph points one way: KITTI files -> dataset layout -> depth sources -> SCADC -> segmenter ->
evaluation -> report, with the pipeline below the command line and the pure model packages at the bottom.

Every ``import`` of ``depthseg/``, ``scadc/`` and ``ssma/`` (those inside functions included) is read with ``ast``
and mapped to its unit: a subpackage (``depthseg.depth``), a top-level module (``depthseg.errors``), the package
root (``depthseg``, its ``__version__``) or a model package (``scadc``, ``ssma``). A unit may import only from units
of a lower layer of :data:`LAYERS`; units of one layer are independent of each other.
"""

from __future__ import annotations

import ast
import functools
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("depthseg", "scadc", "ssma")

#: The layers, highest first; the one place that says which way imports go. Why this order:
#: - ``cli`` parses a command line and calls one package function; ``pipeline`` strings ``depthseg`` commands
#:   into a resumable job and gets the runner of those commands from the CLI (it never imports ``cli``).
#: - ``report`` turns evaluations into the comparison; it reads evaluations, nothing reads it.
#: - ``segmentation`` (segmenters, their data, tasks, evaluation; SCADC + SSMA too) reads network inputs made by
#:   ``encodings`` (HHA, JET; holes filled with IP-Basic from ``depth``).
#: - ``depth``: every depth source, SCADC's own among them (``depth/scadc_source.py`` runs a trained SCADC), and the
#:   depth evaluation. So SCADC's training task, ``completion``, is below it: it reads the stereo and lidar maps
#:   it fuses as files of the dataset layout, never through the depth package.
#: - ``data`` (dataset import and layout), ``synth`` (a synthetic world in KITTI's layout), ``engine`` (the
#:   training loop, knows no task) and ``export`` (ONNX conversion and its onnxruntime check, knows no model: the
#:   models' specs live with their tasks, the registry in ``cli/export.py``) are independent of each other.
#: - ``geometry`` (projection, disparity, lower/upper scene regions, image sizes), ``parallel`` (the tools' process
#:   pool), ``io`` (KITTI readers and writers), ``configs`` (where the shipped configs are), ``errors``, the root
#:   package (``__version__``).
#: - ``scadc`` and ``ssma``: pure model packages, never importing ``depthseg`` (nor each other).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("depthseg.__main__",),
    ("depthseg.cli",),
    ("depthseg.pipeline",),
    ("depthseg.report",),
    ("depthseg.segmentation",),
    ("depthseg.encodings",),
    ("depthseg.depth",),
    ("depthseg.completion",),
    ("depthseg.data", "depthseg.synth", "depthseg.engine", "depthseg.export"),
    ("depthseg.geometry", "depthseg.parallel"),
    ("depthseg.io", "depthseg.configs"),
    ("depthseg.errors", "depthseg"),
    ("scadc", "ssma"),
)

#: Imports allowed against the layers: (importer unit, imported unit) -> why (none today). An entry that no
#: longer matches a real import fails the check, so the list cannot go stale.
ALLOWED: dict[tuple[str, str], str] = {}

#: What the pure model packages may import besides the standard library and themselves.
MODEL_DEPENDENCIES = {"torch", "torchvision", "numpy"}


def _unit(module: str) -> str | None:
    """The unit of a dotted module name, None for a module outside the three packages."""
    parts = module.split(".")
    if parts[0] not in PACKAGES:
        return None
    if parts[0] != "depthseg" or len(parts) == 1:
        return parts[0]
    sub = ROOT / "depthseg" / parts[1]
    return f"depthseg.{parts[1]}" if sub.is_dir() or sub.with_suffix(".py").is_file() else "depthseg"


def _module_name(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    return ".".join(parts[:-1] if is_package else parts), is_package


def _imported(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in a file; ``from X import y`` gives ``X.y`` (y may be a module)."""
    name, is_package = _module_name(path)
    package = name.split(".") if is_package else name.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            out += [(node.lineno, f"{module}.{a.name}") for a in node.names]
    return out


def _files() -> list[Path]:
    files = [p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))]
    assert len(files) > 50, "the packages' sources were not found"
    return files


@functools.cache
def _edges() -> dict[tuple[str, str], list[str]]:
    """``(importer unit, imported unit)`` -> where (``file:line``), for imports between different units."""
    edges: dict[tuple[str, str], list[str]] = defaultdict(list)
    for path in _files():
        src = _unit(_module_name(path)[0])
        for line, module in _imported(path):
            dst = _unit(module)
            if dst is not None and dst != src:
                edges[(src, dst)].append(f"{path.relative_to(ROOT)}:{line}")
    return dict(edges)


def _level() -> dict[str, int]:
    return {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def test_every_unit_has_a_layer():
    units = {_unit(_module_name(p)[0]) for p in _files()}
    level = _level()
    assert len(level) == sum(map(len, LAYERS)), "a unit is named in two layers"
    assert sorted(units - set(level)) == [], "a package without a layer: add it to LAYERS"
    assert sorted(set(level) - units) == [], "LAYERS names a unit that does not exist"


def test_imports_go_down_the_layers_only():
    level = _level()
    wrong = []
    for (src, dst), where in sorted(_edges().items()):
        if level[dst] > level[src] or (src, dst) in ALLOWED:
            continue
        how = "an upward import" if level[dst] < level[src] else "an import between units of one layer"
        wrong.append(f"{where[0]}: {src} imports {dst}, {how}" + (f" (and {len(where) - 1} more)" if where[1:] else ""))
    assert not wrong, "\n".join(wrong)


def test_the_allowed_exceptions_still_exist():
    # an entry whose import is gone must go too, so that the list never silently allows more than it says
    edges = _edges()
    stale = [f"{src} -> {dst} ({owner})" for (src, dst), owner in ALLOWED.items() if (src, dst) not in edges]
    assert not stale, f"ALLOWED lists imports that no longer exist: {stale}"


def test_no_cycle_between_units():
    graph: dict[str, set[str]] = defaultdict(set)
    for src, dst in _edges():
        if (src, dst) not in ALLOWED:
            graph[src].add(dst)
    state: dict[str, int] = {}  # 1 = on the path, 2 = done
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join([*path[path.index(nxt):], nxt]))
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, "import cycles between units:\n" + "\n".join(cycles)


@pytest.mark.parametrize("package", ["scadc", "ssma"])
def test_model_packages_import_only_torch_numpy_and_the_standard_library(package):
    outside = set()
    for path in sorted((ROOT / package).rglob("*.py")):
        for _, module in _imported(path):
            top = module.split(".")[0]
            if top not in (package, "__future__") and top not in sys.stdlib_module_names:
                outside.add(top)
    assert outside <= MODEL_DEPENDENCIES, f"{package} imports {sorted(outside - MODEL_DEPENDENCIES)}"


def test_the_graph_holds_the_imports_inside_functions():
    # not vacuous: the SCADC depth source imports the SCADC task inside a function (torch only when it runs)
    edges = _edges()
    assert any(w.startswith("depthseg/depth/scadc_source.py") for w in edges[("depthseg.depth", "depthseg.completion")])
    assert ("depthseg.cli", "depthseg.pipeline") in edges and len(edges) > 40
