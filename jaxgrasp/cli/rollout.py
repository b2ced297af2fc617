"""Simulate a planned motion: two simulated UR10e arms carry the box by friction.

    python -m jaxgrasp.rollout SCENARIO.toml --plan PLAN.json [--mu-true X] [--mass M]
        [--com-offset EX EY] [--backend c|mjx] [--json OUT.json] [--plot OUT.png]
        [--video OUT.mp4] [--force]

The plan (the JSON of ``python -m jaxgrasp.solve --json``) runs in the simulated cell
under the paper's admittance control: a 3 s squeeze-up, the motion, 0.5 s of hold. The
plan must record status ``converged`` and the scenario's name; ``--force`` runs any other
plan with a warning. Printed metrics (``--json`` writes them all):

- slip_max_mm: largest tangential slip of the box on a pad after the support's release
  (MuJoCo's soft friction gives a mu-independent floor of 0.1-0.4 mm over a campaign motion);
- rot_slip_max_deg: largest rotation of the box relative to a pad about its normal;
- track_err_max_mm: largest distance of the box centre from its planned position;
- eps_{l,r}_{max,med}: normal-force accuracy indices (eqs. 36-38), sensed vs model;
- slip_started_s: first time the slip passes 1 mm or the rotation 1 deg (None if never);
- dropped / dropped_s: whether and when the box came 50 mm from the plan (then the slip
  figures only measure the fall).

Exit code 0 on a finished rollout, 2 for bad input or a missing ``[sim]`` extra.
"""

from __future__ import annotations

import argparse
import math
import sys

from jaxgrasp.cli import common


def _parser() -> argparse.ArgumentParser:
    ap = common.parser("rollout", __doc__)
    common.add_scenario(ap)
    ap.add_argument("--plan", required=True, help="plan JSON from python -m jaxgrasp.solve --json")
    ap.add_argument("--mu-true", type=float, default=None, help="true friction (default: scenario mu)")
    ap.add_argument("--mass", type=float, default=None, help="true box mass, kg")
    ap.add_argument("--com-offset", type=float, nargs=2, default=None, help="true [e_x, e_y], m")
    ap.add_argument("--backend", choices=("c", "mjx"), default="c")
    ap.add_argument("--json", dest="json_out", default=None, help="write the metrics as JSON")
    ap.add_argument("--plot", default=None, help="write the slip and force plots (PNG)")
    ap.add_argument("--video", default=None, help="write a video of the rollout (MP4; C back end)")
    ap.add_argument("--force", action="store_true",
                    help="run a plan whose recorded status is not converged or that was made for "
                         "another scenario (with a warning)")
    return ap


def _inputs(args: argparse.Namespace):
    """(scenario, plan, the plan's mismatches with the scenario); raises on bad input."""
    from jaxgrasp.sim.plan import as_plan, plan_mismatches, read_plan_json

    common.check_writable(args.json_out, args.plot, args.video)
    scn = common.load(args.scenario)
    rec = read_plan_json(args.plan)
    bad = plan_mismatches(rec, scn)
    if bad and not args.force:
        raise ValueError(f"{args.plan}: {'; '.join(bad)} (--force runs it anyway)")
    try:
        plan = as_plan(rec)
    except ValueError as exc:
        raise ValueError(f"{args.plan}: {exc}") from None
    if args.mu_true is not None and not (math.isfinite(args.mu_true) and args.mu_true > 0):
        raise ValueError(f"--mu-true {args.mu_true}: must be a finite number > 0")
    if args.mass is not None and not (math.isfinite(args.mass) and args.mass > 0):
        raise ValueError(f"--mass {args.mass}: must be a finite number > 0")
    if args.com_offset is not None and not all(math.isfinite(v) for v in args.com_offset):
        raise ValueError(f"--com-offset {args.com_offset}: must be finite")
    return scn, plan, bad


def _bar(k: int, n: int) -> None:
    fill = int(30 * k / n)
    sys.stderr.write(f"\r[{'#' * fill}{'.' * (30 - fill)}] {k}/{n} control periods")
    sys.stderr.write("\n" if k == n else "")
    sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    """The command line above; returns the exit code."""
    args = _parser().parse_args(argv)
    common.setup_logging()
    try:   # the [sim] extra first: without MuJoCo, one line naming it
        from jaxgrasp.sim.backend_c import rollout
        from jaxgrasp.sim.backend_mjx import rollout_mjx

        scn, plan, bad = _inputs(args)
    except common.INPUT_ERRORS as exc:
        return common.bad_input(exc)
    if bad:
        print(f"warning: {args.plan}: {'; '.join(bad)}; running it (--force)", file=sys.stderr)
    kw = {"mass": args.mass, "com_offset": args.com_offset}
    if args.backend == "c":
        res = rollout(scn, plan, args.mu_true, keep_qpos=bool(args.video), progress=_bar, **kw)
    else:
        res = rollout_mjx(scn, plan, args.mu_true, **kw)
    m = res.metrics
    rec = {"scenario": scn.name, "backend": res.backend, "mu_true": res.mu_true,
           "mu_plan": float(scn.mu), "mu_star": float(scn.mu_star), "t_e": float(res.plan.t_e),
           "wall_s": res.wall_s, **m}
    for k in ("slip_max_mm", "rot_slip_max_deg", "track_err_max_mm", "eps_l_max", "eps_l_med",
              "eps_r_max", "eps_r_med", "slip_started_s", "dropped", "dropped_s"):
        print(f"  {k:<20s} {m[k]}")
    print(f"  simulated {float(res.ref.t[-1] - res.ref.t[0]):.2f} s in {res.wall_s:.2f} s ({res.backend})")
    if args.json_out and not common.write_json(args.json_out, rec):
        return common.BAD_INPUT
    if args.plot:
        from jaxgrasp.sim.plots import plot_rollout

        try:
            plot_rollout(res, args.plot)
        except OSError as exc:
            return common.cannot_write(args.plot, exc)
    if args.video:
        from jaxgrasp.sim.render import render_video

        if res.qpos is None:
            print("warning: --video needs the C back end (--backend c); no video written", file=sys.stderr)
        else:
            ok, msg = render_video(res, args.video)
            print(msg, file=sys.stderr if not ok else sys.stdout)
    return common.OK


__all__ = ["main"]
