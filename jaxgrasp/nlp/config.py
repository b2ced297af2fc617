"""The solver's status codes, its user configuration and its fixed tuning constants.

Residuals and tolerances refer to the problem as scaled by its builder (jaxgrasp.ocp.problem:
constraints in units of their reference values, the objective divided by its reference).
Timings and step counts behind the constants are in ``benchmarks/results/`` (the files
named beside each one).
"""

from __future__ import annotations

import dataclasses
import enum

import jax


class Status(enum.IntEnum):
    """Solver outcome; ``Status(code).message`` explains it."""

    CONVERGED = 0
    MAX_ITERATIONS = 1
    INFEASIBLE = 2
    NONFINITE = 3

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @property
    def label(self) -> str:
        return self.name.lower()


_MESSAGES = {
    Status.CONVERGED: "converged: KKT residuals below tolerance (or, stationarity within 100x of it, for acceptable_iter outer iterations in a row)",
    Status.MAX_ITERATIONS: "stopped: maximum number of outer iterations reached",
    Status.INFEASIBLE: "infeasible: penalty at its maximum and constraint violation stalled",
    Status.NONFINITE: "failed: non-finite values in the iterates or derivatives",
}


def _static(default):
    return dataclasses.field(default=default, metadata=dict(static=True))


def _tuning(default):
    """An internal tuning field: measured defaults a user need not set (each says why)."""
    return dataclasses.field(default=default, metadata=dict(tuning=True))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """What a user of :func:`jaxgrasp.nlp.solve_nlp` may set.

    The user's knobs: the tolerances ``tol_primal``, ``tol_dual``, ``tol_compl``; the
    iteration limits ``max_outer``, ``max_inner``; the Newton step's ``model_passes``,
    ``factor_attempts``, ``factor_growth``; and the program's choices ``second_order``,
    ``linear_solver``, ``reg_update``, ``verbose``. The other fields are internal tuning
    (``acceptable_iter``, ``rho0``, ``pbm_first``, ``pbm_rho0``, ``pbm_z0``, ``pbm_budget``,
    ``floor_drop``, ``pbm_retry_rho0``: field metadata ``tuning``), each documented with the
    reason for its default; the fixed tuning is in the module constants.

    The four program choices are static (they select a compiled program); every other field
    is a traced leaf: changing it, or giving it per problem in a batch, does not recompile.
    """

    tol_primal: float | jax.Array = 1e-8
    """Convergence: max |eq| and max(ineq, 0) (scaled constraints)."""
    tol_dual: float | jax.Array = 1e-6
    """Convergence: max |grad of the Lagrangian| over the free variables, scaled as IPOPT's s_d."""
    tol_compl: float | jax.Array = 1e-7
    """Convergence: max |min(-ineq, z)| over the inequality rows and their multipliers z."""
    max_outer: int | jax.Array = 80
    """Outer (multiplier) iterations of one phase before MAX_ITERATIONS."""
    max_inner: int | jax.Array = 100
    """Newton steps per outer iteration."""
    acceptable_iter: int | jax.Array = _tuning(15)
    """Consecutive outer iterations at an acceptable point (feasible and complementary to
    tolerance, stationary within ``ACCEPT_DUAL_FACTOR`` tol_dual) that end the solve as
    converged, as IPOPT's option of that name; 0: never. At a large penalty the rounding of
    rho g can hold the Lagrangian's gradient above tol_dual while the multiplier updates only
    wander, until max_outer fails the phase (benchmarks/results/solver_suite.md)."""
    rho0: float | jax.Array = _tuning(10.0)
    """Initial penalty of the PHR phase (overridden by ``solve_nlp``'s ``rho0`` argument)."""
    pbm_first: bool | jax.Array = _tuning(True)
    """Start with the penalty/barrier multiplier (PBM) phase and fall back to PHR when it
    fails; False: PHR alone (thousands of Newton steps on the campaign problems, against
    ~70: benchmarks/results/solver_suite_tuning.md)."""
    pbm_rho0: float | jax.Array = _tuning(1000.0)
    """Initial penalty of the PBM phase."""
    pbm_z0: float | jax.Array = _tuning(0.5)
    """Initial multiplier of every inequality row in the PBM phase (> 0): 1.0 failed a PBM
    phase in a mu scan of 3D1 vary, 0.1-0.2 reached a worse local optimum of 3D1 const at N = 20."""
    pbm_budget: int | jax.Array = _tuning(400)
    """Newton steps a PBM phase may take before it counts as failed."""
    model_passes: int | jax.Array = 2
    """Active-set passes on the piecewise model per Newton step (>= 1): each pass is one
    factorisation and segment search. Traced (a while-loop bound): a batch may set it
    without recompiling. Under vmap every lane pays the passes of the lane that makes most,
    so a batch's step costs all of them: 1 is the faster for batches on a CPU, 2 alone and
    for batches on a GPU (benchmarks/results/gpu_runs.md; one problem: benchmarks/solver_vs_casadi.py)."""
    factor_attempts: int | jax.Array = 0
    """Factorisations a Newton step may try (the Levenberg shift times ``factor_growth``
    after each that fails) before the step counts as rejected and the next step starts from
    the grown shift; 0: until one factorises or the shift passes REG_MAX. Under vmap a step's retries run
    while any lane still fails, so in a large batch nearly every step pays the longest
    retry sequence of its lanes (up to nine after a shift that had shrunk to REG_MIN): a
    bound lets a lane spread its retries over its own steps, for more Newton steps. On a CPU,
    where a factorisation is cheap, no faster (slower in lockstep); on a GPU 1 try at growth
    100 is the faster, and the sweep's GPU batches use it (benchmarks/results/gpu_runs.md).
    Traced: a batch may set it without recompiling."""
    factor_growth: float | jax.Array = 10.0
    """Factor on the Levenberg shift after a factorisation that failed (> 1)."""
    floor_drop: bool | jax.Array = _tuning(True)
    """Lower the penalty (by RHO_GROWTH, down to RHO_DROP_MIN) at the rounding floor: an outer
    iteration at a feasible, complementary point whose inner solve stops with no decrease of L_A
    above rounding while its gradient is above tolerance: there the rounding of rho * c, not the
    multipliers, holds stationarity up, and without the drop such problems ran both phases to
    max_outer (benchmarks/results/floor_drop_default.md). Traced."""
    pbm_retry_rho0: float | jax.Array = _tuning(100.0)
    """A failed PBM phase is tried once more from the initial point with this penalty before
    the PHR fallback (<= 0: straight to PHR); the failures seen were fragile to any setting
    (benchmarks/results/solver_suite_tuning.md, retry off)."""
    second_order: bool | None = _static(None)
    """False: Gauss-Newton in the constraints (only the cost's Hessian is formed, no
    second-order pass over the stage functions); True: exact curvature. None: True in
    ``solve_nlp``; the planner picks False (fewer Newton steps on the reduced form, and the
    only one that compiles in reasonable time on the full one:
    benchmarks/results/solver_vs_casadi_full.md). Static: it changes the program."""
    linear_solver: str = _static("sequential")
    """The Newton system's block-tridiagonal solve: "sequential" (block Cholesky sweep, K
    dependent steps: the fastest on a CPU) or "cyclic" (block cyclic reduction, log2 K
    levels of batched blocks, ~2x the arithmetic: for large batches on a GPU,
    benchmarks/solver_throughput.py) or "cyclic-unrolled" (the same, its 8x8 blocks
    factorised by elementwise operations instead of batched library calls:
    :mod:`jaxgrasp.nlp.smallchol`: the fastest on a GPU, no faster on a CPU;
    benchmarks/results/gpu_runs.md). Static: it changes the program."""
    reg_update: str | None = _static(None)
    """How the Levenberg shift follows the ratio r of actual to predicted decrease:
    "classic" (divided by REG_SHRINK when r > 0.75, times REG_GROW when r < 0.25) or
    "nielsen" (after an accepted step with r > 0.5 multiplied by Nielsen's
    max(1/3, 1 - (2r - 1)^3); times REG_GROW when r < 0.25 and REG_GROW_WORSE when the
    step raised L_A). None: "classic" in ``solve_nlp``; the planner picks "nielsen" for the
    full form (fewer Newton steps on the held-out suite's tuning half there, none fewer on
    the reduced form: benchmarks/results/reg_update_tuning.md). Static."""
    verbose: int = _static(0)
    """1: one line per outer iteration, 2: also per Newton step (jax.debug.print). Static."""

    def __post_init__(self):
        # the static choices, checked where the config is made (not deep inside a trace)
        if self.linear_solver not in ("sequential", "cyclic", "cyclic-unrolled"):
            raise ValueError(f"SolverConfig.linear_solver = {self.linear_solver!r}: "
                             "expected 'sequential', 'cyclic' or 'cyclic-unrolled'")
        if self.reg_update not in (None, "classic", "nielsen"):
            raise ValueError(f"SolverConfig.reg_update = {self.reg_update!r}: expected None, 'classic' or 'nielsen'")
        if isinstance(self.model_passes, (int, float)) and not self.model_passes >= 1:
            raise ValueError(f"SolverConfig.model_passes = {self.model_passes!r}: expected an integer >= 1")
        if isinstance(self.factor_attempts, (int, float)) and not self.factor_attempts >= 0:
            raise ValueError(f"SolverConfig.factor_attempts = {self.factor_attempts!r}: expected an integer >= 0")
        if isinstance(self.factor_growth, (int, float)) and not self.factor_growth > 1:
            raise ValueError(f"SolverConfig.factor_growth = {self.factor_growth!r}: expected a number > 1")

    @classmethod
    def from_overrides(cls, text: str, base: "SolverConfig | None" = None) -> "SolverConfig":
        """``base`` (default: the defaults) with the fields of ``text`` ("name=value,name=value")
        set, each value read in the type of the field's default (strings for the static choices)."""
        base = cls() if base is None else base
        names = {f.name for f in dataclasses.fields(cls)}
        out = {}
        for kv in (t.strip() for t in text.split(",") if t.strip()):
            k, sep, v = kv.partition("=")
            k, v = k.strip(), v.strip()
            if not sep or k not in names:
                raise ValueError(f"solver option {kv!r}: expected name=value with name one of {sorted(names)}")
            default = getattr(base, k)
            if v.lower() in ("true", "false"):
                out[k] = v.lower() == "true"
            elif v.lower() == "none":
                out[k] = None
            elif default is None or isinstance(default, str):
                out[k] = v
            else:
                try:
                    out[k] = type(default)(float(v))
                except ValueError:
                    raise ValueError(f"solver option {k}={v!r}: expected a number") from None
        return dataclasses.replace(base, **out)


# --- outer loop (augmented Lagrangian, ALGENCAN-style safeguards) ----------------------

S_MAX = 100.0
"""Stationarity is tested as dual <= tol_dual max(S_MAX, mean |multiplier|) / S_MAX (IPOPT's s_d)."""
ACCEPT_DUAL_FACTOR = 100.0
"""An acceptable point's stationarity may be this factor above tol_dual (IPOPT's
acceptable_tol 1e-6 over its tol 1e-8); primal feasibility and complementarity are held to
their tolerances."""
RHO_MAX = 1e9
"""Largest penalty; reaching it with stalled infeasibility is INFEASIBLE (a stationary point
of the infeasibility)."""
RHO_DROP_MIN = 1e3
"""Smallest penalty that ``SolverConfig.floor_drop`` lowers rho to (the PBM phase's default start pbm_rho0)."""
RHO_GROWTH = 10.0
"""Penalty growth factor when the infeasibility did not fall enough (ALGENCAN's default)."""
FEAS_DECREASE = 0.25
"""Relative decrease of the infeasibility per outer iteration that keeps the penalty (ALGENCAN)."""
LAM_MAX = 1e12
"""Multiplier safeguard bound (ALGENCAN): keeps a diverging phase finite."""
INNER_TOL0 = 1e-2
"""Inner gradient tolerance of the first PHR outer iteration (coarse: far from the solution)."""
PBM_INNER_TOL0 = 0.1
"""Inner gradient tolerance of the first PBM outer iteration."""
INNER_TOL_FACTOR = 0.3
"""Factor on the inner tolerance after each settled inner solve (down to 0.1 tol_dual)."""
PBM_Z_RATIO = 0.2
"""PBM multipliers shrink by at most this factor per update: a row far inside its bound
would otherwise lose a factor 1 - rho g at once and resist a later violation with strength
z rho only (3D1 vary N = 100: 82 Newton steps instead of 169)."""
PROX0 = 1e-4
"""Proximal weight of the first inner problem (proximal method of multipliers): curvature
in the directions that the cost and the active constraints leave flat."""
PROX_DECAY = 0.1
"""Factor on the proximal weight after each settled inner solve: its term enters the
Lagrangian's gradient, so it must vanish for stationarity to reach its tolerance."""
PROX_MIN = 1e-12
"""Smallest proximal weight."""

# --- inner loop (Levenberg-Marquardt trust-region Newton on L_A) -----------------------

REG_MIN = 1e-10
"""Smallest Levenberg shift (rounding level of the scaled Hessians)."""
REG_MAX = 1e8
"""Largest Levenberg shift: above it the inner solve gives up (the step would be nil)."""
REG_RESET = 1.0
"""Largest shift an inner solve starts from (the previous solve's shift is carried below it)."""
REG_SHRINK = 5.0
"""Shift divided by this after a step whose ratio exceeds 0.75 ("classic" update)."""
REG_GROW = 5.0
"""Shift multiplied by this after a step whose ratio is below 0.25."""
REG_GROW_WORSE = 100.0
"""Shift multiplied by this after a step that raised L_A ("nielsen" update): from the
rounding-level shift of a phase's start the full form's first steps were rejected ten
times in a row at REG_GROW (benchmarks/results/reg_update_tuning.md)."""
TR_ACCEPT = 1e-4
"""Smallest ratio of actual to predicted decrease of an accepted step."""
PASS_GAIN = 1e-3
"""A further pass is kept only if it lowers the regularised model by this fraction."""
SEGMENT_STEPS = 12
"""Step lengths 1, 1/2, ..., 2^-11 of the segment search (a static vmap width)."""
SEGMENT_FIRST = 3
"""The segment search evaluates the first 3 lengths and the rest only when the shortest of
those is the best: most steps end at length 1, and every row's penalty at 12 lengths is the
costliest part of a pass."""
