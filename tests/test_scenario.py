"""Scenario loading: bundled files load; malformed files give one clear line naming file, key, value."""

import dataclasses
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.model import arms
from jaxgrasp.model.scenario import (
    BUNDLED,
    BUNDLED_DIR,
    NUMERIC_FIELDS,
    Scenario,
    ScenarioError,
    bundled_path,
    load_scenario,
)

from conftest import SCENARIOS, run_without

BASE = (SCENARIOS / "3D1.toml").read_text()


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenarios_load(name):
    scn = load_scenario(SCENARIOS / f"{name}.toml")
    assert scn.name == name
    assert scn.degree == 4 and scn.n_ctrl == scn.position.shape[0]
    assert scn.qdot_max.shape == (6,) and scn.position.dtype == jnp.float64
    assert float(scn.mu_star) == pytest.approx(0.9 * 0.531709431661)
    assert scn.has_seeds


def test_scenario_is_a_pytree_with_static_shapes():
    scn = load_scenario(SCENARIOS / "3D1.toml")
    leaves, treedef = jax.tree_util.tree_flatten(scn)
    assert len(leaves) == len(NUMERIC_FIELDS) + 2  # + ik_branch, ik_wrap
    again = jax.tree_util.tree_unflatten(treedef, leaves)
    assert again.name == "3D1" and again.degree == 4
    # a numeric field is a leaf: vmap over mu works and keeps static metadata
    batch = dataclasses.replace(scn, mu=jnp.linspace(0.3, 0.6, 4))
    out = jax.vmap(lambda s: s.mu_star, in_axes=(Scenario(**{
        **{f.name: None for f in dataclasses.fields(Scenario) if not f.metadata.get("static")},
        "mu": 0}, name=scn.name, source=scn.source, degree=scn.degree, has_seeds=scn.has_seeds),))(batch)
    np.testing.assert_allclose(out, 0.9 * np.linspace(0.3, 0.6, 4))


def _sub(old: str, new: str, text: str = BASE) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


CASES = [
    ("missing table", lambda: re.sub(r"\[cost\]\nk1 = 10.0.*\nk2 = 0.01.*\n", "", BASE), "[cost]", "missing table"),
    ("unknown key", lambda: _sub("mass = 2.022", "mass = 2.022\ncolour = 3"), "object.colour", "unknown key"),
    ("unknown table", lambda: BASE + "\n[extras]\nfoo = 1\n", "extras", "unknown table"),
    ("missing key", lambda: _sub("safety = 0.9", "#"), "contact.safety", "missing key"),
    ("wrong shape", lambda: _sub("size = [0.2, 0.122, 0.23]", "size = [0.2, 0.122]"), "object.size", "expected shape (3,)"),
    ("nan", lambda: _sub("mu = 0.531709431661", "mu = nan"), "contact.mu", "non-finite"),
    ("negative mass", lambda: _sub("mass = 2.022", "mass = -1.0"), "object.mass", "must be >"),
    ("fp_min >= fp_max", lambda: _sub("fp_min = 5.0", "fp_min = 60.0"), "limits.fp_min", "must be < limits.fp_max"),
    ("degree too high", lambda: _sub("degree = 4", "degree = 10"), "path.degree", "needs more control points"),
    ("degree too low", lambda: _sub("degree = 4", "degree = 2"), "path.degree", "must be >= 3"),
    ("safety above one", lambda: _sub("safety = 0.9", "safety = 1.5"), "contact.safety", "must be <= 1"),
    ("string for number", lambda: _sub("k1 = 10.0", 'k1 = "ten"'), "cost.k1", "expected a number"),
    ("bad model", lambda: _sub('model = "ur10e"', 'model = "ur5"'), "robots.model", "ur10e"),
    ("one seed only", lambda: re.sub(r"q0_right = .*\n", "", BASE), "ik.q0_right", "missing key"),
    ("bad rows", lambda: _sub("[0.0, 0.5, 0.9],\n]", "[0.0, 0.5, 0.9],\n[0.0, 0.5],\n]"), "path.position", "expected"),
    ("not toml", lambda: BASE + "\n[[[", "<toml>", "not valid TOML"),
    ("negative jerk", lambda: _sub("jerk_max = [5.0, 5.0]", "jerk_max = [5.0, -5.0]"), "limits.jerk_max", "must be > 0"),
    ("base key", lambda: _sub("left_base = { xyz", "left_base = { xzy"), "robots.left_base.xzy", "unknown key"),
]


@pytest.mark.parametrize("label,make,key,reason", CASES, ids=[c[0] for c in CASES])
def test_malformed_scenario_errors(tmp_path, label, make, key, reason):
    path = tmp_path / "bad.toml"
    path.write_text(make())
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    assert key in msg and reason in msg, msg


def test_unreachable_start_pose(tmp_path):
    # move the whole path 3 m away: far beyond the UR10e's ~1.3 m reach
    text = BASE.replace("[0.0, -0.5, 0.45]", "[3.0, -0.5, 0.45]", 1)
    path = tmp_path / "far.toml"
    path.write_text(text)
    scn = load_scenario(path)                   # loading validates the file only
    with pytest.raises(ScenarioError) as err:
        arms.resolve_ik(scn)
    msg = str(err.value)
    assert msg.startswith(str(path)) and "\n" not in msg
    assert "s = 0" in msg, msg


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


# ---------------------------------------------------------------------------------------
# Bundled scenarios: package data, loadable by name
# ---------------------------------------------------------------------------------------

def test_bundled_dir_is_inside_the_package():
    import jaxgrasp

    assert BUNDLED_DIR == Path(jaxgrasp.__file__).resolve().parent / "scenarios"
    assert sorted(p.stem for p in BUNDLED_DIR.glob("*.toml")) == sorted(BUNDLED)


@pytest.mark.parametrize("name", BUNDLED)
def test_shipped_copies_are_identical_to_the_package_data(name):
    # experiments/scenarios/ holds copies for browsing; the package's files are canonical
    assert (SCENARIOS / f"{name}.toml").read_bytes() == (BUNDLED_DIR / f"{name}.toml").read_bytes()


def test_load_by_bundled_name_equals_load_by_path():
    by_name = load_scenario("6D1")
    by_path = load_scenario(SCENARIOS / "6D1.toml")
    assert by_name.name == "6D1"
    assert Path(by_name.source) == BUNDLED_DIR / "6D1.toml"
    for a, b in zip(jax.tree_util.tree_leaves(by_name), jax.tree_util.tree_leaves(by_path)):
        np.testing.assert_array_equal(a, b)


def test_existing_file_wins_over_a_bundled_name(tmp_path, monkeypatch):
    # a file literally called "3D1" in the working folder is read, not the bundled 3D1
    monkeypatch.chdir(tmp_path)
    Path("3D1").write_text(BASE.replace('name = "3D1"', 'name = "mine"', 1))
    assert bundled_path("3D1") == Path("3D1")
    assert load_scenario("3D1").name == "mine"
    monkeypatch.chdir(SCENARIOS.parent)
    assert bundled_path("3D1") == BUNDLED_DIR / "3D1.toml"


def test_unknown_name_lists_the_bundled_ones(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError) as err:
        load_scenario("7D1")
    msg = str(err.value)
    assert "\n" not in msg
    assert "'7D1'" in msg and "no such bundled scenario" in msg
    assert all(name in msg for name in BUNDLED), msg


def test_a_path_is_never_taken_for_a_bundled_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # a missing path (folder part or .toml suffix) reports the file, not the bundled list
    for missing in (tmp_path / "3D1", tmp_path / "3D1.toml", "3D1.toml"):
        with pytest.raises(ScenarioError, match="cannot read"):
            load_scenario(missing)


def test_load_scenario_is_validation_only():
    """Loading neither imports the arm model nor compiles its IK grid: a fresh
    interpreter loads every bundled scenario and has no jaxgrasp.model.arms or kinematics, and
    the scenarios are marked unresolved."""
    code = ("import sys, jaxgrasp\n"
            "from jaxgrasp.model.scenario import BUNDLED, load_scenario\n"
            "scns = [load_scenario(n) for n in BUNDLED]\n"
            "mods = sorted(m for m in sys.modules if m in ('jaxgrasp.model.arms', 'jaxgrasp.model.kinematics'))\n"
            "print(mods, [s.ik_resolved for s in scns])\n")
    p = run_without((), code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[] [False, False, False, False]", p.stdout


def test_joint_path_refuses_an_unresolved_scenario():
    """The IK branches are a separate step: asking the joint path before it is one clear
    error naming the step, not branch 0 in silence."""
    scn = load_scenario("3D1")
    with pytest.raises(ValueError, match=r"arms\.resolve_ik"):
        arms.joint_path(scn, 0.5)
    res = arms.choose_ik_branches(scn)
    again = res.apply(scn)
    assert again.ik_resolved and tuple(int(b) for b in again.ik_branch) == res.branch
    assert arms.ensure_ik(again) is again
    np.testing.assert_array_equal(np.asarray(arms.resolve_ik(scn).ik_wrap), np.asarray(again.ik_wrap))
