"""Where everything sits in the reference's NLP: the decision vector and the constraint rows.

The NLP is a chain of blocks (the package docstring): reduced, one block per interval;
full, one per RK4 sub-step. Every block has the same width ``nz`` and its rows the same
count, except that in the full formulation with M > 1 the blocks that start at a node form
one family and the sub-step blocks another (their own point carries the interior rows).
The sizes follow from (variant, formulation, N, M) alone, so they are computed here,
before any CasADi expression, and the build checks its blocks against them.
"""

from __future__ import annotations

import dataclasses

import numpy as np

VARIANTS = ("const", "vary")
FORMULATIONS = ("reduced", "full")

NO_SLIP_ROWS: tuple[str, ...] = (
    "normal_left", "normal_right", "cone_left", "cone_right", "torsion_left_pos",
    "torsion_left_neg", "torsion_right_pos", "torsion_right_neg",
)
"""The eight no-slip rows (N, <= 0), in the order of :func:`jaxgrasp.reference.model.no_slip_expr`."""

N_JOINTS = 12
"""Joint angles of both arms (6 each)."""
N_SLOPES = 4 * N_JOINTS
"""Lifted RK4 slopes K_1..K_4 of the joint angles per full-formulation block."""


def check_args(variant: str, formulation: str, N: int, substeps: int) -> None:
    """ValueError naming the value when the transcription cannot be built."""
    if variant not in VARIANTS:
        raise ValueError(f"variant = {variant!r}: expected one of {VARIANTS}")
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation = {formulation!r}: expected one of {FORMULATIONS}")
    if int(N) < 2:
        raise ValueError(f"N = {N}: need at least 2 intervals")
    if int(substeps) < 1:
        raise ValueError(f"substeps = {substeps}: need at least 1")


@dataclasses.dataclass(frozen=True)
class FamilyLayout:
    """One family of identical blocks: how many, and the rows each contributes."""

    n_blocks: int
    """Blocks in the family."""
    ne: int
    """Rows per block: defect (nx), kinematic residuals (48, full), its own point's rows,
    then the interior RK4 points' rows."""
    node: bool
    """True for the blocks that start at a node (their point carries the node rows)."""
    n_int: int
    """Interior RK4 points per block whose rows the block carries (reduced: M - 1; full: 0)."""
    row0: int
    """First constraint row of the family's first block."""
    n_chain: int
    """Blocks of the whole chain, nb."""
    period: int
    """Ms: block b starts at a node iff b % Ms == 0."""

    def blocks(self) -> np.ndarray:
        """(n_blocks,) block numbers of the family, ascending."""
        b = np.arange(self.n_chain)
        return b[b % self.period == 0] if self.node else b[b % self.period != 0]


@dataclasses.dataclass(frozen=True)
class Layout:
    """Sizes and offsets of the decision vector w and the constraint vector g.

    w = [t_e, (f_p for const), X (nx, nb + 1) by columns, U (nu, N) by columns,
    K (48, nb) by columns (full), V_N (12, full)]; g = the blocks' rows in block order,
    family by family, then the final node's rows.
    """

    variant: str
    """'const' or 'vary'."""
    formulation: str
    """'reduced' or 'full'."""
    N: int
    """Intervals."""
    M: int
    """RK4 steps (constraint points) per interval."""
    ns: int
    """Size of the (s, f_p) part of a state: 3 (const: s, s_dot, s_ddot) or 6 (vary:
    s, f_p, s_dot, fp_dot, s_ddot, fp_ddot)."""
    nq: int
    """Joint-angle part of a state: 12 (full) or 0 (reduced)."""
    nx: int
    """State size ns + nq."""
    nu: int
    """Control size: 1 (const: s''') or 2 (vary: s''', f_p''')."""
    nc: int
    """Constant f_p variables: 1 (const) or 0."""
    Ms: int
    """Lifted state points per interval: M (full) or 1 (reduced)."""
    nb: int
    """Blocks N Ms."""
    nKb: int
    """Lifted RK4 slopes of q per block: 48 (full) or 0."""
    i0: int
    """Offset of X in w (after t_e and the constant f_p)."""
    iU: int
    """Offset of U in w."""
    iK: int
    """Offset of K in w."""
    iV: int
    """Offset of V_N in w (the joint speeds J(q_N)^-1 xi_N, full)."""
    n_w: int
    """Decision variables."""
    n_pt: int
    """Rows of a node point: 8 no-slip (+ 12 joint speeds, reduced)."""
    n_pti: int
    """Rows of an interior point: n_pt (+ 1 f_p bound, vary: there f_p is no variable)."""
    families: tuple[FamilyLayout, ...]
    """The node family, then (full, M > 1) the sub-step family."""
    row_final: int
    """First row of the final node's block."""
    ne_final: int
    """Rows of the final node's block: kinematic residual (12, full) and node rows."""
    n_g: int
    """Constraint rows."""

    @property
    def const(self) -> bool:
        """One constant f_p (the state is [s, s_dot, s_ddot])."""
        return self.variant == "const"

    @property
    def full(self) -> bool:
        """Joint angles are states."""
        return self.formulation == "full"

    @property
    def nz(self) -> int:
        """Width of a block's variables z = [x, u, K, t_e (, f_p)]."""
        return self.nx + self.nu + self.nKb + 1 + self.nc

    @property
    def nz_final(self) -> int:
        """Width of the final block's variables [x_N (, V_N) (, f_p)]."""
        return self.nx + (N_JOINTS if self.full else 0) + self.nc

    def block_columns(self, blocks: np.ndarray) -> np.ndarray:
        """(nz, len(blocks)) entries of w that make each block's z."""
        nx, nu, nKb = self.nx, self.nu, self.nKb
        idx = np.zeros((self.nz, len(blocks)), dtype=np.int64)
        idx[:nx] = self.i0 + nx * blocks[None, :] + np.arange(nx)[:, None]
        idx[nx:nx + nu] = self.iU + nu * (blocks[None, :] // self.Ms) + np.arange(nu)[:, None]
        idx[nx + nu:nx + nu + nKb] = self.iK + nKb * blocks[None, :] + np.arange(nKb)[:, None]
        idx[nx + nu + nKb] = 0
        if self.const:
            idx[self.nz - 1] = 1
        return idx

    def next_state_columns(self, blocks: np.ndarray) -> np.ndarray:
        """(nx, len(blocks)) entries of w of the state after each block (its defect's -I)."""
        return self.i0 + self.nx * (blocks[None, :] + 1) + np.arange(self.nx)[:, None]

    def final_columns(self) -> np.ndarray:
        """(nz_final,) entries of w of the final block: x_N, V_N (full), f_p (const)."""
        return np.concatenate([self.i0 + self.nx * self.nb + np.arange(self.nx),
                               self.iV + np.arange(N_JOINTS if self.full else 0),
                               [1] if self.const else []]).astype(np.int64)


def make_layout(variant: str, formulation: str, N: int, M: int) -> Layout:
    """The layout of the transcription (variant, formulation, N intervals, M RK4 steps)."""
    check_args(variant, formulation, N, M)
    N, M = int(N), int(M)
    const, full = variant == "const", formulation == "full"
    ns, nq = (3 if const else 6), (N_JOINTS if full else 0)
    nx, nu, nc = ns + nq, (1 if const else 2), (1 if const else 0)
    Ms = M if full else 1
    nb = N * Ms
    nKb = N_SLOPES if full else 0
    i0 = 1 + nc
    iU = i0 + nx * (nb + 1)
    iK = iU + nu * N
    iV = iK + nKb * nb
    n_w = iV + (N_JOINTS if full else 0)
    n_pt = len(NO_SLIP_ROWS) + (0 if full else N_JOINTS)
    n_pti = n_pt + (0 if const else 1)
    n_int = 0 if full else M - 1
    head = nx + nKb                                  # defect and kinematic-residual rows
    fams, row = [], 0
    counts = [(True, N, n_pt)] + ([(False, nb - N, n_pti)] if Ms > 1 else [])
    for node, n_blocks, own in counts:
        ne = head + own + n_int * n_pti
        fams.append(FamilyLayout(n_blocks=n_blocks, ne=ne, node=node, n_int=n_int, row0=row,
                                 n_chain=nb, period=Ms))
        row += ne * n_blocks
    ne_final = (N_JOINTS if full else 0) + n_pt
    return Layout(variant=variant, formulation=formulation, N=N, M=M, ns=ns, nq=nq, nx=nx, nu=nu,
                  nc=nc, Ms=Ms, nb=nb, nKb=nKb, i0=i0, iU=iU, iK=iK, iV=iV, n_w=n_w, n_pt=n_pt,
                  n_pti=n_pti, families=tuple(fams), row_final=row, ne_final=ne_final,
                  n_g=row + ne_final)
