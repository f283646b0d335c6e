"""Necessary conditions where the multiplier ν of the finish is not unique.

The harmonic oscillator x1' = x2, x2' = -x1 + u, |u| <= 1, to the origin: with u = s the
flow is the clockwise rotation z(t) = (z0 - s) e^{-it} + s of z = x1 + i x2 about (s, 0),
and σ ∝ p2 is a sinusoid of period 2π.  The switching curve is made of unit semicircles
about (±1, 0), (±3, 0), ...: from z0 = 1 - e^{iL} on the last arc (u = +1) the origin is
reached at tf = L; from z0 = 3 - e^{iθ} on the second arc, u = +1 for π (onto the last
arc of u = -1, at -1 + e^{iθ}) then u = -1 for θ, tf = π + θ.

A single arc has fewer switches than generic (S = ∂x(tf)/∂tf is 2 × 1): ν has a null
direction.  For L in (π/2, π) the least-norm ν is refuted but another normal member of
the family is not; for L = π (x0 = (±2, 0)) σ must vanish at both ends of the arc and
only the abnormal costate (p0 = 0, H = pᵀf ≡ 0) meets the minimum condition; so at
(±4, 0) (θ = π, S singular).  A wrong control that still reaches the target must stay
refuted.
"""

import cmath
import json
import math
import subprocess

import numpy as np
import pytest
from conftest import PROBLEMS, toc_cmd
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from toc_cli.check.necessary import check_necessary
from toc_cli.model.flow import Flow
from toc_cli.model.problem import load_problem
from toc_cli.model.structure import BangBang

HO = PROBLEMS / "harmonic_oscillator.yaml"


def _problem(x0):
    return load_problem(HO, [f"initial.x1={float(x0[0])!r}", f"initial.x2={float(x0[1])!r}"])


def _replay(x0, values, switches, tf):
    """x(tf) of the bang-bang control by scipy (DOP853, arc by arc), independent of toc."""
    x = np.array(x0, float)
    edges = [0.0, *switches, tf]
    for u, a, b in zip(values, edges[:-1], edges[1:]):
        x = solve_ivp(lambda t, y, u=u: [y[1], -y[0] + u], (a, b), x, method="DOP853",
                      rtol=1e-13, atol=1e-14).y[:, -1]
    return x


def _check(x0, values, switches, tf):
    p = _problem(x0)
    return check_necessary(p, Flow(p), BangBang(values=[np.array(values, float)],
                                                switches=[np.array(switches, float)], tf=float(tf)))


def _last_arc(L):
    z = 1 - cmath.exp(1j * L)
    return (z.real, z.imag), [1.0], [], L


def _second_arc(theta):
    z = 3 - cmath.exp(1j * theta)
    return (z.real, z.imag), [1.0, -1.0], [math.pi], math.pi + theta


CURVE = {
    "(2, 0): one arc of length pi": ((2.0, 0.0), [1.0], [], math.pi),
    "(-2, 0): one arc of length pi": ((-2.0, 0.0), [-1.0], [], math.pi),
    "last arc, L = 3pi/4": _last_arc(0.75 * math.pi),
    "second arc, theta = 2.5": _second_arc(2.5),
}


@pytest.mark.parametrize("case", list(CURVE.values()), ids=list(CURVE))
def test_closed_forms_replay_to_the_origin(case):
    x0, values, switches, tf = case
    assert np.max(np.abs(_replay(x0, values, switches, tf))) < 1e-10


@pytest.mark.parametrize("x0,u", [((2.0, 0.0), 1.0), ((-2.0, 0.0), -1.0)])
def test_arc_of_length_pi_into_the_target_is_an_abnormal_extremal(x0, u):
    """σ vanishes at both ends: no normal costate minimizes H, the abnormal one does."""
    nec = _check(x0, [u], [], math.pi)
    assert nec.consistent, nec.failures
    assert nec.p0 == 0.0 and "abnormal" in nec.reason
    assert float(np.max(np.abs(nec.H))) < 1e-8                    # H = pᵀf ≡ 0
    assert float(np.max(u * nec.sigma[0])) < 1e-8                 # u = -sign(σ) on the whole arc
    assert float(np.max(np.abs(nec.sigma[0]))) == pytest.approx(1.0)


def test_last_arc_longer_than_half_pi_takes_another_normal_costate():
    """The least-norm ν = (0, -1) gives σ > 0 on the first third of the arc; ν = (-1, -1) of the
    same family makes σ vanish at t = 0 and minimizes H."""
    x0, values, switches, tf = _last_arc(0.75 * math.pi)
    nec = _check(x0, values, switches, tf)
    assert nec.consistent, nec.failures
    assert nec.p0 == 1.0 and "not unique" in nec.reason
    assert float(np.max(np.abs(nec.H))) < 1e-8
    assert float(np.max(nec.sigma[0])) < 1e-8
    assert np.allclose(nec.p[:, -1], [-1.0, -1.0], atol=1e-8)


def test_end_of_the_second_arc_is_an_abnormal_extremal():
    """(4, 0): u = +1 for π, then u = -1 for π; S is singular there (no normal ν)."""
    nec = _check((4.0, 0.0), [1.0, -1.0], [math.pi], 2 * math.pi)
    assert nec.consistent, nec.failures
    assert nec.p0 == 0.0
    assert float(np.max(np.abs(nec.H))) < 1e-8


def test_generic_second_arc_point_keeps_the_unique_costate():
    nec = _check(*_second_arc(2.5))
    assert nec.consistent and nec.p0 == 1.0 and nec.reason == ""


def _wrong_first_arc():
    """From (2, 0): u = -1 for 0.5 (wrong), then +1, then -1 into the origin (an extra switch)."""
    a = 0.5
    z1 = (2 + 1) * cmath.exp(-1j * a) - 1

    def miss(b):                                   # |z + 1| = 1: on the last arc of u = -1
        return abs((z1 - 1) * cmath.exp(-1j * b) + 2) - 1

    bs = np.linspace(0.0, 2 * math.pi, 400)
    k = next(i for i in range(len(bs) - 1) if miss(bs[i]) * miss(bs[i + 1]) < 0)
    b = brentq(miss, bs[k], bs[k + 1], xtol=1e-15)
    z2 = (z1 - 1) * cmath.exp(-1j * b) + 1
    c = (-cmath.phase(1 / (z2 + 1))) % (2 * math.pi)      # (z2 + 1) e^{-ic} = 1
    return (2.0, 0.0), [-1.0, 1.0, -1.0], [a, a + b], a + b + c


WRONG = {
    "(2, 0): once around, tf = 3pi": ((2.0, 0.0), [1.0], [], 3 * math.pi),
    "(1, 1): one arc of 3pi/2": ((1.0, 1.0), [1.0], [], 1.5 * math.pi),
    "(2, 0): wrong first arc, extra switch": _wrong_first_arc(),
}


@pytest.mark.parametrize("case", list(WRONG.values()), ids=list(WRONG))
def test_wrong_control_reaching_the_target_is_refuted(case):
    """Each reaches the origin (scipy replay) later than the optimum, and no costate of the
    family (the single arcs have a null direction of ν) meets the conditions."""
    x0, values, switches, tf = case
    assert np.max(np.abs(_replay(x0, values, switches, tf))) < 1e-9
    assert tf > {(2.0, 0.0): math.pi, (1.0, 1.0): 2.5}[x0]        # (1, 1): -1 then +1, tf < 2.5
    nec = _check(x0, values, switches, tf)
    assert nec.checked and not nec.consistent, nec.reason


def _solve(x0, out_file):
    out = subprocess.run([*toc_cmd(), "solve", str(HO), "--set", f"initial.x1={float(x0[0])!r}",
                          "--set", f"initial.x2={float(x0[1])!r}", "--json", "-o", str(out_file)],
                         capture_output=True, text=True, timeout=300)
    return json.loads(out.stdout)


@pytest.mark.slow              # four full solves; the check-level tests above run in test-fast
@pytest.mark.parametrize("case", list(CURVE.values()), ids=list(CURVE))
def test_solve_on_the_switching_curve_converges_to_the_closed_form(case, tmp_path):
    x0, _, _, tf = case
    d = _solve(x0, tmp_path / "answer.h5")
    assert d["status"] == "converged", d["message"]
    assert abs(d["tf"] - tf) <= 1e-9 * tf, (d["tf"], tf)
