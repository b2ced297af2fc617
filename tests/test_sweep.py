"""Sweep command line: parser (fast) and a small CasADi sweep that crosses into infeasibility."""

import json

import numpy as np
import pytest

from jaxgrasp.model.scenario import GRAVITY
from jaxgrasp.ocp.certify import TOLERANCE
from jaxgrasp.cli.sweep import main
from jaxgrasp.studies.sweep.run import SweepError, load_bases, parse_args, parse_values, sweep, valid_keys


def test_range_list_and_single_values():
    assert parse_values("mu", "0.4:0.6") == tuple(np.linspace(0.4, 0.6, 21))
    assert parse_values("mu", "0.4:0.6:3") == (0.4, 0.5, 0.6)
    assert parse_values("mass", "1,2.5,3") == (1.0, 2.5, 3.0)
    assert parse_values("k1", "10") == (10.0,)


def test_cartesian_product_and_options():
    cfg = parse_args(["mu=0.4:0.6:3", "mass=1,2", "scenario=3D1,6D2", "variant=both", "N=40",
                      "node_only=true", "solver=jax", "com_offset.0=0.01", "--out", "x"])
    assert len(cfg.points) == 6
    assert cfg.points[0] == {"mu": 0.4, "mass": 1.0, "com_offset.0": 0.01}
    assert cfg.scenarios == ("3D1", "6D2") and cfg.variants == ("const", "vary")
    assert cfg.N == 40 and cfg.node_only and cfg.solver == "jax" and str(cfg.out) == "x"
    assert cfg.certify and not parse_args(["mu=0.4", "certify=no"]).certify
    with pytest.raises(SweepError, match="certify=maybe"):
        parse_args(["mu=0.4", "certify=maybe"])


@pytest.mark.parametrize("args,match", [
    (["colour=3"], "unknown key"),
    (["mu=0.4:"], "range"),
    (["mu=0.6:0.4"], "empty range"),
    (["mu=a,b"], "not a number"),
    (["mu=-0.2"], "must be > 0"),
    (["safety=1.5"], r"\(0, 1\]"),
    (["variant=sometimes", "mu=0.5"], "const, vary or both"),
    (["mu"], "KEY=VALUE"),
    (["mu=0.4:0.6:0"], ">= 1"),
    (["N=abc", "mu=0.5"], "integer"),
    (["com_offset.7=0.1"], "unknown key"),
    (["path.position.1.5=0.1"], "J in 0, 1, 2"),
    (["paths=random:x", "mu=0.5"], "random:K"),
    (["paths=random:4", "scenario=3D1", "mu=0.5"], "choose one"),
    (["paths=/no/such/folder", "mu=0.5"], "not a folder"),
    (["seed=-1", "mu=0.5"], "non-negative integer"),
    (["solver_options=model_passes=0", "mu=0.5"], "model_passes = 0"),
    (["solver_options=passes=1", "mu=0.5"], "'passes=1'"),
    (["solver_options=model_passes=1", "solver=casadi", "mu=0.5"], "does not apply with solver=casadi"),
])
def test_invalid_arguments_are_one_line_errors(args, match):
    with pytest.raises(SweepError, match=match) as err:
        parse_args(args)
    assert "\n" not in str(err.value)


def test_unknown_key_lists_valid_keys(capsys):
    assert main(["friction=0.5"]) == 2
    msg = capsys.readouterr().err
    assert "unknown key" in msg and "mu" in msg and "com_offset.0" in msg
    assert "mu" in valid_keys() and "qdot_max.5" in valid_keys()


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    """A two-point CasADi sweep of 3D1 at N = 10 across infeasibility (mu = 0.15, 0.3): its folder and result."""
    out = tmp_path_factory.mktemp("small_sweep")
    cfg = parse_args(["scenario=3D1", "mu=0.15,0.3", "N=10", "solver=casadi", "--out", str(out)])
    return out, sweep(cfg, progress=False)


@pytest.mark.slow
def test_sweep_crossing_infeasibility_finds_minimal_mu(small_sweep):
    tmp_path, res = small_sweep
    rows = {r["mu"]: r for r in res["rows"]}
    assert rows[0.15]["status"] == "infeasible"
    assert rows[0.3]["status"] == "converged" and rows[0.3]["t_e"] > 0
    # the certified margin columns: IPOPT's N = 10 plan, certified by the same code as the JAX plans
    cert = [k for k in rows[0.3] if k.startswith("cert_margin_")]
    assert sorted(cert) == sorted(f"cert_margin_{f}" for f in
                                  ("normal_force", "friction_cone", "torsion", "fp_bounds", "joint_speed"))
    assert rows[0.3]["certified"] == all(rows[0.3][k] >= -TOLERANCE[k[len("cert_margin_"):]] for k in cert)
    # the bound is above what the fine grid sampled
    for f in ("friction_cone", "joint_speed"):
        assert rows[0.3][f"viol_{f}"] <= max(0.0, -rows[0.3][f"cert_margin_{f}"]) + 1e-9, f
    m = res["min_mu"]["3D1/const"]
    # the path is upright: holding the box at rest needs f_p = m g / (2 safety mu) <= fp_max
    mu_static = 2.022 * GRAVITY / (2 * 0.9 * 50.0)
    assert 0.15 < mu_static <= m <= mu_static + 5e-3
    # the convex bound's minimum (no plan below it) lies below the plans' and close to it
    mb = res["min_mu_bound"]["3D1"]
    assert mb is not None and mb <= m + 1e-4 and m - mb < 5e-3
    for f in ("results.csv", "results.json", "summary.md", "sweep_mu.png"):
        assert (tmp_path / f).exists()
    data = json.loads((tmp_path / "results.json").read_text())
    summary = (tmp_path / "summary.md").read_text()
    assert len(data["rows"]) == 2 and "minimal feasible mu" in summary and "convex bound" in summary
    assert data["min_mu_bound"]["3D1"] == pytest.approx(mb)
    from jaxgrasp.reference import ipopt_options

    assert data["solver"] == {"back_end": "casadi", "execution": "single",
                              "ipopt_options": json.loads(json.dumps(ipopt_options()))}


@pytest.mark.slow
def test_sweep_bound_gap_of_every_plan(tmp_path):
    """bound=yes: every converged point carries the convex bound at its own scenario (the
    bound module called directly gives the same numbers), the plan lies above it, and the
    summary and the plot show it."""
    from jaxgrasp import bound
    from jaxgrasp.studies.sweep.run import apply_point

    cfg = parse_args(["scenario=3D1", "mu=0.3,0.5", "N=10", "solver=casadi", "bound=yes", "--out", str(tmp_path)])
    assert cfg.bound
    res = sweep(cfg, progress=False)
    base = res["rows"][0]
    for r in res["rows"]:
        assert r["status"] == "converged"
        ref = bound.bound(apply_point(load_bases(cfg)["3D1"], {"mu": r["mu"]}), "const")
        assert r["t_e_bound"] == pytest.approx(ref.t_e, rel=1e-9)
        assert r["objective_bound"] == pytest.approx(ref.objective, rel=1e-9)
        assert r["t_e"] >= r["t_e_bound"] and r["gap_t_e"] == pytest.approx((r["t_e"] - ref.t_e) / ref.t_e)
        assert r["gap_objective"] >= 0.0
    assert res["rows"][1]["t_e_bound"] < base["t_e_bound"]       # more friction, a faster bound
    summary = (tmp_path / "summary.md").read_text()
    assert "t_e bound [s]" in summary and "J gap" in summary
    with pytest.raises(SweepError, match="bound=maybe"):
        parse_args(["mu=0.4", "bound=maybe"])


def test_paths_and_control_point_keys(tmp_path):
    cfg = parse_args(["paths=random:3", "seed=7", "path.position.2.1=0.1,0.2", "variant=vary"])
    assert cfg.paths == "random:3" and cfg.seed == 7
    assert cfg.points == [{"path.position.2.1": 0.1}, {"path.position.2.1": 0.2}]
    from jaxgrasp.model.scenario import bundled_path, load_scenario
    from jaxgrasp.studies.sweep.run import apply_point

    base = load_scenario(bundled_path("3D1"))
    moved = apply_point(base, {"path.position.3.2": float(base.position[3, 2]) + 0.01})
    assert float(moved.position[3, 2]) == pytest.approx(float(base.position[3, 2]) + 0.01)
    assert np.array_equal(np.delete(np.asarray(moved.position).ravel(), 3 * 3 + 2),
                          np.delete(np.asarray(base.position).ravel(), 3 * 3 + 2))
    from jaxgrasp.model.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="out of range"):
        apply_point(base, {"path.position.40.0": 0.1})


@pytest.mark.slow
def test_sweep_over_a_folder_of_paths_of_two_shapes(tmp_path):
    """paths=FOLDER: every scenario file in it (3D1: 10 control points, 6D2: 8), one row each."""
    import shutil

    from jaxgrasp.model.scenario import bundled_path

    folder = tmp_path / "paths"
    folder.mkdir()
    for name in ("3D1", "6D2"):
        shutil.copy(bundled_path(name), folder / f"{name}.toml")
    cfg = parse_args([f"paths={folder}", "mu=0.5", "N=10", "solver=casadi", "--out", str(tmp_path / "o")])
    res = sweep(cfg, progress=False)
    assert [(r["scenario"], r["status"]) for r in res["rows"]] == [("3D1", "converged"), ("6D2", "converged")]


class _FakeBackend:
    """Feasible exactly for mu >= MU_MIN; records the batches it was asked to solve."""

    MU_MIN = 0.2345

    def __init__(self, width):
        self.width, self.calls = width, []

    def solve_many(self, scns, variant, on_result=None):
        mus = [float(s.mu) for s in scns]
        self.calls.append(mus)
        return [("converged" if m >= self.MU_MIN else "infeasible",) for m in mus]


@pytest.mark.parametrize("width", [1, 4, 16])
def test_minimal_mu_search_brackets_the_threshold(width):
    from jaxgrasp.model.scenario import bundled_path, load_scenario
    from jaxgrasp.studies.sweep.run import min_feasible_mu

    scn = load_scenario(bundled_path("3D1"))
    be = _FakeBackend(width)
    m = min_feasible_mu(be, scn, "const", 0.1, 0.6, tol=1e-3)
    assert _FakeBackend.MU_MIN <= m <= _FakeBackend.MU_MIN + 1e-3
    assert all(len(c) <= width for c in be.calls)
    # k-section needs fewer rounds than bisection when the backend solves k at once
    rounds = len(be.calls) - 2
    assert rounds <= int(np.ceil(np.log(0.5 / 1e-3) / np.log(width + 1))) + 1
    assert min_feasible_mu(be, scn, "const", 0.3, 0.6) == 0.3          # lo already feasible
    assert min_feasible_mu(be, scn, "const", 0.1, 0.2) is None         # hi infeasible


class _Device:
    def __init__(self, platform):
        self.platform = platform


def test_solver_settings_per_device_kind():
    """On a GPU the batch back end runs the unrolled cyclic reduction through a queue of half
    its problems and one factorisation try per Newton step; on CPUs lockstep with one active-set
    pass (the defaults for a call of one problem); solver_options= goes on top of either."""
    from jaxgrasp.nlp import SolverConfig
    from jaxgrasp.studies.sweep.backends import CPU_CHUNK, GPU_CHUNK, solver_settings

    plain = parse_args(["mu=0.5"])
    assert solver_settings(plain, [_Device("cpu")], 256) == (SolverConfig(model_passes=1), None)
    assert solver_settings(plain, [_Device("cpu")], 1) == (SolverConfig(), None)  # one problem: the defaults
    cfg, slots = solver_settings(plain, [_Device("gpu")], 4096)
    assert cfg == SolverConfig(linear_solver="cyclic-unrolled", factor_attempts=1, factor_growth=100.0) and slots == 2048
    assert solver_settings(plain, [_Device("gpu")], 1) == (SolverConfig(linear_solver="cyclic-unrolled"), None)
    tuned = parse_args(["mu=0.5", "solver_options=model_passes=1,linear_solver=cyclic"])
    assert tuned.solver_options == "model_passes=1,linear_solver=cyclic"
    cfg, slots = solver_settings(tuned, [_Device("gpu")] * 2, 512)
    assert (cfg.model_passes, cfg.linear_solver, slots) == (1, "cyclic", 256)
    assert solver_settings(tuned, [_Device("cpu")])[0] == SolverConfig(model_passes=1, linear_solver="cyclic")
    assert GPU_CHUNK > CPU_CHUNK
    # the batch back end's call width and queue follow the devices (no device is touched here)
    from jaxgrasp.studies.sweep.backends import _JaxBackend

    gpu = _JaxBackend(plain, devices=[_Device("gpu")], n_points=10_000)
    assert (gpu.width, gpu.slots, gpu.solver_cfg.linear_solver) == (GPU_CHUNK, GPU_CHUNK // 2, "cyclic-unrolled")
    cpu = _JaxBackend(plain, devices=[_Device("cpu")] * 2, n_points=10_000)
    assert (cpu.width, cpu.slots, cpu.solver_cfg) == (CPU_CHUNK, None, SolverConfig(model_passes=1))
    # results.json records what solved the points: the settings in force, not only solver_options=
    rec = gpu.describe()
    assert (rec["back_end"], rec["execution"], rec["batch"], rec["slots"]) == ("jax", "batch", GPU_CHUNK, GPU_CHUNK // 2)
    assert {k: rec["solver_config"][k] for k in ("linear_solver", "factor_attempts", "factor_growth", "floor_drop")} \
        == {"linear_solver": "cyclic-unrolled", "factor_attempts": 1, "factor_growth": 100.0, "floor_drop": True}
    from jaxgrasp.studies.sweep.backends import _JaxSingleBackend

    one = _JaxSingleBackend(tuned).describe()
    assert one["execution"] == "single" and one["solver_config"]["linear_solver"] == "cyclic"
    assert one["solver_config"]["model_passes"] == 1 and one["solver_config"]["tol_dual"] == SolverConfig().tol_dual


def test_results_json_records_the_timings(small_sweep):
    """results.json's ``timings``: every phase's seconds (import, programs, certificates and
    bounds, solve, fine-grid check, reports), none negative, the parts within the process's."""
    from jaxgrasp.studies.sweep.timings import TIMING_KEYS

    out, res = small_sweep
    tm = json.loads((out / "results.json").read_text())["timings"]
    assert set(tm) == set(TIMING_KEYS)
    for k in TIMING_KEYS:
        assert tm[k] is None and k in ("import_s", "process_s") or tm[k] >= 0.0, (k, tm[k])
    assert tm["solve_s"] > 0.0 and tm["reports_s"] > 0.0 and tm["certificates_bounds_s"] > 0.0
    assert tm["solve_s"] + tm["reports_s"] <= tm["sweep_s"]
    if tm["process_s"] is not None:
        assert tm["sweep_s"] <= tm["process_s"]


def _many_rows(rows: list[dict], mus) -> list[dict]:
    """The rows of a real sweep replicated over ``mus``: the infeasible row's below 0.22, the
    converged row's (t_e stretched a little with mu, so the quantiles differ) above."""
    bad, good = (next(r for r in rows if r["status"] == s) for s in ("infeasible", "converged"))
    out = []
    for i, mu in enumerate(mus):
        r = dict(bad if mu < 0.22 else good, mu=mu)
        if r["status"] == "converged":
            r["t_e"] = good["t_e"] * (1.0 + 0.01 * i)
        out.append(r)
    return out


def test_summary_of_many_points_holds_quantiles_and_failures(small_sweep, tmp_path):
    """Over 50 points summary.md holds quantiles per path and variant, the minimal mu and every
    failed point by name instead of one row per point; results.csv keeps every row."""
    import csv

    from jaxgrasp.studies.sweep.report import SUMMARY_ROWS_MAX, write_results

    _, res = small_sweep
    cfg = parse_args(["scenario=3D1", "mu=0.15:0.3:60", "N=10", "solver=casadi", "--out", str(tmp_path)])
    mus = [p["mu"] for p in cfg.points]
    rows = _many_rows(res["rows"], mus)
    assert len(rows) == 60 > SUMMARY_ROWS_MAX
    write_results(tmp_path, cfg, rows, res["min_mu"], res["min_mu_bound"], {"back_end": "casadi"},
                  timings=lambda reports_s: {"reports_s": reports_s})
    md = (tmp_path / "summary.md").read_text()
    n_bad = sum(m < 0.22 for m in mus)
    assert "| quantile | t_e [s] |" in md and "| median |" in md and "| 95 % |" in md
    assert f"{60 - n_bad} of 60 points converged" in md
    assert f"## Points that did not converge ({n_bad})" in md
    listed = [ln for ln in md.splitlines() if ln.startswith("| 3D1 | const |")]
    assert len(listed) == n_bad and all("infeasible" in ln for ln in listed)
    ok_te = [r["t_e"] for r in rows if r["status"] == "converged"]
    med = next(ln for ln in md.splitlines() if ln.startswith("| median |"))
    assert med.split("|")[2].strip() == f"{np.quantile(ok_te, 0.5):.4g}"
    assert "minimal feasible mu of the plans" in md and "convex bound" in md
    assert "[sweep_mu.png](sweep_mu.png)" in md and (tmp_path / "sweep_mu.png").stat().st_size > 10_000
    assert not any(ln.startswith("| 0.") for ln in md.splitlines())      # no row per point
    with open(tmp_path / "results.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 60
    assert json.loads((tmp_path / "results.json").read_text())["timings"]["reports_s"] > 0.0


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class _Terminal:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


@pytest.mark.parametrize("tty", [True, False])
def test_progress_bar_redraws_a_few_times_per_second(tty):
    """4,000 points reported over 2 s (a batch's results arrive at once): a few redraws per
    second on a terminal, one line per 10 s in a log, and always the last count."""
    from jaxgrasp.studies.sweep.run import _Progress

    clock, stream = _Clock(), _Terminal(tty)
    bar = _Progress(4000, stream=stream, clock=clock)
    for i in range(4000):
        clock.t += 0.0005
        bar.step(i % 10 != 0)
    assert bar.drawn <= (2.0 / 0.25 + 1 if tty else 1)
    assert "4000/4000 points, 400 infeasible/failed" in stream.text
    assert stream.text.count("\n") == (1 if tty else bar.drawn)


@pytest.mark.slow
def test_sweep_without_certificates_has_no_margin_columns(tmp_path):
    res = sweep(parse_args(["scenario=3D1", "mu=0.3", "N=10", "solver=casadi", "certify=no", "--out", str(tmp_path)]),
                progress=False)
    row = res["rows"][0]
    assert row["status"] == "converged" and "viol_friction_cone" in row
    assert "certified" not in row and not [k for k in row if k.startswith("cert_margin_")]
