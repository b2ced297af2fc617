"""The shape every command line shares (jaxgrasp.cli.common): bad input is one ``error:``
line on stderr and exit 2, before anything is solved; JSON is written guarded, NaN as null;
the package's log records reach stderr. Each case runs ``main(argv)`` in-process."""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import logging
import math

import pytest

from jaxgrasp.cli import common
from jaxgrasp.model.scenario import bundled_path

MISSING = "no_such_scenario.toml"

# every command with a scenario it cannot load
BAD_SCENARIO = {
    "solve": [MISSING],
    "sweep": [f"scenario={MISSING}", "mu=0.5"],
    "campaign": ["--scenarios", MISSING, "--no-rollout", "--no-crosscheck"],
    "rollout": [MISSING, "--plan", "plan.json"],
    "bound": [MISSING],
    "front": [MISSING],
    "pathopt": [MISSING],
    "path": ["fit", MISSING, "--out", "fitted.toml"],
    "reference": ["--scenarios", MISSING],
}

# every command that writes a file, pointed under a file (/dev/null is not a folder)
UNWRITABLE = {
    "solve": ["3D1", "--json", "/dev/null/plan.json"],
    "sweep": ["scenario=3D1", "mu=0.5", "--out", "/dev/null/sweep"],
    "campaign": ["--scenarios", "3D1", "--out", "/dev/null/campaign"],
    "rollout": ["3D1", "--plan", "plan.json", "--json", "/dev/null/ro.json"],
    "bound": ["3D1", "--json", "/dev/null/bound.json"],
    "front": ["3D1", "--json", "/dev/null/front.json"],
    "pathopt": ["3D1", "--out", "/dev/null/pathopt"],
    "reference": ["--scenarios", "3D1", "--out", "/dev/null/ref.json"],
    "generate": ["--n", "1", "--out", "/dev/null/generated"],
}


def run(command: str, argv: list[str]) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``jaxgrasp.cli.<command>.main(argv)``."""
    main = importlib.import_module(f"jaxgrasp.cli.{command}").main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as exc:
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


@pytest.fixture
def no_solve(monkeypatch):
    """Any NLP solve fails the test: the cases here must stop before one."""
    from jaxgrasp.planning import planner

    def forbidden(*a, **k):
        raise AssertionError("a plan was solved")

    monkeypatch.setattr(planner, "timed_solve", forbidden)


@pytest.mark.parametrize("command", sorted(BAD_SCENARIO))
def test_a_bad_scenario_is_one_error_line_and_exit_2(command, tmp_path, monkeypatch, no_solve):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run(command, BAD_SCENARIO[command])
    assert rc == common.BAD_INPUT
    assert MISSING in one_error_line(err)


@pytest.mark.parametrize("command", sorted(UNWRITABLE))
def test_an_unwritable_output_is_one_error_line_and_exit_2(command, tmp_path, monkeypatch, no_solve):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "plan.json").write_text("{}")
    rc, _, err = run(command, UNWRITABLE[command])
    assert rc == common.BAD_INPUT
    assert "/dev/null" in one_error_line(err) and "cannot write" in err


def _unreachable(tmp_path):
    text = bundled_path("3D1").read_text().replace("xyz = [-0.75, 0.0, 0.0]", "xyz = [-5.0, 0.0, 0.0]")
    assert "-5.0" in text
    f = tmp_path / "far.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("command", ["front", "solve", "bound", "pathopt", "rollout"])
def test_an_unreachable_path_is_one_error_line_without_traceback(command, tmp_path, monkeypatch, no_solve):
    monkeypatch.chdir(tmp_path)
    argv = [str(_unreachable(tmp_path))] + (["--plan", "plan.json"] if command == "rollout" else [])
    rc, _, err = run(command, argv)
    assert rc == common.BAD_INPUT and "Traceback" not in err
    assert "far.toml" in one_error_line(err)


def test_a_usage_error_is_one_error_line():
    rc, _, err = run("solve", ["3D1", "--N", "many"])
    assert rc == common.BAD_INPUT
    assert "--N" in one_error_line(err) and "--help" in err


def test_the_sweep_help_lists_its_keys():
    rc, out, _ = run("sweep", ["--help"])
    assert rc == 0 and "valid keys:" in out and "com_offset.0" in out and "solver_options" in out


def test_the_sweep_takes_its_options_anywhere(tmp_path):
    from jaxgrasp.studies.sweep.grammar import parse_args

    cfg = parse_args(["mu=0.4:0.6:3", "--out", str(tmp_path), "variant=both", "--overwrite", "N=20"])
    assert cfg.out == tmp_path and cfg.overwrite and cfg.N == 20 and cfg.variants == ("const", "vary")
    assert len(cfg.values["mu"]) == 3


def test_write_json_writes_nan_as_null_and_refuses_an_unwritable_path(tmp_path, capsys):
    import numpy as np

    out = tmp_path / "a" / "b.json"
    assert common.write_json(out, {"x": math.nan, "y": [1.0, math.inf], "z": np.float32(2.0),
                                   "w": np.array([np.nan, 3.0])})
    assert json.loads(out.read_text()) == {"x": None, "y": [1.0, None], "z": 2.0, "w": [None, 3.0]}
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert not common.write_json(blocker / "c.json", {"x": 1})
    assert "cannot write" in one_error_line(capsys.readouterr().err)


def test_the_package_log_reaches_stderr():
    common.setup_logging()
    common.setup_logging()                       # once: no second handler
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        logging.getLogger("jaxgrasp.planning.compiled").info("compiling the test program")
    assert err.getvalue() == "jaxgrasp.planning.compiled: compiling the test program\n"


def test_the_ik_choice_stays_off_the_screen():
    common.setup_logging()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        logging.getLogger("jaxgrasp.model.arms").info("3D1: IK left: branch 2")
        logging.getLogger("jaxgrasp.model.arms").warning("a warning")
    assert err.getvalue() == "jaxgrasp.model.arms: a warning\n"


def test_exit_process_keeps_the_exit_code_the_output_and_the_atexit_handlers(tmp_path):
    """``exit_process`` (the end of ``python -m jaxgrasp.solve``) skips only the teardown:
    the exit code, the buffered output, a finishing thread's work and an atexit handler's
    file all survive it."""
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent(f"""
        import atexit, threading, time, sys
        from jaxgrasp.cli.common import exit_process
        atexit.register(lambda: open({str(tmp_path / "atexit.txt")!r}, "w").write("ran"))
        threading.Thread(target=lambda: (time.sleep(0.2), open({str(tmp_path / "thread.txt")!r}, "w").write("done"))).start()
        sys.stdout.write("buffered, no newline")
        exit_process(3)
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert p.returncode == 3 and p.stdout == "buffered, no newline", (p.returncode, p.stdout, p.stderr)
    assert (tmp_path / "atexit.txt").read_text() == "ran"
    assert (tmp_path / "thread.txt").read_text() == "done"
