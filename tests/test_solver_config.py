"""SolverConfig's surface: at most twelve user knobs, the rest marked as internal tuning, and
the static fields exactly the program choices its docstring names."""

import dataclasses

from jaxgrasp.nlp import SolverConfig


def test_user_knobs_are_few_and_named_in_the_docstring():
    fields = dataclasses.fields(SolverConfig)
    knobs = [f.name for f in fields if not f.metadata.get("tuning")]
    tuning = [f.name for f in fields if f.metadata.get("tuning")]
    assert len(knobs) <= 12
    doc = SolverConfig.__doc__
    for name in knobs + tuning:
        assert f"``{name}``" in doc, name


def test_static_fields_are_the_program_choices():
    static = {f.name for f in dataclasses.fields(SolverConfig) if f.metadata.get("static")}
    assert static == {"second_order", "linear_solver", "reg_update", "verbose"}
    assert "four program choices are static" in SolverConfig.__doc__
