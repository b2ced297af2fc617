"""Fuzz tests of the scenario loader and the command lines.

Random well-formed and malformed scenario files (missing and unknown keys and tables, wrong
types, NaN/inf, zero and negative masses and sizes, reversed limits, degenerate paths:
all control points equal, out of reach, through a singularity; corrupted TOML text) go
through :func:`jaxgrasp.model.scenario.load_scenario`: each either loads (every array finite) or
raises ScenarioError with a one-line message naming the file, the key and the value, and
never another exception. Random argument lists of ``python -m jaxgrasp.solve``, ``sweep``
and ``rollout`` run their real ``main(argv)`` in-process, chosen to end before any NLP or
simulation (an unreadable or malformed input somewhere, or a problem the static
certificate rejects): a nonzero exit with a one-line error, never a traceback. A few
subprocess cases plan for real (``--solver casadi --N 20``) under a per-case time limit.

The generators take a ``random.Random``: hypothesis drives them here (seeded, bounded to
about a minute), ``experiments/fuzz_campaign.py`` runs thousands of cases of them.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import random
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
BUNDLED_DIR = ROOT / "experiments" / "scenarios"

# ---------------------------------------------------------------------------------------
# A small TOML writer (the values the generators make: scalars, arrays, inline tables)
# ---------------------------------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(e) for e in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(e)}" for k, e in v.items()) + " }"
    raise TypeError(f"no TOML for {type(v).__name__}")


def to_toml(data: dict[str, Any]) -> str:
    """TOML text of a mapping: plain values first, then one [table] per dict value."""
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{json.dumps(k)}]")
            lines += [f"{json.dumps(k2)} = {_toml_value(v2)}" for k2, v2 in v.items()]
    return "\n".join(lines) + "\n"


def base_data(name: str) -> dict[str, Any]:
    return tomllib.loads((BUNDLED_DIR / f"{name}.toml").read_text())


# ---------------------------------------------------------------------------------------
# Scenario cases
# ---------------------------------------------------------------------------------------

_ODD = [float("nan"), float("inf"), float("-inf"), 0.0, -1.0, -1e-9, 1e-300, 1e300, 7, -3,
        "1.0", "", True, False, [], [1.0], {"a": 1.0}]
"""Replacement values of the wrong kind or out of range."""


def _leaf_paths(data: dict[str, Any]) -> list[tuple[str, ...]]:
    out = []
    for k, v in data.items():
        if isinstance(v, dict):
            out += [(k, *p) for p in _leaf_paths(v)] or [(k,)]
        else:
            out.append((k,))
    return out


def _get(d, path):
    for p in path[:-1]:
        d = d[p]
    return d


def _random_number(rnd: random.Random) -> Any:
    return rnd.choice(_ODD + [rnd.uniform(-10, 10), rnd.uniform(0, 1e-3), rnd.uniform(1e3, 1e6)])


def mutate_scenario(rnd: random.Random) -> tuple[str, str]:
    """(kind, TOML text) of one random scenario case."""
    data = base_data(rnd.choice(("3D1", "3D2", "6D1", "6D2")))
    kind = rnd.choices(
        ["valid", "missing", "unknown", "wrong_type", "bad_number", "bad_entry", "reversed",
         "equal_points", "out_of_reach", "singular", "rows", "no_seeds", "text"],
        weights=[6, 8, 6, 10, 12, 10, 6, 3, 3, 3, 5, 3, 8])[0]
    leaves = _leaf_paths(data)
    if kind == "valid":
        # mild, valid changes: the file loads unless the path leaves the arms' reach
        data["contact"]["mu"] = rnd.uniform(0.05, 1.5)
        data["object"]["mass"] = rnd.uniform(0.2, 5.0)
        data["limits"]["fp_max"] = rnd.uniform(data["limits"]["fp_min"] + 1.0, 200.0)
        data["path"]["position"] = [[c + rnd.uniform(-0.02, 0.02) for c in p] for p in data["path"]["position"]]
    elif kind == "missing":
        path = rnd.choice(leaves + [(t,) for t in data if isinstance(data[t], dict)])
        del _get(data, path)[path[-1]]
    elif kind == "unknown":
        where = rnd.choice([data] + [v for v in data.values() if isinstance(v, dict)])
        where[rnd.choice(["extra", "Mass", "mu ", "position2", "ik"])] = rnd.choice(_ODD[:10])
    elif kind == "wrong_type":
        path = rnd.choice(leaves)
        _get(data, path)[path[-1]] = rnd.choice(_ODD[6:] + ["ur10e", [["x"]], [[1, 2, 3]]])
    elif kind == "bad_number":
        path = rnd.choice([p for p in leaves if p[-1] not in ("name", "model")])
        _get(data, path)[path[-1]] = _random_number(rnd)
    elif kind == "bad_entry":
        # one entry of an array field (control points, sizes, bases, seeds, limits)
        arrays = [p for p in leaves if isinstance(_get(data, p)[p[-1]], list)]
        path = rnd.choice(arrays)
        arr = copy.deepcopy(_get(data, path)[path[-1]])
        if arr and isinstance(arr[0], list):
            row = rnd.randrange(len(arr))
            arr[row][rnd.randrange(len(arr[row]))] = _random_number(rnd)
        elif arr:
            arr[rnd.randrange(len(arr))] = _random_number(rnd)
        _get(data, path)[path[-1]] = arr
    elif kind == "reversed":
        li = data["limits"]
        choice = rnd.randrange(3)
        if choice == 0:
            li["fp_min"], li["fp_max"] = li["fp_max"], li["fp_min"]
        elif choice == 1:
            li["fp_min"] = li["fp_max"]
        else:
            li["jerk_max"] = [-abs(v) for v in li["jerk_max"]]
    elif kind == "equal_points":
        p0 = data["path"]["position"][rnd.randrange(len(data["path"]["position"]))]
        data["path"]["position"] = [list(p0) for _ in data["path"]["position"]]
    elif kind == "out_of_reach":
        f = rnd.choice([3.0, 10.0, -4.0])
        data["path"]["position"] = [[c * f for c in p] for p in data["path"]["position"]]
    elif kind == "singular":
        # through a base (the shoulder axis) or stretched to the arms' full length
        pts = data["path"]["position"]
        base = data["robots"][rnd.choice(["left_base", "right_base"])]["xyz"]
        k = rnd.randrange(len(pts))
        pts[k] = [base[0], base[1], base[2] + rnd.choice([0.18, 0.6, 1.45])]
    elif kind == "rows":
        pa = data["path"]
        choice = rnd.randrange(4)
        if choice == 0:
            pa["euler_xyz"] = pa["euler_xyz"][:-1]
        elif choice == 1:
            pa["degree"] = len(pa["position"]) + rnd.randrange(0, 3)
        elif choice == 2:
            pa["degree"] = rnd.choice([0, 2, -1, 3.0, "4"])
        else:
            pa["position"] = pa["position"][: rnd.randrange(0, 3)]
            pa["euler_xyz"] = pa["euler_xyz"][: len(pa["position"])]
    elif kind == "no_seeds":
        data.pop("ik", None) if rnd.random() < 0.5 else data["ik"].pop("q0_left")
    text = to_toml(data)
    if kind == "text":
        cut = rnd.randrange(len(text))
        text = rnd.choice([text[:cut], text[:cut] + rnd.choice(["[[[", "= =", "\x00", "]]", '"', "\ufffe"]) + text[cut:]])
    return kind, text


def check_load(path: Path) -> str:
    """'loaded' or 'rejected' (a clear ScenarioError); raises AssertionError otherwise."""
    from jaxgrasp.model import arms
    from jaxgrasp.model.scenario import ScenarioError, load_scenario

    try:
        scn = arms.resolve_ik(load_scenario(path))      # what a planning command does
    except ScenarioError as exc:
        msg = str(exc)
        assert "\n" not in msg, f"multi-line error: {msg!r}"
        assert msg.startswith(f"{path}: "), f"error does not name the file: {msg!r}"
        assert exc.key and f"{exc.key} = " in msg, f"error does not name key and value: {msg!r}"
        return "rejected"
    import jax

    for leaf in jax.tree_util.tree_leaves(scn):
        assert np.all(np.isfinite(np.asarray(leaf))), "a loaded scenario holds a non-finite number"
    return "loaded"


# ---------------------------------------------------------------------------------------
# Command-line cases (each ends before any NLP or simulation)
# ---------------------------------------------------------------------------------------


class Files:
    """Input files of the CLI cases, made once in ``folder``."""

    def __init__(self, folder: Path):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        text = (BUNDLED_DIR / "3D1.toml").read_text()
        lines = ["mu = 0.05" if ln.startswith("mu = ") else ln for ln in text.splitlines()]
        self.low_mu = folder / "low_mu.toml"
        self.low_mu.write_text("\n".join(lines) + "\n")
        self.not_toml = folder / "bad.toml"
        self.not_toml.write_text(text[: len(text) // 3] + "\n[[[\n")
        self.bad_key = folder / "bad_key.toml"
        self.bad_key.write_text(text.replace("mass = 2.022", 'mass = "heavy"'))
        self.missing = folder / "missing.toml"
        self.a_dir = folder / "a_dir"
        self.a_dir.mkdir(exist_ok=True)
        self.results_dir = folder / "old_sweep"
        self.results_dir.mkdir(exist_ok=True)
        (self.results_dir / "results.json").write_text("{}")
        N = 4
        good = {"scenario": "3D1", "status": "converged", "t": np.linspace(0, 0.3, N + 1).tolist(),
                **{k: [0.0] * (N + 1) for k in ("s", "s_dot", "fp_dot", "s_ddot", "fp_ddot")},
                "f_p": [24.69] * (N + 1), "u": [[0.0, 0.0]] * N}
        text_good = json.dumps(good, indent=1)
        self.plans = {}
        for name, content in {
            "truncated": text_good[: len(text_good) // 2],
            "list": "[1, 2, 3]",
            "empty": "",
            "infeasible": json.dumps({**good, "status": "infeasible"}),
            "other_scenario": json.dumps({**good, "scenario": "3D2"}),
            "no_status": json.dumps({k: v for k, v in good.items() if k != "status"}),
            "nan_u": json.dumps({**good, "u": [[float("nan"), 0.0]] * N}),
            "string_s": json.dumps({**good, "s": ["0"] * (N + 1)}),
            "short_f_p": json.dumps({**good, "f_p": [1.0]}),
            "no_u": json.dumps({k: v for k, v in good.items() if k != "u"}),
            "neg_t": json.dumps({**good, "t": [0.0, -1.0, -2.0, -3.0, -4.0]}),
            "u_3col": json.dumps({**good, "u": [[0.0, 0.0, 0.0]] * N}),
        }.items():
            p = folder / f"plan_{name}.json"
            p.write_text(content)
            self.plans[name] = p
        self.missing_plan = folder / "no_plan.json"


# plans refused by their recorded status or scenario: never given with --force (it would run)
_REFUSED_BY_RECORD = ("infeasible", "other_scenario", "no_status")


def _num_token(rnd: random.Random) -> str:
    return rnd.choice(["0", "1", "-3", "2", "20", "1e9", "nan", "inf", "-inf", "x", "", "0.5",
                       "3.7", "1,2", "0:1", "1:0", ":", "0.4:0.6:0", "0.4:0.6:2", "0.4:0.6:x",
                       "--", "1e400"])


def solve_args(rnd: random.Random, f: Files) -> list[str]:
    """An argument list of jaxgrasp.cli.solve that fails before any NLP (or certifies it away)."""
    scen = rnd.choice([str(f.low_mu), str(f.not_toml), str(f.bad_key), str(f.missing),
                       str(f.a_dir), "3D9", "", "-x", "6d1"])
    args = [scen]
    for _ in range(rnd.randrange(0, 6)):
        opt = rnd.choice(["--variant", "--formulation", "--N", "--points", "--node-only",
                          "--solver", "--json", "--plot", "--bogus", "--N="])
        if opt in ("--node-only", "--bogus", "--N="):
            args.append(opt + (_num_token(rnd) if opt == "--N=" else ""))
            continue
        val = {"--variant": rnd.choice(["const", "vary", "both", ""]),
               "--formulation": rnd.choice(["reduced", "full", "half"]),
               "--N": _num_token(rnd), "--points": _num_token(rnd),
               "--solver": rnd.choice(["jax", "casadi", "ipopt"]),
               "--json": rnd.choice([str(f.folder / "out.json"), str(f.a_dir), "/proc/no/x.json"]),
               "--plot": str(f.folder / "out.png")}[opt]
        args += [opt] if rnd.random() < 0.05 else [opt, val]
    if rnd.random() < 0.2:
        rnd.shuffle(args)
    return args


def sweep_args(rnd: random.Random, f: Files) -> list[str]:
    """An argument list of jaxgrasp.studies.sweep.run that fails in parsing or validation."""
    from jaxgrasp.studies.sweep.run import valid_keys

    keys = valid_keys() + ["mu.0", "size.3", "bogus", "", "MU"]
    args = []
    for _ in range(rnd.randrange(0, 5)):
        k = rnd.choice(keys)
        if k == "scenario":
            continue
        v = {"variant": rnd.choice(["const", "both", "x"]), "formulation": rnd.choice(["full", "y"]),
             "N": _num_token(rnd), "node_only": rnd.choice(["true", "no", "maybe"]),
             "solver": rnd.choice(["casadi", "jax", "z"])}.get(k, _num_token(rnd))
        args.append(f"{k}={v}" if rnd.random() > 0.05 else k)
    # the scenario list always holds one that cannot load, so no solve starts
    bad = rnd.choice([str(f.not_toml), str(f.bad_key), str(f.missing), str(f.a_dir) + "/x.toml", "3D9"])
    scen = rnd.sample(["3D1", str(f.low_mu), bad], k=rnd.randrange(1, 3))
    if bad not in scen:
        scen.append(bad)
    args.append("scenario=" + ",".join(scen))
    if rnd.random() < 0.2:
        args.append("--overwrite")
    rnd.shuffle(args)
    # "--out" and its folder stay together, last (a shuffled "--out" would take the
    # scenario list as its folder, leave the default scenarios, and plan)
    if rnd.random() < 0.5:
        out = rnd.choice([str(f.results_dir), str(f.folder / "new_out"), str(f.plans["list"])])
        args += rnd.choice([["--out", out], [f"--out={out}"], ["--out"]])
    return args


def rollout_args(rnd: random.Random, f: Files) -> list[str]:
    """An argument list of jaxgrasp.sim that fails before any simulation."""
    scen = rnd.choice(["3D1", "6D2", str(f.missing), str(f.not_toml), "nope"])
    plan = rnd.choice(list(f.plans) + ["missing", "dir"])
    plan_path = {"missing": str(f.missing_plan), "dir": str(f.a_dir)}.get(plan) or str(f.plans.get(plan))
    args = [scen]
    if rnd.random() > 0.05:
        args += ["--plan", plan_path]
    for _ in range(rnd.randrange(0, 4)):
        opt = rnd.choice(["--mu-true", "--mass", "--com-offset", "--backend", "--json", "--bogus"])
        if opt == "--com-offset":
            args += [opt] + [_num_token(rnd) for _ in range(rnd.choice([1, 2]))]
        elif opt == "--backend":
            args += [opt, rnd.choice(["c", "mjx", "gpu"])]
        elif opt == "--json":
            args += [opt, str(f.folder / "ro.json")]
        elif opt == "--bogus":
            args.append(opt)
        else:
            args += [opt, _num_token(rnd)]
    if plan not in _REFUSED_BY_RECORD and rnd.random() < 0.3:
        args.append("--force")
    return args


def run_main(module: str, argv: list[str]) -> tuple[int, str]:
    """(exit code, stderr) of ``jaxgrasp.<module>.main(argv)`` run in-process."""
    import importlib

    main = importlib.import_module(f"jaxgrasp.{module}").main
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(list(argv))
        except SystemExit as exc:           # argparse's usage errors
            rc = exc.code if isinstance(exc.code, int) else 1
    return int(rc or 0), err.getvalue()


def check_cli(module: str, argv: list[str]) -> str:
    """'rejected' for a nonzero exit with one line ``error: ...`` on stderr (argparse's usage
    errors too); raises AssertionError otherwise."""
    rc, err = run_main(module, argv)
    assert "Traceback" not in err, f"traceback for {argv}:\n{err}"
    assert rc != 0, f"exit 0 for {argv} (this case must fail before solving)"
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines, f"no error message for {argv}"
    assert len(lines) == 1 and lines[0].startswith("error: "), f"not one error line for {argv}: {lines}"
    return "rejected"


# ---------------------------------------------------------------------------------------
# The tests (hypothesis drives the generators; seeded, bounded)
# ---------------------------------------------------------------------------------------

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_SETTINGS = dict(deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return Files(tmp_path_factory.mktemp("fuzz"))


@pytest.mark.slow
@settings(max_examples=40, **_SETTINGS)
@given(rnd=st.randoms(use_true_random=False))
def test_scenario_loader_fuzz(rnd, tmp_path_factory):
    kind, text = mutate_scenario(rnd)
    path = tmp_path_factory.mktemp("scn") / "case.toml"
    path.write_text(text, errors="surrogatepass")
    check_load(path)


@settings(max_examples=25, **_SETTINGS)
@given(rnd=st.randoms(use_true_random=False))
def test_solve_cli_fuzz(rnd, files):
    check_cli("solve", solve_args(rnd, files))


@settings(max_examples=25, **_SETTINGS)
@given(rnd=st.randoms(use_true_random=False))
def test_sweep_cli_fuzz(rnd, files):
    check_cli("sweep", sweep_args(rnd, files))


@settings(max_examples=25, **_SETTINGS)
@given(rnd=st.randoms(use_true_random=False))
def test_rollout_cli_fuzz(rnd, files):
    check_cli("rollout", rollout_args(rnd, files))


def test_each_scenario_case_kind_is_reached():
    """The generator makes every kind of case (so the fuzz cannot silently narrow)."""
    rnd = random.Random(0)
    kinds = {mutate_scenario(rnd)[0] for _ in range(400)}
    assert kinds == {"valid", "missing", "unknown", "wrong_type", "bad_number", "bad_entry",
                     "reversed", "equal_points", "out_of_reach", "singular", "rows", "no_seeds", "text"}


PLANNING_CASES = [
    # (argv, allowed exit codes): real plans and sweeps in a subprocess, under a time limit
    (["-m", "jaxgrasp.solve", "3D1", "--solver", "casadi", "--N", "20", "--node-only"], {0, 1}),
    (["-m", "jaxgrasp.sweep", "scenario=3D1", "mu=0.05,0.1", "N=20", "solver=casadi"], {0}),
]


@pytest.mark.slow
@pytest.mark.parametrize("argv,codes", PLANNING_CASES, ids=["solve-3D1", "sweep-certified"])
def test_planning_cases_in_a_subprocess(argv, codes, tmp_path):
    if argv[1] == "jaxgrasp.sweep":
        argv = argv + ["--out", str(tmp_path / "sw")]
    else:
        argv = argv + ["--json", str(tmp_path / "plan.json")]
    res = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert "Traceback" not in res.stderr, res.stderr
    assert res.returncode in codes, res.stderr
    if argv[1] == "jaxgrasp.solve":
        rec = json.loads((tmp_path / "plan.json").read_text())
        assert (res.returncode == 0) == (rec["status"] == "converged")
        nums = [rec["t_e"], rec["objective"], *rec["f_p"], *rec["s"]]
        assert all(math.isfinite(v) for v in nums)        # no NaN written into a plan
    else:
        rows = json.loads((tmp_path / "sw" / "results.json").read_text())["rows"]
        assert [r["status"] for r in rows] == ["infeasible", "infeasible"]
