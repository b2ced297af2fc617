"""The compile cache holds code: its folders are private, one that others can write is
refused, and a stored program's static data is checked JSON, never a pickle.

The solves of a refused cache and of a second process are in ``tests/test_programs.py``.
"""

import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from jaxgrasp.planning import compiled, planner
from jaxgrasp.runtime import programs
from jaxgrasp.nlp.config import SolverConfig
from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.model.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
OTHER_UID = 4242

# the store as it was with pickled static data, its payload a file written on load
CRAFT = textwrap.dedent("""
    import os, pickle, sys
    import jax, jaxgrasp
    from jaxgrasp.model.scenario import Scenario
    sentinel, out = sys.argv[1:3]

    class Plant:
        def __reduce__(self):
            return (open, (sentinel, "w"))

    jax.export.register_pytree_node_serialization(
        Scenario, serialized_name="jaxgrasp.model.scenario.Scenario",
        serialize_auxdata=lambda aux: pickle.dumps(Plant()), deserialize_auxdata=pickle.loads)
    scn = jaxgrasp.load_scenario("3D2")
    data = jax.export.export(jax.jit(lambda s: s.mass * 2.0))(scn).serialize()
    with open(out, "wb") as fh:
        fh.write(data)
    try:
        jax.export.deserialize(bytearray(data))   # the old loader runs the payload
    except Exception:                             # (and then fails on what it made)
        pass
    assert os.path.exists(sentinel)
    os.remove(sentinel)
    print("CRAFTED")
""")


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """An empty cache folder of this test, not trusted as shared."""
    monkeypatch.setenv(programs.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.delenv(programs.TRUST_ENV, raising=False)
    return tmp_path / "cache"


@pytest.mark.slow
def test_a_crafted_pickle_is_not_run_and_the_entry_is_exported_again(cache, tmp_path, capfd):
    sentinel, crafted = tmp_path / "sentinel", tmp_path / "crafted.jaxexport"
    p = subprocess.run([sys.executable, "-c", CRAFT, str(sentinel), str(crafted)], capture_output=True, text=True,
                       timeout=300, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 0 and "CRAFTED" in p.stdout, p.stderr[-3000:]
    assert not sentinel.exists()

    scn = load_scenario("3D2")
    args = (scn,)
    fn = jax.jit(lambda s: s.mass * 2.0)
    programs.register_pytree_types(Scenario)
    entry = cache / "programs" / f"crafted-{programs._program_key('crafted', None, args)}.jaxexport"
    assert programs._programs_dir() == entry.parent
    shutil.copyfile(crafted, entry)
    capfd.readouterr()
    call, found = programs.exported("crafted", fn, None, args)
    assert not sentinel.exists()
    assert not found                      # corrupt: exported again over it
    assert float(call(*args)) == float(scn.mass) * 2.0
    err = [line for line in capfd.readouterr().err.splitlines() if str(entry) in line]
    assert len(err) == 1 and "unreadable" in err[0] and "not JSON" in err[0], err
    programs._LOADED.clear()
    call, found = programs.exported("crafted", fn, None, args)   # the new entry: checked JSON
    assert found and float(call(*args)) == float(scn.mass) * 2.0
    assert not sentinel.exists()


def test_static_data_round_trips_and_anything_else_is_refused():
    for cls in compiled.PYTREE_TYPES:     # every type a stored program may hold
        programs.StaticCodec(cls)
    codec = programs.StaticCodec(planner.Solution)
    aux = (OCPOptions(variant="vary", N=12, eps=0.5),)
    assert codec.decode(codec.encode(aux)) == aux
    cfg = programs.StaticCodec(SolverConfig)
    aux = jax.tree_util.tree_flatten(SolverConfig(second_order=True, reg_update=None))[1].node_data()[1]
    assert cfg.decode(cfg.encode(aux)) == aux

    good = codec.encode((OCPOptions(N=12),)).decode()
    bad = [
        b"\x80\x04K\x01.",                                            # a pickle
        good.replace('"N": 12', '"N": "12"').encode(),                 # a string for an int
        good.replace('"N": 12', '"N": 12.0').encode(),                 # a float for an int
        good.replace('"variant": "const"', '"variant": "other"').encode(),   # not one of the Literal's
        good.replace('"N": 12', '"N": 1').encode(),                    # refused by OCPOptions itself
        good.replace('"N": 12,', '').encode(),                         # a field missing
        good.replace('"N": 12', '"N": 12, "extra": 1').encode(),       # a field too many
        good.replace("jaxgrasp.planning.solution.Solution", "os.system").encode(),   # another type
        good.replace("jaxgrasp.static/1", "pickle").encode(),          # another format
        b'{"format": "jaxgrasp.static/1"}',
    ]
    for data in bad:
        with pytest.raises(ValueError):
            codec.decode(data)
    odd = OCPOptions(N=12)
    object.__setattr__(odd, "eps", "0.1")
    with pytest.raises(TypeError, match="not of its declared type"):
        codec.encode((odd,))


def test_folders_are_created_private(cache):
    assert programs._programs_dir() == cache / "programs"
    assert _mode(cache) == 0o700 and _mode(cache / "programs") == 0o700


SETUPS = {"world": lambda p: p.chmod(0o777), "group": lambda p: p.chmod(0o770),
          "owner": lambda p: os.chown(p, OTHER_UID, -1)}


@pytest.mark.parametrize("setup, trusted, why", [
    ("world", False, "writable by every user (mode 0777)"),
    ("world", True, "writable by every user (mode 0777)"),
    ("group", False, "writable by its group (mode 0770)"),
    ("group", True, None),
    ("owner", False, f"owned by uid {OTHER_UID}, not by this user"),
    ("owner", True, None),
])
def test_a_folder_others_can_write_is_refused_once(cache, monkeypatch, capfd, setup, trusted, why):
    if setup == "owner" and os.geteuid() != 0:
        pytest.skip("giving a folder to another user needs root")
    cache.mkdir(mode=0o700)
    SETUPS[setup](cache)
    if trusted:
        monkeypatch.setenv(programs.TRUST_ENV, "1")
    capfd.readouterr()
    found = [programs._programs_dir() for _ in range(2)]
    err = capfd.readouterr().err.splitlines()
    if why is None:
        assert found == [cache / "programs"] * 2 and not err
        return
    assert found == [None, None]
    assert not (cache / "programs").exists()
    assert len(err) == 1, err             # one line, once per process
    assert err[0].startswith(f"jaxgrasp: compile cache disabled: {cache} is {why}")
    assert (programs.TRUST_ENV in err[0]) == ("every user" not in why)   # sharing cannot help a world-writable one


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")
def test_a_stored_program_of_another_user_is_not_loaded(cache, capfd):
    fn = jax.jit(lambda a: jnp.cos(a) + 1.0)
    args = (jnp.arange(4.0),)
    call, found = programs.exported("other_owner", fn, None, args)
    assert not found
    (entry,) = (cache / "programs").glob("other_owner-*.jaxexport")
    assert _mode(entry) == 0o600
    os.chown(entry, OTHER_UID, -1)
    programs._LOADED.clear()
    capfd.readouterr()
    call, found = programs.exported("other_owner", fn, None, args)
    assert not found and jnp.allclose(call(*args), jnp.cos(args[0]) + 1.0)
    assert f"owned by uid {OTHER_UID}" in capfd.readouterr().err
    assert entry.stat().st_uid == os.geteuid()   # exported again over it
    programs._LOADED.clear()
    assert programs.exported("other_owner", fn, None, args)[1]


def test_a_trusted_shared_cache_is_shared_with_the_group(cache, monkeypatch):
    """Sharing: new folders take the parent's group bits and stored programs are group-readable."""
    monkeypatch.setenv(programs.TRUST_ENV, "1")
    cache.parent.chmod(0o2770)
    call, found = programs.exported("shared_group", jax.jit(lambda a: a * 3.0), None, (jnp.arange(2.0),))
    assert not found
    assert _mode(cache) == _mode(cache / "programs") == 0o2770
    (entry,) = (cache / "programs").glob("shared_group-*.jaxexport")
    assert _mode(entry) == 0o640
    programs._LOADED.clear()
    assert programs.exported("shared_group", jax.jit(lambda a: a * 3.0), None, (jnp.arange(2.0),))[1]
