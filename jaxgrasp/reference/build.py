"""Build the reference's NLP once: the blocks mapped over the chain, their derivatives
assembled into the NLP's gradient, constraint Jacobian and Lagrangian Hessian by constant
sparse sums, and the IPOPT instance on top.

Each block's cost, rows and their first and second derivatives are SX Functions of one
block (:mod:`~jaxgrasp.reference.blocks`), mapped over the blocks of its family. The sums
that scatter them into the NLP's sparse matrices are constant 0/1 matrices, so the NLP
hands nlpsol the same exact derivatives CasADi would build, in seconds instead of minutes
and GBs (``grad_f``, ``jac_g``, ``hess_lag``).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from jaxgrasp.runtime.extras import require
from jaxgrasp.ocp.limits import DEFAULT_LIMITS, SolveLimits
from jaxgrasp.reference.bounds import BestIterate
from jaxgrasp.reference.blocks import (block_derivatives, block_rows_expr, make_block, make_final_block,
                                       point_kinds)
from jaxgrasp.reference.layout import Layout, make_layout
from jaxgrasp.reference.model import Model, build_model
from jaxgrasp.reference.params import PARAM_NAMES, Params, frozen_key

ca = require("casadi", "reference", "jaxgrasp.reference (the IPOPT reference)")

IPOPT_TOL = 1e-8
"""IPOPT's default convergence tolerance here (the JAX solver's KKT tolerances are as tight)."""


def ipopt_options(limits: SolveLimits = DEFAULT_LIMITS, tol: float = IPOPT_TOL, print_level: int = 0) -> dict:
    """The IPOPT options of every solve (MUMPS, tolerance, limits); plans record them."""
    return {"ipopt.linear_solver": "mumps", "ipopt.print_level": int(print_level),
            "ipopt.tol": float(tol), "ipopt.sb": "yes", "print_time": False, **limits.ipopt_options()}


WARM_START_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                      **{f"ipopt.warm_start_{n}": 1e-9 for n in (
                          "bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac",
                          "mult_bound_push")}}
"""IPOPT's warm-start mode: the start point and multipliers taken as given, a small barrier."""


@dataclasses.dataclass(frozen=True)
class Family:
    """One family of identical blocks, as built: its Functions and where they scatter."""

    blocks: np.ndarray
    """(B,) block numbers."""
    row0: int
    """First constraint row of the family."""
    ne: int
    """Rows per block."""
    idx: np.ndarray
    """(nz, B) entries of w of each block's z."""
    nxt: np.ndarray
    """(nx, B) entries of w of the state after each block."""
    jac_sparsity: ca.Sparsity
    """Sparsity of the block's row Jacobian in z."""
    hess_sparsity: ca.Sparsity
    """Sparsity of the block's triu Lagrangian Hessian in z."""
    val: ca.Function
    """(z, p) -> rows (the defect rows before the -x_next)."""
    cost: ca.Function
    """(z, p) -> the block's cost."""
    grad: ca.Function
    """(z, p) -> gradient of the cost (dense)."""
    jac: ca.Function
    """(z, p) -> nonzeros of the row Jacobian."""
    hess: ca.Function
    """(z, p, lam_f, lam) -> nonzeros of the triu Lagrangian Hessian."""


@dataclasses.dataclass(frozen=True)
class FinalBlock:
    """The final node's block, as built."""

    idx: np.ndarray
    """(nz_final,) entries of w of its variables."""
    jac_sparsity: ca.Sparsity
    """Sparsity of its row Jacobian."""
    hess_sparsity: ca.Sparsity
    """Sparsity of its triu Lagrangian Hessian."""
    val: ca.Function
    """(z_N, p) -> rows."""
    jac: ca.Function
    """(z_N, p) -> nonzeros of the row Jacobian."""
    hess: ca.Function
    """(z_N, p, lam) -> nonzeros of the triu Lagrangian Hessian."""


def _nonzeros(A):
    """The structural nonzeros of A as one column (an empty column when there are none)."""
    return ca.vertcat(*A.nonzeros()) if A.nnz() else ca.DM.zeros(0, 1)


def _triplets(sp) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) of the nonzeros of a sparsity pattern."""
    r, c = sp.get_triplet()
    return np.asarray(r, dtype=np.int64), np.asarray(c, dtype=np.int64)


def _sum_matrix(nr: int, nc: int, rows: np.ndarray, cols: np.ndarray):
    """(Sparsity, A): global sparsity of the triplets and the sparse 0/1 sum matrix that adds
    the values of repeated triplets into its nonzeros."""
    key = cols * nr + rows
    uk, inv = np.unique(key, return_inverse=True)
    sp = ca.Sparsity.triplet(nr, nc, (uk % nr).tolist(), (uk // nr).tolist())
    A = ca.DM(ca.Sparsity.triplet(len(uk), len(key), inv.tolist(), list(range(len(key)))), 1.0)
    return sp, A


def build_family(layout: Layout, kinds, prm: Params, p, fam_index: int) -> Family:
    """The Functions of one family of blocks (:func:`~jaxgrasp.reference.blocks.make_block`)."""
    fl = layout.families[fam_index]
    B = fl.blocks()
    z, cost, blk = make_block(layout, kinds, prm, node=fl.node)
    e = block_rows_expr(blk, p)
    ne = e.size1()
    if ne != fl.ne:
        raise AssertionError(f"block family {fam_index}: {ne} rows built, layout says {fl.ne}")
    lam_f, lam = ca.SX.sym("lam_f"), ca.SX.sym("lam", ne)
    JE, HE = block_derivatives(blk, p, cost, lam_f, lam)
    return Family(
        blocks=B, row0=fl.row0, ne=ne, idx=layout.block_columns(B), nxt=layout.next_state_columns(B),
        jac_sparsity=JE.sparsity(), hess_sparsity=HE.sparsity(),
        val=ca.Function("blk_val", [z, p], [e]),
        cost=ca.Function("blk_cost", [z, p], [cost]),
        grad=ca.Function("blk_grad", [z, p], [ca.densify(ca.gradient(cost, z))]),
        jac=ca.Function("blk_jac", [z, p], [_nonzeros(JE)]),
        hess=ca.Function("blk_hess", [z, p, lam_f, lam], [_nonzeros(HE)]),
    )


def build_final(layout: Layout, kinds, p) -> FinalBlock:
    """The Functions of the final node's block."""
    zN, blkN = make_final_block(layout, kinds)
    eN = block_rows_expr(blkN, p)
    if eN.size1() != layout.ne_final:
        raise AssertionError(f"final block: {eN.size1()} rows built, layout says {layout.ne_final}")
    lamN = ca.SX.sym("lamN", eN.size1())
    JEN, HEN = block_derivatives(blkN, p, None, 0, lamN)
    return FinalBlock(idx=layout.final_columns(), jac_sparsity=JEN.sparsity(), hess_sparsity=HEN.sparsity(),
                      val=ca.Function("blkN", [zN, p], [eN]),
                      jac=ca.Function("blkN_jac", [zN, p], [_nonzeros(JEN)]),
                      hess=ca.Function("blkN_hess", [zN, p, lamN], [_nonzeros(HEN)]))


@dataclasses.dataclass(frozen=True)
class Assembly:
    """The constant sparse sums from the block derivatives to the NLP's matrices."""

    jac_sparsity: ca.Sparsity
    """Sparsity of the constraint Jacobian (n_g, n_w)."""
    jac_sum: ca.DM
    """Sums the stacked block Jacobian values (and the defects' -1) into its nonzeros."""
    hess_sparsity: ca.Sparsity
    """Sparsity of the triu Lagrangian Hessian (n_w, n_w)."""
    hess_sum: ca.DM
    """Sums the stacked block Hessian values into its nonzeros."""
    grad_sum: ca.DM
    """(n_w, sum nz B) scatters the stacked block gradients into the dense gradient."""


def assemble(layout: Layout, families: tuple[Family, ...], final: FinalBlock) -> Assembly:
    """The sparsity patterns and sum matrices of :class:`Assembly`."""
    J_rows, J_cols, H_i, H_j, G_rows = [], [], [], [], []
    for fam in families:
        rb = fam.row0 + fam.ne * np.arange(len(fam.blocks))
        jr, jc = _triplets(fam.jac_sparsity)
        J_rows.append((rb[None, :] + jr[:, None]).ravel(order="F"))
        J_cols.append(fam.idx[jc, :].ravel(order="F"))
        hr, hc = _triplets(fam.hess_sparsity)
        H_i.append(fam.idx[hr, :].ravel(order="F"))
        H_j.append(fam.idx[hc, :].ravel(order="F"))
        G_rows.append(fam.idx.ravel(order="F"))
    jr, jc = _triplets(final.jac_sparsity)
    J_rows.append(layout.row_final + jr)
    J_cols.append(final.idx[jc])
    for fam in families:    # the -I of the next state in the defect rows
        rb = fam.row0 + fam.ne * np.arange(len(fam.blocks))
        J_rows.append((rb[None, :] + np.arange(layout.nx)[:, None]).ravel(order="F"))
        J_cols.append(fam.nxt.ravel(order="F"))
    hr, hc = _triplets(final.hess_sparsity)
    H_i.append(final.idx[hr])
    H_j.append(final.idx[hc])
    J_sp, J_A = _sum_matrix(layout.n_g, layout.n_w, np.concatenate(J_rows), np.concatenate(J_cols))
    gi, gj = np.concatenate(H_i), np.concatenate(H_j)
    H_sp, H_A = _sum_matrix(layout.n_w, layout.n_w, np.minimum(gi, gj), np.maximum(gi, gj))
    g_rows = np.concatenate(G_rows)
    G_A = ca.DM(ca.Sparsity.triplet(layout.n_w, len(g_rows), g_rows.tolist(), list(range(len(g_rows)))), 1.0)
    return Assembly(jac_sparsity=J_sp, jac_sum=J_A, hess_sparsity=H_sp, hess_sum=H_A, grad_sum=G_A)


def oracle(layout: Layout, families: tuple[Family, ...], final: FinalBlock, asm: Assembly):
    """(nlp, derivatives): the MX NLP {x, p, f, g} and its grad_f, jac_g, hess_lag Functions."""
    W = ca.MX.sym("w", layout.n_w)
    P = ca.MX.sym("p", len(PARAM_NAMES))
    LF = ca.MX.sym("lam_f")
    LG = ca.MX.sym("lam_g", layout.n_g)
    ZN = W[final.idx.tolist()]
    nx = layout.nx
    f_parts, g_parts, gr_parts, jv_parts, jv_lin, hv_parts = [], [], [], [], [], []
    for fam in families:
        nB = len(fam.blocks)
        nz = fam.idx.shape[0]
        Z = ca.reshape(W[fam.idx.ravel(order="F").tolist()], nz, nB)
        Xn = ca.reshape(W[fam.nxt.ravel(order="F").tolist()], nx, nB)
        f_parts.append(ca.sum2(fam.cost.map(nB)(Z, P)))
        E = fam.val.map(nB)(Z, P)
        g_parts.append(ca.vec(ca.vertcat(E[:nx, :] - Xn, E[nx:, :])))
        gr_parts.append(ca.vec(fam.grad.map(nB)(Z, P)))
        jv_parts.append(ca.vec(fam.jac.map(nB)(Z, P)))
        jv_lin.append(-ca.DM.ones(nx * nB))
        lam_blk = ca.reshape(LG[fam.row0:fam.row0 + fam.ne * nB], fam.ne, nB)
        hv_parts.append(ca.vec(fam.hess.map(nB)(Z, P, LF, lam_blk)))
    f_mx = ca.densify(sum(f_parts[1:], f_parts[0]))
    g_mx = ca.densify(ca.vertcat(*g_parts, final.val(ZN, P)))
    grad = ca.densify(ca.mtimes(asm.grad_sum, ca.vertcat(*gr_parts)))  # IPOPT reads a dense gradient
    jvals = ca.vertcat(*jv_parts, final.jac(ZN, P), *jv_lin)
    jac = ca.MX(asm.jac_sparsity, ca.densify(ca.mtimes(asm.jac_sum, jvals)))
    hvals = ca.vertcat(*hv_parts, final.hess(ZN, P, LG[layout.row_final:]))
    hess = ca.MX(asm.hess_sparsity, ca.densify(ca.mtimes(asm.hess_sum, hvals)))
    nlp = {"x": W, "p": P, "f": f_mx, "g": g_mx}
    derivatives = dict(
        grad_f=ca.Function("grad_f", [W, P], [f_mx, grad], ["x", "p"], ["f", "grad_f_x"]),
        jac_g=ca.Function("jac_g", [W, P], [g_mx, jac], ["x", "p"], ["g", "jac_g_x"]),
        hess_lag=ca.Function("hess_lag", [W, P, LF, LG], [hess],
                             ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    )
    return nlp, derivatives


@dataclasses.dataclass(frozen=True)
class CasadiOCP:
    """A built NLP of the OCP for one (frozen scenario data, variant, formulation, N, M)."""

    variant: str
    """'const' or 'vary'."""
    formulation: str
    """'reduced' or 'full'."""
    N: int
    """Intervals."""
    substeps: int
    """RK4 steps (constraint points) per interval, M."""
    eps: float
    """N, smoothing of the friction-cone norm."""
    key: tuple
    """(variant, formulation, N, M, eps, frozen scenario data): what a reuse must match."""
    model: Model
    """The scenario's CasADi model."""
    nlp: dict
    """The MX NLP in nlpsol's form {x, p, f, g}."""
    layout: Layout
    """Where the variables and rows sit."""
    ipopt_options: dict
    """Extra IPOPT options of the build (names with or without ``ipopt.``)."""
    build_time_s: float
    """s, the build, nlpsol's set-up of the default solver included."""
    oracle: dict = dataclasses.field(default_factory=dict)
    """custom grad_f, jac_g, hess_lag Functions handed to nlpsol."""
    families: tuple[Family, ...] = ()
    """the per-block SX Functions (value, gradient, Jacobian, Hessian) of each family."""
    final: FinalBlock | None = None
    """the final node's block Functions."""
    solvers: dict = dataclasses.field(default_factory=dict)
    """cache: (print level, limits, tol, warm) -> (nlpsol instance, seconds to create it)."""
    callbacks: dict = dataclasses.field(default_factory=dict)
    """the best-iterate callback of each cached solver (kept alive with it)."""

    def solver(self, print_level: int = 0, limits: SolveLimits = DEFAULT_LIMITS, tol: float = IPOPT_TOL,
               warm: bool = False):
        """(nlpsol instance, seconds it took to create) for these options (created once, then cached).

        ``limits``: IPOPT's iteration and time limits (:class:`jaxgrasp.ocp.limits.SolveLimits`).

        ``warm``: IPOPT's warm-start mode (initial point, multipliers and a small barrier
        parameter taken from a previous solution), for a sequence of nearby problems.
        """
        k = (int(print_level), limits, float(tol), bool(warm))
        if k not in self.solvers:
            t0 = time.perf_counter()
            opts = ipopt_options(limits, tol, print_level)
            if warm:
                opts.update(WARM_START_OPTIONS)
            opts.update(self.oracle)
            opts.update({(k2 if "." in k2 or k2 in ("expand", "print_time") else "ipopt." + k2): v
                         for k2, v in self.ipopt_options.items()})
            cb = BestIterate(self.layout.n_w, self.layout.n_g, len(PARAM_NAMES))
            opts["iteration_callback"] = cb
            self.callbacks[k] = cb
            self.solvers[k] = (ca.nlpsol("ocp", "ipopt", self.nlp, opts), time.perf_counter() - t0)
        return self.solvers[k]


def build_casadi_ocp(scn, variant: str = "const", formulation: str = "reduced", N: int = 100,
                     substeps: int = 1, eps: float = 1e-3,
                     ipopt_options: dict | None = None) -> CasadiOCP:
    """Build the multiple-shooting NLP of the OCP once (see the package docstring).

    The chain of blocks of :mod:`~jaxgrasp.reference.blocks` in the :class:`Layout` of
    (variant, formulation, N, substeps), its derivatives assembled by :func:`assemble`, and
    the default IPOPT instance created (so the build time includes nlpsol's set-up).

    ``ipopt_options``: extra IPOPT options (names with or without the ``ipopt.`` prefix),
    merged over the defaults (MUMPS, ``sb``).
    """
    t0 = time.perf_counter()
    layout = make_layout(variant, formulation, N, substeps)
    mdl = build_model(scn, eps)
    p = ca.SX.sym("p", len(PARAM_NAMES))
    prm = Params.of(p)
    kinds = point_kinds(mdl, layout, p)
    families = tuple(build_family(layout, kinds, prm, p, i) for i in range(len(layout.families)))
    final = build_final(layout, kinds, p)
    asm = assemble(layout, families, final)
    nlp, derivatives = oracle(layout, families, final, asm)
    key = (variant, formulation, layout.N, layout.M, float(eps), frozen_key(scn))
    ocp = CasadiOCP(variant, formulation, layout.N, layout.M, float(eps), key, mdl, nlp, layout,
                    dict(ipopt_options or {}), 0.0, oracle=derivatives, families=families, final=final)
    ocp.solver()  # default options, so build time includes nlpsol's set-up
    return dataclasses.replace(ocp, build_time_s=time.perf_counter() - t0)
