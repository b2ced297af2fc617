"""Sweeps run as subprocesses for the crash and multi-process tests: the command line with a
:data:`jaxgrasp.studies.sweep.store.HOOK` that SIGKILLs its own process at a named write, and the
comparison of two results.csv."""

import csv
import math
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

KILLER = textwrap.dedent("""
    # the sweep's command line, SIGKILLed at the write named by KILL_PHASE and KILL_AT
    # (chunk:K, the K-th chunk this process writes, or a file name such as results.csv)
    import os, signal, sys
    from jaxgrasp.studies.sweep import store
    phase, target = os.environ.get("KILL_PHASE", ""), os.environ.get("KILL_AT", "")
    count = {"n": -1}
    def hook(ph, path):
        chunk = path.parent.name == "chunks"
        if chunk and ph == "begin":
            count["n"] += 1
        if ph == phase and (f"chunk:{count['n']}" if chunk else path.name) == target:
            os.kill(os.getpid(), signal.SIGKILL)
    store.HOOK = hook
    from jaxgrasp.cli.sweep import main
    sys.exit(main(sys.argv[1:]))
""")


def run_sweep(args: list[str], kill: tuple[str, str] | None = None, timeout: float = 600,
              **popen) -> subprocess.CompletedProcess:
    """``python -m jaxgrasp.sweep ARGS`` in a subprocess, SIGKILLed at ``kill`` = (phase, at)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    env.pop("KILL_PHASE", None)
    if kill is not None:
        env.update(KILL_PHASE=kill[0], KILL_AT=kill[1])
    return subprocess.run([sys.executable, "-c", KILLER, *args], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, check=False, **popen)


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def same_results(a: list[dict], b: list[dict], rtol: float = 1e-6) -> None:
    """The rows of two results.csv agree: the columns in order, the points, the statuses, and
    t_e and the objective to solver tolerance."""
    assert list(a[0]) == list(b[0])
    assert [(r["scenario"], r["variant"], r["mu"]) for r in a] == [(r["scenario"], r["variant"], r["mu"]) for r in b]
    assert [r["status"] for r in a] == [r["status"] for r in b]
    for ra, rb in zip(a, b):
        for k in ("t_e", "objective", "f_p_max"):
            if ra[k] or rb[k]:
                assert math.isclose(float(ra[k]), float(rb[k]), rel_tol=rtol), (k, ra[k], rb[k])


def free_port() -> int:
    """A TCP port of 127.0.0.1 free now (for a coordinator)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_processes(n: int, args: list[str], kill: dict[int, tuple[str, str]] | None = None) -> list[subprocess.Popen]:
    """``args`` as ``n`` processes of one sweep on this host (coordinator on 127.0.0.1),
    process i SIGKILLed at ``kill[i]`` = (phase, at); :func:`finish` waits for them."""
    kill = kill or {}
    port = free_port()
    procs = []
    for i in range(n):
        env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
        env.pop("KILL_PHASE", None)
        if i in kill:
            env.update(KILL_PHASE=kill[i][0], KILL_AT=kill[i][1])
        procs.append(subprocess.Popen([sys.executable, "-c", KILLER, *args, "--coordinator", f"127.0.0.1:{port}",
                                       "--num-processes", str(n), "--process-id", str(i)], env=env, cwd=ROOT,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    return procs


def finish(procs: list[subprocess.Popen], timeout: float = 900) -> list[subprocess.CompletedProcess]:
    done = []
    for p in procs:
        out, err = p.communicate(timeout=timeout)
        done.append(subprocess.CompletedProcess(p.args, p.returncode, out, err))
    return done
