"""Compiled programs outlive the process: a second process loads the stored program.

Measured by the stores' own counters (``programs.STATS`` and JAX's compilation-cache hit
events), never by timing.
"""

import json
import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from jaxgrasp.runtime import programs

SCRIPT = textwrap.dedent("""
    import json, sys
    from jax._src import monitoring
    hits = []
    monitoring.register_event_listener(
        lambda name, **kw: hits.append(name) if name == "/jax/compilation_cache/cache_hits" else None)
    import jax, jaxgrasp
    from jaxgrasp.planning import planner
    from jaxgrasp.planning import compiled
    from jaxgrasp.runtime import programs
    from jaxgrasp.ocp.problem import OCPOptions
    sol = planner.solve_ocp(jaxgrasp.load_scenario(sys.argv[1]), OCPOptions(N=10, constraint_points=1))
    print("RESULT" + json.dumps({"stats": programs.STATS, "history": programs.HISTORY, "hits": len(hits), "status": sol.status_enum.label,
                                 "t_e": float(sol.t_e), "name": sol.scenario.name}))
""")


def _solve_in_new_process(name: str, cache: Path) -> dict:
    env = dict(os.environ, JAXGRASP_CACHE_DIR=str(cache))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env.pop(programs.TRUST_ENV, None)
    p = subprocess.run([sys.executable, "-c", SCRIPT, name], env=env, capture_output=True, text=True,
                       timeout=1200, cwd=Path(__file__).resolve().parents[1])
    assert p.returncode == 0, p.stderr[-3000:]
    out = dict(json.loads(p.stdout.split("RESULT", 1)[1]), stderr=p.stderr)
    # the set-up and solver programs (the model's small programs go through the store too)
    out["history"] = [h for h in out["history"] if h[0] in ("setup", "solve_ocp")]
    return out


@pytest.mark.slow
def test_second_process_loads_the_stored_program(tmp_path):
    first = _solve_in_new_process("3D2", tmp_path)
    # the solver program is compiled on a thread of its own beside the set-up program
    # (compiled.compile_ahead): either may be stored first
    assert sorted(first["history"]) == [["setup", "exported"], ["solve_ocp", "exported"]]
    assert list((tmp_path / "programs").glob("solve_ocp-*.jaxexport"))
    # private: what the cache holds is run as code
    assert {sub: stat.S_IMODE((tmp_path / sub).stat().st_mode) for sub in ("programs", "xla")} == \
        {"programs": 0o700, "xla": 0o700}
    # another scenario of the same shapes (6D2: 8 control points as 3D2; numeric values and
    # labels differ) in a new process: no trace (both exported programs are found) and the
    # executables from the compilation cache
    second = _solve_in_new_process("6D2", tmp_path)
    assert sorted(second["history"]) == [["setup", "loaded"], ["solve_ocp", "loaded"]]
    assert second["hits"] >= 2
    # a path of another shape (3D1: 10 control points) needs its own set-up program only:
    # the reduced form's solver program does not depend on the path's shape
    third = _solve_in_new_process("3D1", tmp_path)
    assert sorted(third["history"]) == [["setup", "exported"], ["solve_ocp", "loaded"]]
    assert [second["name"], first["name"], third["name"]] == ["6D2", "3D2", "3D1"]
    assert first["status"] == second["status"] == third["status"] == "converged"
    assert len({first["t_e"], second["t_e"], third["t_e"]}) == 3


@pytest.mark.slow
def test_a_world_writable_cache_is_refused_and_the_solve_goes_on(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    run = _solve_in_new_process("3D2", shared)
    assert run["status"] == "converged"
    assert run["stats"] == {"loaded": 0, "exported": 0, "recalled": 0} and run["history"] == []
    assert not list(shared.iterdir())     # nothing written there, nothing read
    said = [line for line in run["stderr"].splitlines() if str(shared) in line]
    assert len(said) == 1, run["stderr"][-3000:]
    assert said[0].startswith(f"jaxgrasp: compile cache disabled: {shared} is writable by every user (mode 0777)")


def test_cache_folder_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(programs.CACHE_ENV, str(tmp_path / "c"))
    assert programs.cache_dir() == tmp_path / "c"
    monkeypatch.setenv(programs.CACHE_ENV, "")
    assert programs.cache_dir() is None
    monkeypatch.delenv(programs.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert programs.cache_dir() == tmp_path / "xdg" / "jaxgrasp"


def test_a_corrupt_stored_program_is_exported_again(monkeypatch, tmp_path):
    import jax
    import jax.numpy as jnp

    monkeypatch.setenv(programs.CACHE_ENV, str(tmp_path))
    fn = jax.jit(lambda a: jnp.sin(a) * 2.0)
    args = (jnp.arange(3.0),)
    key = programs._program_key("toy", None, args)
    bad = tmp_path / "programs" / f"toy-{key}.jaxexport"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"not a program")
    call, found = programs.exported("toy", fn, None, args)
    assert not found
    assert jnp.allclose(call(*args), 2.0 * jnp.sin(args[0]))
    programs._LOADED.clear()
    call, found = programs.exported("toy", fn, None, args)
    assert found and jnp.allclose(call(*args), 2.0 * jnp.sin(args[0]))


def test_records_come_back_as_stored_and_bad_ones_are_none(monkeypatch, tmp_path):
    from jaxgrasp.runtime import records

    monkeypatch.setenv(programs.CACHE_ENV, str(tmp_path))
    assert records.recall("toy", "k") is None
    records.remember("toy", "k", {"a": [1, 2.5], "b": "x"})
    assert records.recall("toy", "k") == {"a": [1, 2.5], "b": "x"}
    assert records.recall("toy", "other key") is None
    (path,) = (tmp_path / "records").glob("toy-*.json")
    path.write_text("{not json")
    assert records.recall("toy", "k") is None
    path.unlink()
    path.symlink_to(tmp_path / "elsewhere.json")     # a link is never followed
    (tmp_path / "elsewhere.json").write_text("{}")
    assert records.recall("toy", "k") is None
    monkeypatch.setenv(programs.CACHE_ENV, "")
    records.remember("toy", "k", 1)                 # the cache off: nothing stored, nothing recalled
    assert records.recall("toy", "k") is None


@pytest.mark.parametrize("static", [("a", 1), ("a", 2)])
def test_key_depends_on_static_options_and_shapes(static):
    import jax.numpy as jnp

    k1 = programs._program_key("p", static, (jnp.zeros(3),))
    assert k1 != programs._program_key("p", static, (jnp.zeros(4),))
    assert k1 != programs._program_key("p", ("b", 0), (jnp.zeros(3),))
    assert k1 == programs._program_key("p", static, (jnp.ones(3),))


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="counts Linux memory mappings")
def test_release_compiled_returns_the_memory_mappings_of_compiled_programs():
    """Compiled programs each hold memory mappings until released; release_compiled empties
    jaxgrasp's tables of executables too (a held executable would keep its mappings)."""
    import jax
    import jax.numpy as jnp

    from jaxgrasp.planning import compiled

    def mappings() -> int:
        with open("/proc/self/maps") as fh:
            return sum(1 for _ in fh)

    programs.release_compiled()
    before = mappings()
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + jnp.cos(x) ** 2)
    for n in range(1, 121):     # 120 programs: one per shape
        f(jnp.ones(n)).block_until_ready()
    held, _ = compiled.executable(jax.jit(lambda x: x * 2.0), ("release test",), (jnp.ones(3),))
    grown = mappings() - before
    assert grown > 120, grown          # at least one mapping each
    assert compiled.EXECUTABLES
    programs.release_compiled()
    assert not compiled.EXECUTABLES
    del held
    import gc

    gc.collect()
    assert mappings() - before < 0.2 * grown


def test_lapack_preload_serves_jaxlib_and_leaves_scipy_linalg_importable():
    """The two Cython modules load without scipy.linalg; jaxlib's LAPACK kernels then work
    (a solve against NumPy's), and a later ``import scipy.linalg`` is the whole package."""
    script = textwrap.dedent("""
        import sys
        import numpy as np
        from jaxgrasp.runtime import lapack
        lapack.preload()
        assert "scipy.linalg" not in sys.modules and "scipy.linalg.cython_lapack" in sys.modules
        import jax, jax.numpy as jnp
        jax.config.update("jax_enable_x64", True)
        A, b = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]]), np.array([1.0, 2.0, 3.0])
        assert np.allclose(np.asarray(jnp.linalg.solve(A, b)), np.linalg.solve(A, b), rtol=1e-12)
        import scipy.linalg
        assert np.allclose(scipy.linalg.solve(A, b), np.linalg.solve(A, b), rtol=1e-12)
        print("OK")
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                       cwd=Path(__file__).resolve().parents[1])
    assert p.returncode == 0 and p.stdout.strip() == "OK", p.stderr[-2000:]
