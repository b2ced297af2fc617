"""The random scenario generator: deterministic per seed, every path IK-checked, bundled shapes."""

import dataclasses

import numpy as np
import pytest

from jaxgrasp.model import arms, generate
from jaxgrasp.model.scenario import BUNDLED, bundled_path, load_scenario

SEED = 7
INDICES = range(6)   # two of each kind


@pytest.fixture(scope="module")
def scns():
    return [generate.random_scenario(SEED, i) for i in INDICES]


@pytest.fixture(scope="module")
def bundled():
    return {n: arms.resolve_ik(load_scenario(bundled_path(n))) for n in BUNDLED}


def _arrays(scn):
    return {f.name: np.asarray(getattr(scn, f.name)) for f in dataclasses.fields(scn)
            if not f.metadata.get("static")}


@pytest.mark.slow
def test_deterministic_per_seed_and_independent_of_n(scns):
    again = generate.random_scenarios(3, SEED)
    for a, b in zip(scns[:3], again):
        for k, v in _arrays(a).items():
            np.testing.assert_array_equal(v, _arrays(b)[k], err_msg=k)
    other = generate.random_scenario(SEED + 1, 1)
    assert not np.allclose(np.asarray(other.position), np.asarray(scns[1].position))


def test_kinds_cycle_and_orientation(scns, bundled):
    for i, scn in zip(INDICES, scns):
        kind = generate.KINDS[i % 3]
        assert kind in scn.name
        eul = np.asarray(scn.euler_xyz)
        if kind == "new3d":
            assert np.all(eul == 0.0)
        if kind == "new6d":
            assert np.all(eul[[0, -1]] == 0.0) and np.abs(eul).max() > 0.05
            assert np.all(np.abs(eul) <= np.asarray(generate.EULER_RANGE))
        if kind != "perturbed":
            pos = np.asarray(scn.position)
            for ax, (lo, hi) in enumerate(generate.BOX):
                assert np.all((pos[:, ax] >= lo) & (pos[:, ax] <= hi))
            steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
            assert np.all((steps >= generate.STEP_RANGE[0] - 1e-12) & (steps <= generate.STEP_RANGE[1] + 1e-12))
        else:
            base = bundled[generate.PERTURB_BASES[(i // 3) % 2]]
            d = np.asarray(scn.position) - np.asarray(base.position)
            assert np.all(d[[0, -1]] == 0.0) and 0.0 < np.abs(d).max() < 10 * generate.POS_SIGMA


def test_every_scenario_passes_the_ik_checks(scns):
    for scn in scns:
        again = arms.resolve_ik(scn)           # raises ScenarioError on any path problem
        np.testing.assert_array_equal(np.asarray(again.ik_branch), np.asarray(scn.ik_branch))
        rep = arms.path_report(scn)
        assert min(rep["sigma_min_left"].min(), rep["sigma_min_right"].min()) >= generate.SIGMA_MARGIN
        # the stored seeds are the start angles of the chosen branches
        np.testing.assert_allclose(rep["q_left"][0], np.asarray(scn.q0_left), atol=1e-12)
        np.testing.assert_allclose(rep["q_right"][0], np.asarray(scn.q0_right), atol=1e-12)


def test_random_numbers_in_their_ranges(scns):
    for scn in scns:
        assert generate.MASS_RANGE[0] <= float(scn.mass) <= generate.MASS_RANGE[1]
        assert generate.MU_RANGE[0] <= float(scn.mu) <= generate.MU_RANGE[1]
        assert np.all(np.abs(np.asarray(scn.com_offset)) <= np.asarray(generate.COM_RANGE))
        assert generate.PAD_OFFSET_RANGE[0] <= float(scn.pad_offset) <= generate.PAD_OFFSET_RANGE[1]


def test_shapes_and_statics_agree_with_the_bundled(scns, bundled):
    for i, scn in zip(INDICES, scns):
        ref = bundled[generate.PERTURB_BASES[(i // 3) % 2]] if generate.KINDS[i % 3] == "perturbed" else bundled["3D2"]
        assert (scn.degree, scn.has_seeds) == (ref.degree, ref.has_seeds)
        for k, v in _arrays(scn).items():
            assert v.shape == np.asarray(getattr(ref, k)).shape, k
            assert v.dtype == np.asarray(getattr(ref, k)).dtype, k
    assert np.asarray(bundled["3D2"].position).shape == (generate.N_CTRL, 3)


def test_write_scenario_round_trip(scns, tmp_path):
    for scn in scns[:3]:
        back = arms.resolve_ik(load_scenario(generate.write_scenario(scn, tmp_path / f"{scn.name}.toml")))
        assert back.name == scn.name and back.has_seeds
        for k, v in _arrays(scn).items():
            np.testing.assert_array_equal(np.asarray(getattr(back, k)), v, err_msg=k)


def test_split_and_bad_kind():
    assert [generate.split_half(i) for i in range(4)] == ["tuning", "report", "tuning", "report"]
    with pytest.raises(ValueError, match="kind = 'spiral'"):
        generate.random_scenario(0, 0, kind="spiral")
