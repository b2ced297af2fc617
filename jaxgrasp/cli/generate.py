"""``python -m jaxgrasp.generate``: the command line of :mod:`jaxgrasp.model.generate`."""

from __future__ import annotations

from pathlib import Path
from jaxgrasp.model.generate import DEFAULT_SEED, KINDS, random_scenario, split_half, write_scenario


def main(argv=None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description="Write random scenarios as TOML files.")
    ap.add_argument("--n", type=int, default=24)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--kind", default="mixed", choices=("mixed",) + KINDS)
    ap.add_argument("--out", type=Path, required=True, help="folder for the .toml files")
    a = ap.parse_args(argv)
    for i in range(a.n):
        scn = random_scenario(a.seed, i, a.kind)
        print(write_scenario(scn, a.out / f"{scn.name}.toml"), split_half(i))
