"""The differentiable plan called from a researcher's code: a numeric change of the scenario
traces and compiles nothing (JAX's own trace and compile events, and the programs' trace
counter), and the fast routes (stored programs for plain calls and for an eager reverse
pass) give the derivatives of the traced route and of central differences. 3D1 vary at N = 20
(t_e* depends on mu there; 4 constraint points, the README's). Timings: benchmarks/library_calls.py."""

from __future__ import annotations

import contextlib
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp.ocp.problem import OCPOptions
from jaxgrasp.planning import sensitivity

from conftest import resolved
from sens_fd import TIGHT

OPTS = OCPOptions(variant="vary", N=20)
MU = 0.5
"""Where the differences are taken (t_e* is smooth in mu over 0.5-0.51: dt_e*/dmu moves by ~0.2 %)."""
H = 2e-3
"""Step of the central differences: the re-solves agree to ~3e-10 s in t_e* (5.1 s) and dt_e*/dmu is
~3e-3 s, so a step of 1e-4 leaves ~6e-4 relative noise; this one ~3e-5."""


@pytest.fixture(scope="module")
def scn():
    return resolved("3D1").unlabelled()


@contextlib.contextmanager
def jax_events():
    """Counts of the traces and backend compilations JAX reports inside the block."""
    counts = {"traces": 0, "compiles": 0}

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/jaxpr_trace_duration":
            counts["traces"] += 1
        elif event == "/jax/core/compile/backend_compile_duration":
            counts["compiles"] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield counts
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


def t_e(scn, mu, cfg=TIGHT):
    return sensitivity.plan_outputs(scn.replace(mu=mu), OPTS, cfg).t_e


@pytest.mark.slow
def test_another_mu_traces_nothing(scn):
    """Plain calls and eager gradients at a second and third mu: no trace of the programs'
    bodies, no JAX trace, no compilation (the first call may trace or load them)."""
    mu0 = float(scn.mu)
    grad = jax.grad(lambda mu: t_e(scn, mu))
    float(t_e(scn, mu0))
    float(grad(mu0))
    before = dict(sensitivity.TRACES)
    with jax_events() as ev:
        for k in (1, 2):
            float(t_e(scn, mu0 * (1 + 0.01 * k)))
            float(grad(mu0 * (1 - 0.01 * k)))
    assert dict(sensitivity.TRACES) == before
    assert ev == {"traces": 0, "compiles": 0}, ev


@pytest.mark.slow
def test_grad_against_central_difference(scn):
    """The eager jax.grad (stored figures and pullback programs) equals the traced route
    (jax.jit of the same grad, and jax.linearize) to rounding, and central differences of
    tight re-solves."""
    mu0 = MU
    g = float(jax.grad(lambda mu: t_e(scn, mu))(mu0))
    g_jit = float(jax.jit(jax.grad(lambda mu: t_e(scn, mu)))(mu0))
    fd = (float(t_e(scn, mu0 + H)) - float(t_e(scn, mu0 - H))) / (2 * H)
    v_jit = float(jax.jit(lambda mu: t_e(scn, mu))(mu0))
    print(f"t_e: plain {float(t_e(scn, mu0)):.12g}, jit {v_jit:.12g}; dt_e/dmu: eager {g:.10g}, jit {g_jit:.10g}, "
          f"central difference {fd:.10g}")
    assert abs(v_jit - float(t_e(scn, mu0))) <= 1e-9 * v_jit
    assert g != 0.0
    assert abs(g - g_jit) <= 1e-6 * abs(g)     # two programs: the KKT solve's rounding differs
    assert abs(g - fd) <= 1e-4 * abs(fd)
    # jax.linearize (a forward map, evaluated after the trace) takes the traced route: the
    # eager reverse pass's custom_vjp cannot be evaluated forward
    y, lin = jax.linearize(lambda mu: t_e(scn, mu), mu0)
    assert abs(float(y) - v_jit) <= 1e-9 * v_jit
    assert abs(float(lin(1.0)) - g) <= 1e-6 * abs(g)


@pytest.mark.slow
def test_gradient_over_every_field_and_forward_mode(scn):
    """The eager reverse pass over the control points (the feature table's pullback, in the
    stored program) equals the traced route; jax.jvp (the traced route) equals the gradient
    dotted with the direction."""
    base = scn.replace(mu=float(scn.mu))

    def f(P):
        return sensitivity.plan_outputs(dataclasses.replace(base, position=P), OPTS, TIGHT).objective

    g = np.asarray(jax.grad(f)(base.position))
    g_jit = np.asarray(jax.jit(jax.grad(f))(base.position))
    assert np.all(np.isfinite(g)) and np.max(np.abs(g)) > 0
    np.testing.assert_allclose(g, g_jit, rtol=1e-8, atol=1e-10 * np.max(np.abs(g)))
    d = np.random.default_rng(0).normal(size=np.shape(base.position))
    _, jv = jax.jvp(f, (base.position,), (jnp.asarray(d),))
    assert abs(float(jv) - float(np.sum(g * d))) <= 1e-8 * max(abs(float(jv)), 1.0)


@pytest.mark.slow
def test_vmapped_grad_against_central_difference(scn):
    """jax.jit(jax.vmap(jax.grad(...))) over two mu (the traced route) equals central
    differences at each."""
    mus = np.array([MU, MU * 1.02])     # 0.52 is past an active-set change (dt_e*/dmu jumps to ~5e-3)
    gb = np.asarray(jax.jit(jax.vmap(jax.grad(lambda mu: t_e(scn, mu))))(jnp.asarray(mus)))
    for k, m in enumerate(mus):
        fd = (float(t_e(scn, m + H)) - float(t_e(scn, m - H))) / (2 * H)
        print(f"mu {m:.4f}: vmapped {gb[k]:.10g}, central difference {fd:.10g}")
        assert abs(gb[k] - fd) <= 1e-4 * abs(fd), (k, gb[k], fd)
