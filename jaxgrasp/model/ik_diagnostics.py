"""What is wrong with an arm's joint path, found on a grid in NumPy (host code, before
tracing): an unreachable pose, a singular configuration and which of the three UR
singularities is nearest, an IK branch switch, a joint moving more than pi from its start,
a joint limit; the readable label of an IK branch."""

from __future__ import annotations
import math
import numpy as np
from jaxgrasp.model import kinematics


SIGMA_MIN_THRESHOLD = 0.01
"""m/rad, smallest allowed sigma_min(J) along the path; below it the arm is called singular.
Near the wrist singularity it is reached about 0.9 deg from sin q5 = 0; a 0.1 m/s flange
twist there needs ~10 rad/s joint speeds. The bundled paths stay above 0.26."""


JUMP_TOL = 0.2
"""rad, largest joint change allowed between neighbouring grid points (a larger one is a
branch switch; a smooth path changes by |q'| / (N_GRID - 1), well below this)."""


JOINT_LIMIT = (2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi)
"""rad, |q_i| limits of the UR10e (elbow +-pi)."""


def branch_label(k: int) -> str:
    """Human-readable signs of IK branch k (see :mod:`jaxgrasp.model.kinematics`)."""
    s1, s5, s3 = kinematics.branch_signs(int(k))
    sign = lambda x: "+" if x > 0 else "-"  # noqa: E731
    return f"branch {int(k)} (shoulder {sign(s1)}, wrist {sign(s5)}, elbow {sign(s3)})"


def _wrap_np(x: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - x, 2 * np.pi)


def _singularity_kind(q: np.ndarray, ind: dict[str, float]) -> str:
    """Name the nearest of the three UR singularities for a configuration q."""
    measures = {
        "wrist (sin q5 = %.2g)" % math.sin(q[4]): abs(math.sin(q[4])),
        "elbow (sin q3 = %.2g)" % math.sin(q[2]): abs(math.sin(q[2])),
        "shoulder (wrist centre near the plane of the first two joint axes)":
            math.sqrt(max(-ind["shoulder"], 0.0)),
    }
    return min(measures, key=measures.get)


def _unreachable_reason(ind: dict[str, float]) -> str:
    if ind["shoulder"] >= 0:
        return ("pose unreachable: the wrist centre is closer than d4 = 0.17415 m to the "
                "base axis")
    if ind["wrist"] >= 0:
        return "pose unreachable: wrist (|cos q5| > 1)"
    if ind["elbow"] >= 0:
        return ("pose unreachable: the wrist is out of the arm's reach (|cos q3| > 1, "
                "too far from or too close to the shoulder)")
    return "pose at a singularity of the closed-form IK (branches merge)"


def _path_problem(
    side: str, b: int, s: np.ndarray, q_ik: np.ndarray, valid: np.ndarray,
    ind: dict[str, np.ndarray], sig: np.ndarray, wrap: np.ndarray,
) -> tuple[int, str] | None:
    """First grid index with a problem on branch b, with its reason (None if the path is fine).

    q_ik (n, 6) the wrapped branch angles, valid (n,), ind dict of (n,), sig (n,)
    sigma_min along branch b, wrap (6,) the 2 pi offsets. The closed form of
    :func:`joint_path` is compared with the unwrapped grid values.
    """
    n = len(s)
    found: list[tuple[int, str]] = []
    bad = np.flatnonzero(~valid)
    if bad.size:
        i = int(bad[0])
        why = _unreachable_reason({k: float(v[i]) for k, v in ind.items()})
        found.append((i, f"{side} arm: {why} ({branch_label(b)})"))
    low = np.flatnonzero(valid & (sig < SIGMA_MIN_THRESHOLD))
    if low.size:
        i = int(low[0])
        kind = _singularity_kind(q_ik[i], {k: float(v[i]) for k, v in ind.items()})
        found.append((i, f"{side} arm: singular configuration, sigma_min(J) = {sig[i]:.3g} < "
                         f"{SIGMA_MIN_THRESHOLD:g} m/rad, nearest singularity: {kind}"))
    upto = int(bad[0]) if bad.size else n
    ref = np.unwrap(q_ik[:upto], axis=0)
    ref = ref - ref[0] + q_ik[0] + wrap
    if upto > 1:
        steps = np.abs(np.diff(ref, axis=0)).max(-1)
        jump = np.flatnonzero(steps > JUMP_TOL)
        if jump.size:
            i = int(jump[0]) + 1
            found.append((i, f"{side} arm: IK branch switch, a joint jumps by {steps[i - 1]:.3g} "
                             f"rad between s = {s[i - 1]:.4f} and s = {s[i]:.4f}"))
    q_path = q_ik[0] + wrap + _wrap_np(q_ik[:upto] - q_ik[0])
    dev = np.abs(q_path - ref).max(-1)
    far = np.flatnonzero(dev > 1e-6)
    if far.size:
        i = int(far[0])
        found.append((i, f"{side} arm: a joint moves more than pi away from its start value, "
                         "which the continuous closed-form joint path does not support"))
    lim = np.flatnonzero((np.abs(ref) > np.asarray(JOINT_LIMIT) + 1e-12).any(-1))
    if lim.size:
        i = int(lim[0])
        k = int(np.argmax(np.abs(ref[i]) - np.asarray(JOINT_LIMIT)))
        found.append((i, f"{side} arm: joint {k + 1} at {ref[i, k]:.4f} rad exceeds its limit "
                         f"+-{JOINT_LIMIT[k]:.4f} rad"))
    return min(found, key=lambda t: t[0]) if found else None
