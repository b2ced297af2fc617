"""Packaging: a non-editable ``pip install`` into a fresh virtual environment runs the
command line from any folder, with the bundled scenarios read from the installed copy.

This is the CI check of the packaging. The environment is built offline: ``--system-site-packages``
supplies the dependencies (jax, casadi, ...) and setuptools, ``--no-deps
--no-build-isolation --no-index`` keep pip off the network. The machine may also hold an
editable install of a checkout; the tests assert that the installed copy shadows it
(the venv's own site-packages precedes the system one on ``sys.path``).

The project is copied to a temporary folder before the build, so that the build's
``build/`` and ``*.egg-info`` folders land there: neither litters the checkout, nor can a
stale ``build/lib`` of an earlier build leak removed files into the wheel.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import site
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from conftest import ROOT

PIP_TIMEOUT_S = 300
SOLVE_TIMEOUT_S = 600


def _clean_env() -> dict[str, str]:
    """The environment of the child processes: nothing that points back at the checkout."""
    drop = ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update(PYTHONNOUSERSITE="1", PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1",
               PIP_NO_INPUT="1")
    return env


def _copy_sources(dest: Path) -> None:
    """The files a build of the project reads: top-level files and the package."""
    dest.mkdir()
    for item in ROOT.iterdir():
        if item.is_file():
            shutil.copy2(item, dest / item.name)
    shutil.copytree(ROOT / "jaxgrasp", dest / "jaxgrasp",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


def _venv_site(venv_dir: Path) -> Path:
    found = sorted(venv_dir.glob("lib/python*/site-packages"))
    assert len(found) == 1, found
    return found[0]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python of the fresh venv, its site-packages, an empty working folder, env)."""
    base = tmp_path_factory.mktemp("packaging")
    src = base / "src"
    _copy_sources(src)
    venv_dir = base / "venv"
    env = _clean_env()
    # --without-pip: the system pip (visible through the system site) installs into the
    # venv; a venv's own bundled setuptools can be too old to build a wheel offline
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip",
                    str(venv_dir)], check=True, env=env, timeout=PIP_TIMEOUT_S)
    site_dir = _venv_site(venv_dir)
    if sys.prefix != sys.base_prefix:
        # run from a virtual environment: "system site" is the base interpreter's, so make
        # this environment's packages (the dependencies) visible too, after the venv's own
        (site_dir / "_outer_site.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    python = venv_dir / "bin" / "python"
    res = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", "--no-index", "--no-deps",
         "--no-build-isolation", str(src)],
        capture_output=True, text=True, env=env, timeout=PIP_TIMEOUT_S,
    )
    assert res.returncode == 0, f"pip install failed:\n{res.stdout[-2000:]}\n{res.stderr[-4000:]}"
    work = base / "work"
    work.mkdir()
    return python, site_dir, work, env


def _inside(path: str | Path, folder: Path) -> bool:
    return Path(path).resolve().is_relative_to(folder.resolve())


@pytest.mark.slow
def test_installed_copy_is_imported_with_its_data(installed):
    python, site_dir, work, env = installed
    probe = (
        "import json, jaxgrasp\n"
        "from jaxgrasp.model.scenario import BUNDLED_DIR\n"
        "print(json.dumps({'file': jaxgrasp.__file__, 'version': jaxgrasp.__version__,\n"
        "    'provenance': jaxgrasp.provenance(), 'bundled_dir': str(BUNDLED_DIR),\n"
        "    'name': jaxgrasp.load_scenario('6D2').name}))\n"
    )
    res = subprocess.run([str(python), "-c", probe], cwd=work, capture_output=True, text=True,
                         env=env, timeout=PIP_TIMEOUT_S)
    assert res.returncode == 0, res.stderr[-4000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    # the non-editable copy shadows any editable install of a checkout
    assert _inside(out["file"], site_dir), out["file"]
    assert not _inside(out["file"], ROOT), out["file"]
    assert _inside(out["bundled_dir"], site_dir)
    assert out["name"] == "6D2"
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert out["version"] == version
    # an installed copy is not a git checkout
    assert out["provenance"] == {"jaxgrasp_version": version, "git_commit": None, "git_dirty": None}
    pkg = site_dir / "jaxgrasp"
    assert (pkg / "py.typed").is_file()
    for name in ("3D1", "3D2", "6D1", "6D2"):
        assert (pkg / "scenarios" / f"{name}.toml").read_bytes() == (
            ROOT / "jaxgrasp" / "scenarios" / f"{name}.toml").read_bytes()


@pytest.mark.slow
def test_solve_runs_from_a_temporary_folder(installed):
    python, site_dir, work, env = installed
    out = work / "out.json"
    res = subprocess.run(
        [str(python), "-m", "jaxgrasp.solve", "3D1", "--solver", "casadi", "--json", str(out.name)],
        cwd=work, capture_output=True, text=True, env=env, timeout=SOLVE_TIMEOUT_S,
    )
    rec = json.loads(out.read_text())
    # IPOPT solves the untightened problem: converged and certified (exit 0), or converged on
    # the fine grid but not certified between its instants (converged_sampled, exit 1)
    assert rec["status"] in ("converged", "converged_sampled"), f"{res.stdout[-3000:]}\n{res.stderr[-4000:]}"
    assert res.returncode == (0 if rec["status"] == "converged" else 1), res.stderr[-4000:]
    assert (rec["status"] == "converged") == rec["certificate"]["certified"]
    assert rec["solver"] == "casadi" and rec["scenario"] == "3D1"
    # the scenario file came from the installed package
    assert _inside(rec["source"], site_dir), rec["source"]


# ---------------------------------------------------------------------------------------
# Provenance of the imported copy (here: this checkout)
# ---------------------------------------------------------------------------------------

def _git_here(*args: str) -> str | None:
    try:
        res = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                             timeout=30)
    except OSError:
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def test_provenance_of_the_checkout():
    import jaxgrasp
    # the module (the attribute jaxgrasp.runtime.provenance is the function of that name)
    prov = importlib.import_module("jaxgrasp.runtime.provenance")

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert jaxgrasp.__version__ == version
    rec = jaxgrasp.provenance()
    assert set(rec) == {"jaxgrasp_version", "git_commit", "git_dirty"}
    assert rec["jaxgrasp_version"] == version
    head = _git_here("rev-parse", "HEAD")
    if head is None or prov.PACKAGE_DIR != ROOT / "jaxgrasp":
        pytest.skip("not run from a git checkout of the project")
    assert rec["git_commit"] == head
    status = _git_here("status", "--porcelain", "--untracked-files=no")
    assert rec["git_dirty"] is (status != "")
    json.dumps(rec)  # goes into every result file as is


def test_provenance_never_fails_without_git(monkeypatch):
    prov = importlib.import_module("jaxgrasp.runtime.provenance")

    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(prov.subprocess, "run", no_git)
    rec = prov.provenance()
    assert rec["git_commit"] is None and rec["git_dirty"] is None
    assert rec["jaxgrasp_version"] == prov.package_version()
