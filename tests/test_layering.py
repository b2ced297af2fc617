"""Layering (issue 19), read from the sources: no library module imports a command-line
module, and the model modules import no solver, simulation or reference code."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "jaxgrasp"

COMMAND_LINES = {"jaxgrasp.solve", "jaxgrasp.sweep", "jaxgrasp.campaign", "jaxgrasp.rollout",
                 "jaxgrasp.sim.cli", "jaxgrasp.robust_cli"}   # robust_cli: the --robust half of solve
"""Modules that are command lines (``python -m ...``); only they may import each other."""

MODELS = {"jaxgrasp.scenario", "jaxgrasp.frames", "jaxgrasp.bspline", "jaxgrasp.orientation",
          "jaxgrasp.path", "jaxgrasp.grasp", "jaxgrasp.friction", "jaxgrasp.kinematics",
          "jaxgrasp.arms", "jaxgrasp.certificate"}
"""The grasp model: what the solver, the simulation and the reference build on."""

NOT_FOR_MODELS = ("jaxgrasp.solver", "jaxgrasp.blocktri", "jaxgrasp.planner", "jaxgrasp.problem",
                  "jaxgrasp.sim", "jaxgrasp.casadi_ref", "casadi", "mujoco")


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth (lazy imports inside functions too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def _modules() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in PACKAGE.rglob("*.py")}


def test_no_library_module_imports_a_command_line():
    bad = {m: sorted(i for i in imps if i in COMMAND_LINES)
           for m, imps in _modules().items() if m not in COMMAND_LINES}
    assert not {m: v for m, v in bad.items() if v}


def test_model_modules_import_no_solver_sim_or_reference():
    mods = _modules()
    assert MODELS <= set(mods)
    bad = {m: sorted(i for i in mods[m] if i.startswith(NOT_FOR_MODELS)) for m in MODELS}
    assert not {m: v for m, v in bad.items() if v}


def test_loading_a_scenario_imports_no_other_model():
    """scenario.py is the bottom of the model (it imported arms to run the IK on load)."""
    assert not sorted(i for i in _modules()["jaxgrasp.scenario"] if i.startswith("jaxgrasp"))
