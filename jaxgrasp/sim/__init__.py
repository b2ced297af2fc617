"""The simulated dual-UR10e cell: C MuJoCo and MJX rollouts of a plan (needs ``[sim]``).

A plan (:mod:`~jaxgrasp.sim.plan`) runs in the cell of :mod:`~jaxgrasp.sim.scene` under
the admittance control of :mod:`~jaxgrasp.sim.admittance`, following the
:mod:`~jaxgrasp.sim.reference` sampled for the phases of :mod:`~jaxgrasp.sim.config`.
Both back ends (:mod:`~jaxgrasp.sim.backend_c`, a Python loop; :mod:`~jaxgrasp.sim.backend_mjx`,
one ``lax.scan``, vmappable over worlds) run the same control period
(:mod:`~jaxgrasp.sim.period`) and record :class:`~jaxgrasp.sim.records.Records`, from which
:mod:`~jaxgrasp.sim.metrics` computes the slip, tracking and force-accuracy metrics.
:mod:`~jaxgrasp.sim.plots` and :mod:`~jaxgrasp.sim.render` draw them;
:mod:`~jaxgrasp.cli.rollout` is ``python -m jaxgrasp.rollout``.
"""

from jaxgrasp.runtime.extras import require as _require

_require("mujoco", "sim", "jaxgrasp.sim (the simulated cell)")

from jaxgrasp.sim.admittance import AdmittanceGains, AdmittanceState, ControlReference, Robots  # noqa: E402
from jaxgrasp.sim.backend_c import rollout  # noqa: E402
from jaxgrasp.sim.backend_mjx import (  # noqa: E402
    batch_metrics_fn,
    make_rollout_mjx,
    mjx_setup,
    rollout_mjx,
    rollout_mjx_batch,
)
from jaxgrasp.sim.config import RolloutConfig  # noqa: E402
from jaxgrasp.sim.metrics import (  # noqa: E402
    Metrics,
    local_forces,
    metrics,
    metrics_to_json,
    pad_poses_fk,
    slip_series,
)
from jaxgrasp.sim.plan import Plan, as_plan, plan_mismatches, read_plan_json, static_plan  # noqa: E402
from jaxgrasp.sim.plots import plot_rollout  # noqa: E402
from jaxgrasp.sim.records import Records, RolloutResult  # noqa: E402
from jaxgrasp.sim.reference import Reference, reference, start_joints  # noqa: E402
from jaxgrasp.sim.render import render_video  # noqa: E402
from jaxgrasp.sim.scene import SceneConfig  # noqa: E402

__all__ = [
    "AdmittanceGains",
    "AdmittanceState",
    "ControlReference",
    "Robots",
    "SceneConfig",
    "Plan",
    "as_plan",
    "read_plan_json",
    "plan_mismatches",
    "static_plan",
    "RolloutConfig",
    "Reference",
    "Records",
    "RolloutResult",
    "Metrics",
    "reference",
    "start_joints",
    "pad_poses_fk",
    "slip_series",
    "local_forces",
    "metrics",
    "metrics_to_json",
    "rollout",
    "mjx_setup",
    "make_rollout_mjx",
    "rollout_mjx",
    "rollout_mjx_batch",
    "batch_metrics_fn",
    "plot_rollout",
    "render_video",
]
