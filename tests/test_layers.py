"""The package's import graph flows one way (issue 20): a static walk of every module under rbmc/.

Every ``import`` and ``from ... import`` (module level, function-local, relative, under
``if TYPE_CHECKING``) of an rbmc module is mapped to the layer of its top-level subpackage (or
top-level module). A module may import its own layer and any earlier one; an import of a later
layer is a back-edge. Independently of the order, the graph between layers must have no cycle.

Layers, earliest first (rbmc/__init__.py only holds the version and lazy names: base):

  base      rbmc (root), rbmc.errors, rbmc._validate, rbmc.precision, rbmc.rotations, rbmc.stats,
            rbmc.vocab
  models    rbmc.models
  config    rbmc.config: at the side, reads only base and models (its schema's types)
  scenario  rbmc.scenario: validated config -> caves, robots, tasks (used by mc, dash, commands)
  wrench    rbmc.wrench
  plan      rbmc.plan
  workspace rbmc.workspace (wrench + models + plan.stance for its study; nothing later uses it)
  sim       rbmc.sim
  results   rbmc.results: the run directory's format (records, summaries, seals); mc writes
            through it and dash reads through it, so it sits below both
  mc        rbmc.mc
  dash      rbmc.dash
  commands  rbmc.commands, rbmc.cli
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "rbmc"

LAYERS = [
    {"rbmc", "errors", "_validate", "precision", "rotations", "stats", "vocab"},
    {"models"},
    {"config"},
    {"scenario"},
    {"wrench"},
    {"plan"},
    {"workspace"},
    {"sim"},
    {"results"},
    {"mc"},
    {"dash"},
    {"commands", "cli"},
]
RANK = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}
FORBIDDEN = {("dash", "mc"): "the dashboard reads the run directory (rbmc.results), never the evaluator"}
"""Edges the order allows but the design does not."""
INTERNAL = {"rbmc.mc.evaluator": "mc"}
"""Modules private to their unit: the evaluator's pieces are not an API (``rbmc plan`` plans
through rbmc.mc.planning, runs go through rbmc.mc.run)."""
PENDING: set[tuple[str, str]] = set()
"""(file, module) back-edges owned by work in flight, allowed until it lands (config -> sim was
one until rbmc.models.physics took PhysicsOptions); an entry that no longer exists fails
test_pending_edges_exist, so the list cannot go stale."""
NAMES = ["base", "models", "config", "scenario", "wrench", "plan", "workspace", "sim", "results", "mc", "dash",
         "commands"]


def module_name(path: pathlib.Path, root: pathlib.Path = ROOT) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def unit_of(module: str) -> str:
    """Top-level unit of a dotted rbmc module name: 'rbmc.mc.run' -> 'mc', 'rbmc' -> 'rbmc'."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "rbmc"


def imports_of(path: pathlib.Path, root: pathlib.Path = ROOT) -> list[tuple[int, str]]:
    """(line, absolute module) of every rbmc import in one file, at any depth of its AST."""
    tree = ast.parse(path.read_text(), str(path))
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            # "from rbmc import mc" imports the subpackage rbmc.mc; "from rbmc.mc import x" is rbmc.mc
            if mod == "rbmc":
                out += [(node.lineno, f"rbmc.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, mod))
    return [(line, m) for line, m in out if m == "rbmc" or m.startswith("rbmc.")]


def edges(root: pathlib.Path = ROOT) -> list[tuple[str, int, str, str, str]]:
    """(file, line, imported module, from unit, to unit) for every cross-unit import."""
    out = []
    for path in sorted(root.rglob("*.py")):
        src = unit_of(module_name(path, root))
        for line, mod in imports_of(path, root):
            dst = unit_of(mod)
            if dst != src:
                out.append((str(path.relative_to(root.parent)), line, mod, src, dst))
    return out


def back_edges(all_edges, pending=frozenset()) -> list[str]:
    bad = []
    for file, line, mod, src, dst in all_edges:
        if (file, mod) in pending:
            continue
        if src not in RANK or dst not in RANK:
            bad.append(f"{file}:{line} imports {mod}: unit {src if src not in RANK else dst!r} has no layer")
        elif RANK[dst] > RANK[src]:
            bad.append(f"{file}:{line} imports {mod}: {NAMES[RANK[src]]} ({src}) -> later layer "
                       f"{NAMES[RANK[dst]]} ({dst})")
        elif (src, dst) in FORBIDDEN:
            bad.append(f"{file}:{line} imports {mod}: {FORBIDDEN[src, dst]}")
        elif INTERNAL.get(mod, src) != src:
            bad.append(f"{file}:{line} imports {mod}: private to {INTERNAL[mod]}")
    return bad


def cycles(all_edges) -> list[list[str]]:
    """Strongly connected components with more than one unit (Tarjan), each sorted."""
    graph: dict[str, set[str]] = {}
    for _, _, _, src, dst in all_edges:
        graph.setdefault(src, set()).add(dst)
        graph.setdefault(dst, set())
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return comps


def test_every_unit_has_a_layer():
    units = {unit_of(module_name(p)) for p in ROOT.rglob("*.py")}
    assert units - set(RANK) == set(), f"add these to LAYERS: {sorted(units - set(RANK))}"


def test_no_back_edges():
    bad = back_edges(edges(), PENDING)
    assert not bad, "imports of a later layer:\n" + "\n".join(bad)


def test_pending_edges_exist():
    stale = PENDING - {(f, m) for f, _, m, _, _ in edges()}
    assert not stale, f"these edges are gone: remove them from PENDING: {sorted(stale)}"


def test_no_cycles_between_subpackages():
    all_edges = edges()
    comps = cycles(all_edges)
    detail = [f"{f}:{line} imports {m} ({s} -> {d})" for f, line, m, s, d in all_edges
              if any(s in c and d in c for c in comps)]
    assert not comps, f"import cycles between {comps}:\n" + "\n".join(detail)


# --- the checker itself catches what it must (on synthetic sources) -------------------------------

def _fake_edges(tmp_path, files: dict[str, str]):
    root = tmp_path / "rbmc"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return edges(root)


def test_checker_finds_local_relative_and_from_package_imports(tmp_path):
    e = _fake_edges(tmp_path, {
        "results/__init__.py": "",
        "results/summary.py": "def f():\n    from ..mc import physics\n",
        "mc/__init__.py": "from rbmc import results\n",
        "mc/run.py": "import rbmc.results.io\nfrom . import kernels\n",
        "models/cave.py": "if True:\n    from rbmc.dash.build import x\n",
        "dash/data.py": "from rbmc.mc.evaluator import LABELS\n",
        "commands/plan.py": "def run():\n    from rbmc.mc.evaluator import plan_stances\n",
    })
    found = {(f, m) for f, _, m, _, _ in e}
    assert found == {("rbmc/results/summary.py", "rbmc.mc"), ("rbmc/mc/__init__.py", "rbmc.results"),
                     ("rbmc/mc/run.py", "rbmc.results.io"), ("rbmc/models/cave.py", "rbmc.dash.build"),
                     ("rbmc/dash/data.py", "rbmc.mc.evaluator"), ("rbmc/commands/plan.py", "rbmc.mc.evaluator")}
    bad = back_edges(e)
    assert len(bad) == 4, bad
    assert bad[0] == "rbmc/commands/plan.py:2 imports rbmc.mc.evaluator: private to mc"
    bad = bad[1:]
    assert bad[0].startswith("rbmc/dash/data.py:1 imports rbmc.mc.evaluator: the dashboard reads")
    assert bad[1].startswith("rbmc/models/cave.py:2 imports rbmc.dash.build: models (models) -> later layer dash")
    assert bad[2] == "rbmc/results/summary.py:2 imports rbmc.mc: results (results) -> later layer mc (mc)"
    assert cycles(e) == [["mc", "results"]]


@pytest.mark.parametrize("src,dst,later", [("sim", "mc", True), ("mc", "sim", False), ("config", "sim", True),
                                            ("config", "models", False), ("results", "mc", True),
                                            ("dash", "mc", False), ("workspace", "plan", False)])
def test_layer_order(src, dst, later):
    assert (RANK[dst] > RANK[src]) is later
