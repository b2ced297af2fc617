"""Layering, read from the sources and the folder tree: a layer imports only the layers
below it, and no module imports another that (at any depth) imports it back.

The layers are the package's folders, bottom to top (a folder's rank is its place in
``LAYERS``; folders of one rank may not import each other). The root holds only the
package's ``__init__`` and the ``python -m jaxgrasp.X`` entry modules, which may import
``cli``; so may a folder's ``__main__``.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "jaxgrasp"

LAYERS: list[set[str]] = [
    {"runtime"},              # extras, compile cache, provenance: imports nothing of jaxgrasp
    {"model"},                # scenario, frames, paths, grasp, friction, kinematics, arms
    {"nlp"},                  # the solver: knows nothing of the model
    {"ocp"},                  # the optimal control problem on the model, its checks and plan type
    {"bound", "reference"},   # the convex bound; the CasADi + IPOPT reference
    {"planning"},             # the JAX plan: programs, batches, sensitivities, robust plans
    {"sim"},                  # the simulated cell
    {"studies"},              # sweep, campaign, front, path optimisation
    {"cli"},                  # every command's main
]
RANK = {folder: i for i, layer in enumerate(LAYERS) for folder in layer}
DATA_FOLDERS = {"scenarios"}   # package data, no modules


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every jaxgrasp module ``path`` imports, at any depth (lazy imports inside functions too);
    ``from jaxgrasp.a import b`` names ``jaxgrasp.a.b`` where that is a module."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("jaxgrasp"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.startswith("jaxgrasp"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if _is_module(sub) else node.module)
    return out


def _is_module(name: str) -> bool:
    p = PACKAGE.parent.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _modules() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in PACKAGE.rglob("*.py")}


def _folder(module: str) -> str | None:
    """The layer folder of a module, or None for the root's modules."""
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and (PACKAGE / parts[1]).is_dir()) else None


def test_every_folder_is_a_layer():
    folders = {p.name for p in PACKAGE.iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert folders - DATA_FOLDERS == set(RANK)


def test_the_root_holds_only_entry_modules():
    """Each root module but ``__init__`` is a ``python -m`` entry: it imports only ``cli``."""
    mods = _modules()
    for name, imps in mods.items():
        if name.count(".") == 1 and _folder(name) is None:
            assert {_folder(i) for i in imps} <= {"cli"}, (name, imps)


def _rank_violations(mods: dict[str, set[str]]) -> list[tuple[str, str]]:
    bad = []
    for name, imps in mods.items():
        src = _folder(name)
        if src is None:
            continue
        entry = name.endswith(".__main__")
        for imp in imps:
            dst = _folder(imp)
            if dst is None:
                if imp != "jaxgrasp":
                    bad.append((name, imp))   # a library module importing a root entry module
            elif dst != src and not (entry and dst == "cli") and RANK[dst] >= RANK[src]:
                bad.append((name, imp))
    return bad


def test_a_layer_imports_only_layers_below_it():
    assert not _rank_violations(_modules())


def _cycles(mods: dict[str, set[str]]) -> list[list[str]]:
    graph = {m: {i for i in imps if i in mods and not m.startswith(i + ".") and i != "jaxgrasp"}
             for m, imps in mods.items()}
    cycles: list[list[str]] = []
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    return cycles


def test_no_import_cycles():
    """No module reaches itself through the imports (lazy ones included), a package's
    ``__init__`` importing its own submodules aside."""
    assert not _cycles(_modules())


def test_the_model_imports_no_solver_sim_reference_or_extras():
    forbidden = ("casadi", "mujoco", "clarabel", "matplotlib")
    bad = {}
    for p in (PACKAGE / "model").rglob("*.py"):
        names = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module)
        hit = sorted(n for n in names if n.split(".")[0] in forbidden)
        if hit:
            bad[p.name] = hit
    assert not bad


def test_the_solver_knows_nothing_of_the_model():
    mods = _modules()
    assert not {m: sorted(i for i in imps if _folder(i) not in (None, "nlp"))
                for m, imps in mods.items() if _folder(m) == "nlp" and any(_folder(i) not in (None, "nlp") for i in imps)}


def test_loading_a_scenario_imports_no_other_model():
    """scenario.py is the bottom of the model (it imported arms to run the IK on load)."""
    assert not sorted(i for i in _modules()["jaxgrasp.model.scenario"] if i.startswith("jaxgrasp"))


def test_the_checks_can_fail():
    """The rules see a violation: the model importing the planner, a library module importing
    a root entry module, and a circle through two modules."""
    mods = _modules()
    upward = dict(mods, **{"jaxgrasp.model.arms": mods["jaxgrasp.model.arms"] | {"jaxgrasp.planning.planner"}})
    assert _rank_violations(upward) == [("jaxgrasp.model.arms", "jaxgrasp.planning.planner")]
    entry = dict(mods, **{"jaxgrasp.ocp.plots": mods["jaxgrasp.ocp.plots"] | {"jaxgrasp.sweep"}})
    assert _rank_violations(entry) == [("jaxgrasp.ocp.plots", "jaxgrasp.sweep")]
    circle = dict(mods, **{"jaxgrasp.model.frames": mods["jaxgrasp.model.frames"] | {"jaxgrasp.model.arms"}})
    assert any({"jaxgrasp.model.frames", "jaxgrasp.model.arms"} <= set(c) for c in _cycles(circle))
