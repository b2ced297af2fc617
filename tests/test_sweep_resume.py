"""Crash-safe sweeps: the chunks of a results folder (written whole or not at all, a damaged one
found and solved again), ``--resume`` after a SIGKILL at several moments (between chunks, in
the middle of a chunk's write, before its rename, while the results are written), and the
shares of several processes.

The kills are deterministic: the sweep runs in a subprocess whose :data:`store.HOOK` sends
SIGKILL to its own process at a named write (no race on wall time).
"""

import json
import math

import pytest
from sweep_runs import read_csv, run_sweep, same_results

from jaxgrasp.model.scenario import bundled_path, load_scenario
from jaxgrasp.runtime import cluster
from jaxgrasp.studies.sweep import store
from jaxgrasp.studies.sweep.grammar import SweepError, parse_args

# ---------------------------------------------------------------------------------------
# the chunks themselves (no solve)
# ---------------------------------------------------------------------------------------


@pytest.fixture
def folder(tmp_path):
    cfg = parse_args(["scenario=3D1", "mu=0.3,0.4,0.5", "N=10", "--out", str(tmp_path / "s")])
    bases = {"3D1": load_scenario(bundled_path("3D1"))}
    cfg.out.mkdir()
    return cfg, bases, store.prepare(cfg.out, cfg, bases)


def _rows(mus):
    return [{"scenario": "3D1", "variant": "const", "mu": m, "status": "converged", "t_e": 1.0 + m,
             "objective": float("nan") if m == 0.4 else 2.0 * m, "message": "ok"} for m in mus]


def _same_rows(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        assert all(x[k] == y[k] or (isinstance(x[k], float) and math.isnan(x[k]) and math.isnan(y[k])) for k in x)


def test_chunks_read_back_whole_and_every_damage_is_found(folder):
    cfg, bases, manifest = folder
    out = cfg.out
    a = store.write_chunk(out, manifest, [0, 1], _rows([0.3, 0.4]), {"process_id": 0})
    b = store.write_chunk(out, manifest, [2], _rows([0.5]), {"process_id": 0})
    assert [p.name for p in (a, b)] == ["00000000.json", "00000002.json"]
    rows, n = store.read_rows(out)
    assert n == 3 and store.missing(out, manifest) == []
    _same_rows(rows, _rows([0.3, 0.4, 0.5]))          # NaN and floats back as written
    assert not list((out / store.CHUNKS).glob("*.tmp"))
    good = b.read_bytes()
    damages = {
        "unreadable": good[: len(good) // 2],                                   # cut short
        "checksum mismatch": good.replace(b'"t_e":1.5', b'"t_e":1.6'),           # altered, still JSON
        "written by another sweep": _rechecksummed(good, manifest=b"0" * 64),
        "named after another case": _rechecksummed(good, indices=[1]),
    }
    for why, data in damages.items():
        b.write_bytes(data)
        good_chunks, bad = store.scan(out, manifest)
        assert list(good_chunks) == [a] and why in bad[b], (why, bad)
        assert store.missing(out, manifest) == [2]
    b.write_bytes(good)
    store.write_chunk(out, manifest, [1], _rows([0.4]), {"process_id": 1})   # repeats case 1 of chunk 0
    assert "repeats cases" in store.scan(out, manifest)[1][out / store.CHUNKS / "00000001.json"]
    assert len(store.read_rows(out)[0]) == 3                                  # no row twice
    # a resume removes what is not a whole chunk of the sweep, and the writes cut short
    (out / store.CHUNKS / ".00000002.json.123.tmp").write_bytes(b"{")
    b.write_bytes(damages["unreadable"])
    store.prepare(out, parse_args(["scenario=3D1", "mu=0.3,0.4,0.5", "N=10", "--resume", "--out", str(out)]), bases)
    assert sorted(p.name for p in (out / store.CHUNKS).iterdir()) == ["00000000.json"]
    assert store.missing(out, manifest) == [2]


def _rechecksummed(data: bytes, manifest: bytes | None = None, indices: list[int] | None = None) -> bytes:
    c = json.loads(data)
    if manifest is not None:
        c["manifest"] = manifest.decode()
    if indices is not None:
        c["indices"] = indices
    body = {k: v for k, v in c.items() if k != "sha256"}
    import hashlib

    c["sha256"] = hashlib.sha256(store._canonical(body)).hexdigest()
    return store._canonical(c)


def test_a_folder_of_another_or_unfinished_sweep_is_refused(folder):
    cfg, bases, manifest = folder
    out = str(cfg.out)
    store.write_chunk(cfg.out, manifest, [0], _rows([0.3]), {"process_id": 0})
    with pytest.raises(SweepError, match=r"N: 10 there, 20 here") as err:
        store.prepare(cfg.out, parse_args(["scenario=3D1", "mu=0.3,0.4,0.5", "N=20", "--resume", "--out", out]), bases)
    assert "\n" not in str(err.value)
    with pytest.raises(SweepError, match=r"values: .* there"):
        store.prepare(cfg.out, parse_args(["scenario=3D1", "mu=0.3,0.4", "N=10", "--resume", "--out", out]), bases)
    with pytest.raises(SweepError, match=r"unfinished sweep \(1 of 3 cases done\); pass --resume"):
        store.prepare(cfg.out, cfg, bases)
    moved = {"3D1": bases["3D1"].replace(mass=bases["3D1"].mass + 0.1)}    # a scenario file edited since
    with pytest.raises(SweepError, match="bases"):
        store.prepare(cfg.out, parse_args(["scenario=3D1", "mu=0.3,0.4,0.5", "N=10", "--resume", "--out", out]), moved)
    # the chunk size is no part of the definition; --overwrite starts anew
    again = parse_args(["scenario=3D1", "mu=0.3,0.4,0.5", "N=10", "chunk=7", "--resume", "--out", out])
    assert store.prepare(cfg.out, again, bases)["hash"] == manifest["hash"]
    (cfg.out / "results.csv").write_text("scenario\n")
    store.prepare(cfg.out, parse_args(["scenario=3D1", "mu=0.3,0.4,0.5", "N=10", "--overwrite", "--out", out]), bases)
    assert store.missing(cfg.out, manifest) == [0, 1, 2] and not (cfg.out / "results.csv").exists()
    for args, match in ((["mu=0.5", "--resume"], "--out DIR"), (["mu=0.5", "--resume", "--overwrite", "--out", out],
                                                               "choose one"), (["mu=0.5", "chunk=0"], "positive")):
        with pytest.raises(SweepError, match=match):
            parse_args(args)


@pytest.mark.parametrize("procs", [1, 2, 3, 4])
def test_the_processes_shares_partition_the_cases(procs):
    """Every case to solve is in exactly one chunk of one process; a chunk holds one variant;
    each process has work while there are enough cases; chunks are at most the chunk size."""
    from jaxgrasp.studies.sweep.run import _my_chunks

    cases = [(v, s, p) for v in ("const", "vary") for s in ("A", "B") for p in range(5)]
    todo = [i for i in range(len(cases)) if i not in (3, 4, 11)]         # some done already
    for size in (1, 3, 64):
        shares = [_my_chunks(todo, cases, size, cluster.Cluster(i, procs, "h:1")) for i in range(procs)]
        flat = [i for sh in shares for c in sh for i in c]
        assert sorted(flat) == todo
        assert all(len({cases[i][0] for i in c}) == 1 and len(c) <= size for sh in shares for c in sh)
        assert all(sh for sh in shares)


def test_results_order_is_scenario_then_variant_then_point():
    cfg = parse_args(["scenario=3D1,6D2", "variant=both", "mu=0.3,0.4,0.5"])
    bases = {"3D1": None, "6D2": None}
    cases = store.case_order(cfg, bases)
    assert cases[:4] == [("const", "3D1", 0), ("const", "3D1", 1), ("const", "3D1", 2), ("const", "6D2", 0)]
    order = [cases[i] for i in store.row_order(cfg, bases)]
    assert order[:4] == [("const", "3D1", 0), ("const", "3D1", 1), ("const", "3D1", 2), ("vary", "3D1", 0)]
    assert sorted(order) == sorted(cases)
    assert store.from_ranges(store.as_ranges([0, 1, 2, 5, 7, 8])) == [0, 1, 2, 5, 7, 8]


@pytest.mark.parametrize("argv,match", [
    (["--num-processes", "2"], "go together"),
    (["--coordinator", "nohost", "--num-processes", "2", "--process-id", "0"], "HOST:PORT"),
    (["--coordinator", "h:1", "--num-processes", "2", "--process-id", "2"], r"0 \.\. 1"),
    (["--coordinator", "h:1", "--num-processes", "0", "--process-id", "0"], ">= 1"),
    (["--num-processes", "two"], "invalid int"),
])
def test_distributed_flags_are_checked_before_the_runtime_starts(argv, match):
    with pytest.raises(cluster.ClusterError, match=match):
        cluster.initialize(cluster.parse_known(["mu=0.5", *argv]))
    assert cluster.initialize(cluster.parse_known(["mu=0.5", "--out", "x"])) is cluster.SINGLE


# ---------------------------------------------------------------------------------------
# killed and resumed (CasADi + IPOPT: no compile; the chunks do not depend on the back end)
# ---------------------------------------------------------------------------------------

SWEEP = ["scenario=3D1", "mu=0.15,0.25,0.35,0.45,0.55", "mass=2.022", "N=10", "node_only=true", "solver=casadi",
         "chunk=1"]


@pytest.mark.slow
def test_a_sweep_killed_at_several_moments_resumes_to_the_whole_result(tmp_path):
    pytest.importorskip("casadi")
    ref = run_sweep([*SWEEP, "--out", str(tmp_path / "ref")])
    assert ref.returncode == 0, ref.stderr[-2000:]
    out = tmp_path / "killed"
    chunks = out / store.CHUNKS

    def names(temporary=False):
        """The whole chunks' names (or the temporary files')."""
        return sorted(p.name for p in chunks.iterdir() if p.name.startswith(".") == temporary)

    # 1. killed after its second chunk was renamed: two whole chunks, no results yet
    p = run_sweep([*SWEEP, "--out", str(out)], kill=("renamed", "chunk:1"))
    assert p.returncode == -9, p.stderr[-2000:]
    assert names() == ["00000000.json", "00000001.json"] and not (out / "results.csv").exists()
    assert len(store.read_rows(out)[0]) == 2                   # readable while unfinished
    refused = run_sweep([*SWEEP, "--out", str(out)])          # neither --resume nor --overwrite
    assert refused.returncode == 2 and "unfinished sweep (2 of 5 cases done)" in refused.stderr
    # 2. resumed, killed in the middle of writing its first chunk: a temporary file, cut short
    p = run_sweep([*SWEEP, "--resume", "--out", str(out)], kill=("mid", "chunk:0"))
    assert p.returncode == -9 and "2 of 5 cases done already" in p.stderr
    assert names() == ["00000000.json", "00000001.json"] and len(names(temporary=True)) == 1
    # 3. resumed, killed with its second chunk written whole but not renamed
    p = run_sweep([*SWEEP, "--resume", "--out", str(out)], kill=("written", "chunk:1"))
    assert p.returncode == -9
    assert names() == ["00000000.json", "00000001.json", "00000002.json"]
    assert [n.split(".")[1] for n in names(temporary=True)] == ["00000003"]   # step 2's cleared, this one's left
    # 4. a chunk damaged meanwhile; resumed, killed while writing results.csv: every chunk is
    #    there, no results.csv (it is written whole or not at all)
    (chunks / "00000001.json").write_bytes((chunks / "00000001.json").read_bytes()[:-40])
    p = run_sweep([*SWEEP, "--resume", "--out", str(out)], kill=("mid", "results.csv"))
    assert p.returncode == -9
    assert "00000001.json: unreadable" in p.stderr and "its cases are solved again" in p.stderr
    assert names() == [f"{i:08d}.json" for i in range(5)]
    assert not (out / "results.csv").exists() and len(list(out.glob(".results.csv.*.tmp"))) == 1
    # 5. resumed to the end: the whole result, every point once, as the run never killed
    p = run_sweep([*SWEEP, "--resume", "--out", str(out)])
    assert p.returncode == 0, p.stderr[-2000:]
    assert names() == [f"{i:08d}.json" for i in range(5)] and names(temporary=True) == []
    assert not list(out.glob(".*.tmp"))
    rows = read_csv(out / "results.csv")
    assert len(rows) == 5 and len({r["mu"] for r in rows}) == 5
    same_results(rows, read_csv(tmp_path / "ref" / "results.csv"))
    assert rows[0]["status"] == "infeasible" and rows[-1]["status"] == "converged"
    # provenance: every process that solved a chunk, the killed ones too, named by each chunk
    procs = json.loads((out / "results.json").read_text())["processes"]
    assert [r["status"] for r in procs] == ["running"] * 3 + ["done"] * 2     # run 4 died after its share
    assert [len(r["chunks"]) for r in procs] == [1, 0, 1, 3, 0]   # recorded after each chunk's rename
    producers = {json.loads((chunks / n).read_text())["producer"]["process"] for n in names()}
    assert len(producers) == 3 and producers <= {r["record"] for r in procs} and all(r["pid"] > 0 and r["jaxgrasp"]["jaxgrasp_version"] for r in procs)
