"""``python -m jaxgrasp.rollout``: the command line of :mod:`jaxgrasp.sim` (see
:mod:`jaxgrasp.sim.cli`), and the rollout names under their old home.

Importing this module needs no MuJoCo: the names (``rollout``, ``RolloutConfig``,
``as_plan``, ...) are looked up in :mod:`jaxgrasp.sim` on first use, and the command line
without the ``[sim]`` extra exits 2 with a one-line error naming it.
"""

from __future__ import annotations

import sys

from jaxgrasp.extras import MissingExtra


def main(argv: list[str] | None = None) -> int:
    """:func:`jaxgrasp.sim.cli.main`, or exit code 2 and one line when MuJoCo is missing."""
    try:
        from jaxgrasp.sim.cli import main as sim_main
    except MissingExtra as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return sim_main(argv)


def __getattr__(name: str):
    """The public names of :mod:`jaxgrasp.sim` (imported on first use)."""
    import jaxgrasp.sim as sim

    if name in sim.__all__:
        return getattr(sim, name)
    raise AttributeError(f"module 'jaxgrasp.rollout' has no attribute {name!r}")


if __name__ == "__main__":
    sys.exit(main())
