"""``python -m jaxgrasp.generate``: the command line of :mod:`jaxgrasp.model.generate`."""

from __future__ import annotations

from pathlib import Path

from jaxgrasp.cli import common
from jaxgrasp.model.generate import (
    DEFAULT_SEED,
    KINDS,
    random_scenario,
    split_half,
    write_scenario,
)


def main(argv: list[str] | None = None) -> int:
    """Write ``--n`` random scenarios as TOML files into ``--out``; returns the exit code."""
    ap = common.parser("generate", "Write random scenarios as TOML files (each printed with its split).")
    ap.add_argument("--n", type=int, default=24, help="how many (default 24)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"stream (default {DEFAULT_SEED})")
    ap.add_argument("--kind", default="mixed", choices=("mixed",) + KINDS)
    ap.add_argument("--out", type=Path, required=True, help="folder for the .toml files")
    a = ap.parse_args(argv)
    common.setup_logging()
    try:
        if a.n < 0:
            raise ValueError(f"--n = {a.n}: must be >= 0")
        if a.seed < 0:
            raise ValueError(f"--seed = {a.seed}: must be >= 0")
        common.check_folder(a.out)
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    for i in range(a.n):
        scn = random_scenario(a.seed, i, a.kind)
        try:
            path = write_scenario(scn, a.out / f"{scn.name}.toml")
        except OSError as exc:
            return common.cannot_write(a.out / f"{scn.name}.toml", exc)
        print(path, split_half(i))
    return common.OK
