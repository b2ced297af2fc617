"""The documentation: every example script runs, every guide shows its example and output,
the public names are on the API page, and the site builds in strict mode (when the
``[docs]`` extra is installed; skipped cleanly otherwise)."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import jaxgrasp

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
SLOW = {"gradients", "pathopt", "rollout", "robust", "sweep", "front"}
"""Examples that take a minute or more on two cores (several compiled programs or a rollout)."""
NEEDS = {"rollout": "mujoco"}
"""Examples that need an optional dependency (the ``[sim]`` extra)."""
TIMEOUT = 900
"""s, per example: generous for a loaded machine; on two quiet cores each takes well under a minute
or two."""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("MPLBACKEND", "Agg")
    env["NO_MKDOCS_2_WARNING"] = "1"
    return env


def _param(path: Path):
    marks = [pytest.mark.slow] if path.stem in SLOW else []
    need = NEEDS.get(path.stem)
    if need and importlib.util.find_spec(need) is None:
        marks.append(pytest.mark.skip(reason=f"needs {need} (pip install 'jaxgrasp[sim]')"))
    return pytest.param(path, id=path.stem, marks=marks)


@pytest.mark.slow
@pytest.mark.parametrize("script", [_param(p) for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=_env(), capture_output=True,
                          text=True, timeout=TIMEOUT)
    assert done.returncode == 0, f"{script.name} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    assert done.stdout.strip(), f"{script.name} printed nothing"


def _pages() -> dict[Path, str]:
    return {p: p.read_text() for p in DOCS.rglob("*.md") if "_hooks" not in p.parts}


def test_every_example_is_on_a_page_with_its_output():
    """A guide includes its script (snippets: the page shows the file that the test runs) and the
    output recorded from it; every recorded output belongs to a script."""
    text = "\n".join(_pages().values())
    for script in EXAMPLES:
        assert f'--8<-- "examples/{script.name}"' in text, f"no page includes examples/{script.name}"
        out = ROOT / "examples" / "output" / f"{script.stem}.txt"
        assert out.is_file(), f"examples/output/{script.stem}.txt is missing (run the script and record it)"
        assert f'--8<-- "examples/output/{script.stem}.txt"' in text, f"no page shows {out.name}"
    for out in (ROOT / "examples" / "output").glob("*.txt"):
        assert (ROOT / "examples" / f"{out.stem}.py").is_file(), f"{out.name} has no script"


def test_public_names_are_on_the_api_page():
    api = (DOCS / "api" / "index.md").read_text()
    for name in jaxgrasp.__all__:
        assert f"jaxgrasp.{name}" in api, f"jaxgrasp.{name} is not on docs/api/index.md"
        assert re.search(rf"^\s+- {re.escape(name)}$", api, re.M), f"{name} is not rendered by ::: jaxgrasp"


def test_every_nav_page_exists_and_every_page_is_in_the_nav():
    nav = set(re.findall(r":\s*([\w/.-]+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.M))
    pages = {str(p.relative_to(DOCS)) for p in _pages()}
    assert nav <= pages, f"in the nav but missing: {sorted(nav - pages)}"
    assert pages <= nav, f"pages outside the nav: {sorted(pages - nav)}"


def test_cli_reference_covers_every_command():
    sys.path.insert(0, str(DOCS / "_hooks"))
    try:
        import cli as hooks
    finally:
        sys.path.pop(0)
    names = hooks.commands()
    assert {"solve", "sweep", "campaign", "rollout", "bound", "front", "path", "pathopt"} <= set(names)
    text = hooks.help_text("solve")
    assert "usage:" in text and "--variant" in text


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None,
                    reason="the [docs] extra is not installed (pip install -e '.[docs]')")
@pytest.mark.slow
def test_site_builds_strict(tmp_path):
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stderr[-5000:]}"
    api = (site / "api" / "index.html").read_text()
    for name in jaxgrasp.__all__:
        assert f'id="jaxgrasp.{name}"' in api, f"jaxgrasp.{name} has no entry on the rendered API page"
    cli = (site / "cli.html").read_text()
    assert "usage: python -m jaxgrasp.solve" in cli and "<!-- cli-reference -->" not in cli
    for page in site.rglob("*.html"):
        html = page.read_text()
        assert not re.search(r'<(?:script|img|iframe)[^>]+src="(?:https?:)?//', html), f"{page.name} loads a script or image from the web"
        assert not re.search(r'<link[^>]+href="(?:https?:)?//', html), f"{page.name} loads a stylesheet or font from the web"
