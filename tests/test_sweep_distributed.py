"""A sweep as several processes of JAX's distributed runtime (``--coordinator``,
``--num-processes``, ``--process-id``), here local CPU processes on 127.0.0.1: the same
results.csv as one process (statuses equal, t_e and objectives to solver tolerance), every
process named in results.json, and a run whose processes were SIGKILLed resumed to the whole
result (a lost process's share solved again).

Slow (a minute or two a run): JAX writes its persistent compilation cache from process 0 only,
and a CPU program's key holds its device, so every process but the first compiles its
programs anew in each run (on GPUs the key leaves the device out: the others load process 0's).
"""

import json
import os

import pytest
from sweep_runs import finish, read_csv, run_sweep, same_results, start_processes

pytestmark = pytest.mark.slow

SWEEP = ["scenario=3D1", "mu=0.15,0.3,0.45,0.6", "mass=2.022", "N=10", "node_only=true", "solver=jax", "chunk=1"]
"""mu = 0.15 is infeasible by the static certificate; the others converge."""


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    out = tmp_path_factory.mktemp("single")
    p = run_sweep([*SWEEP, "--out", str(out)])
    assert p.returncode == 0, p.stderr[-3000:]
    rows = read_csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["infeasible", "converged", "converged", "converged"]
    return rows


@pytest.mark.parametrize("n", [2, pytest.param(4, marks=pytest.mark.skipif(
    (os.cpu_count() or 1) < 4, reason="4 processes compiling at once on fewer than 4 cores"))])
def test_processes_give_the_single_process_result(tmp_path, single, n):
    out = tmp_path / "multi"
    runs = finish(start_processes(n, [*SWEEP, "--out", str(out)]))
    for i, p in enumerate(runs):
        assert p.returncode == 0, (i, p.stderr[-3000:])
    assert "results in" in runs[0].stdout and f"process 1 of {n}" in runs[1].stdout
    same_results(read_csv(out / "results.csv"), single)
    rec = json.loads((out / "results.json").read_text())
    procs = rec["processes"]
    assert sorted(r["process_id"] for r in procs) == list(range(n))
    assert all(r["num_processes"] == n and r["status"] == "done" and r["chunks"] for r in procs)
    chunks = sorted(c for r in procs for c in r["chunks"])
    assert chunks == [f"{i:08d}.json" for i in range(4)]          # every case once, by one process


def test_killed_processes_resume_to_the_whole_result(tmp_path, single):
    """Process 1 dies after its first chunk, process 0 with its second written but not renamed;
    the resumed run (2 processes again) solves only what is missing, the lost process's share
    among it."""
    out = tmp_path / "killed"
    runs = finish(start_processes(2, [*SWEEP, "--out", str(out)],
                                  kill={0: ("written", "chunk:1"), 1: ("renamed", "chunk:0")}))
    # process 1 dies at its point, or is ended by the runtime (SIGABRT) when process 0, which
    # holds the coordinator, dies first
    assert runs[0].returncode == -9 and runs[1].returncode in (-9, -6), [p.stderr[-2000:] for p in runs]
    whole = sorted(p.name for p in (out / "chunks").glob("0*.json"))
    assert whole in (["00000000.json"], ["00000000.json", "00000001.json"]) and not (out / "results.csv").exists()
    runs = finish(start_processes(2, [*SWEEP, "--resume", "--out", str(out)]))
    assert [p.returncode for p in runs] == [0, 0], [p.stderr[-2000:] for p in runs]
    assert f"{len(whole)} of 4 cases done already" in runs[0].stderr
    same_results(read_csv(out / "results.csv"), single)
    procs = json.loads((out / "results.json").read_text())["processes"]
    assert sorted((r["process_id"], r["status"]) for r in procs) == [(0, "done"), (0, "running"), (1, "done"),
                                                                     (1, "running")]
    assert sum(len(r["chunks"]) for r in procs if r["status"] == "done") == 4 - len(whole)
