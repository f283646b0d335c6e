"""``solve_ivp`` for the explicit Runge–Kutta methods, without scipy's other ODE solvers.

Importing ``scipy.integrate.solve_ivp`` imports every method it offers: the implicit
ones (BDF, Radau, LSODA) bring ``scipy.sparse.linalg`` and the minimizers of
``scipy.optimize`` (``OptimizeResult``, the line searches), about 20 ms of every
``toc solve``, and toc integrates with DOP853 and RK45 only.  :func:`solve_ivp` here
drives scipy's own stepper classes (``scipy.integrate._ivp.rk``, imported without the
package's ``__init__``: :mod:`toc_cli.scipy_import`) as scipy's ``solve_ivp`` drives
them, with the same event handling (a sign change of g over a step, located by Brent's
method on the step's dense output to 4 ulp), the same ``t_eval`` sampling and the same
dense output, so that the results are scipy's to the bit
(``tests/test_ivp.py``).  Any other method, or ``args``, goes to scipy's ``solve_ivp``.
"""

from __future__ import annotations

import numpy as np

EPS = np.finfo(float).eps
#: the statuses' messages, as scipy words them
MESSAGES = {0: "The solver successfully reached the end of the integration interval.",
            1: "A termination event occurred."}
_EXPLICIT = ("RK23", "RK45", "DOP853")


class OdeResult:
    """The fields of scipy's result that a caller reads: t, y, sol, t_events, y_events,
    nfev, njev, nlu, status, message, success."""

    def __init__(self, **fields):
        self.__dict__.update(fields)

    def __repr__(self) -> str:
        return f"OdeResult(status={self.status}, message={self.message!r}, t=[{len(self.t)} points])"


def solve_ivp(fun, t_span, y0, method="RK45", t_eval=None, dense_output=False, events=None,
              vectorized=False, args=None, **options):
    """scipy.integrate.solve_ivp (same arguments, same result) for ``method`` RK23, RK45
    or DOP853; anything else is passed to scipy's."""
    if not (isinstance(method, str) and method in _EXPLICIT) or args is not None:
        from scipy.integrate import solve_ivp as scipy_solve_ivp

        return scipy_solve_ivp(fun, t_span, y0, method=method, t_eval=t_eval, dense_output=dense_output,
                               events=events, vectorized=vectorized, args=args, **options)
    from scipy.integrate._ivp import rk
    from scipy.integrate._ivp.common import OdeSolution

    t0, tf = map(float, t_span)
    if t_eval is not None:
        t_eval, t_eval_i = _sampling(t_eval, t0, tf)
    solver = getattr(rk, method)(fun, t0, y0, tf, vectorized=vectorized, **options)
    ts, ys = ([t0], [y0]) if t_eval is None else ([], [])
    ti = [t0] if t_eval is not None and dense_output else None
    interpolants = []
    watch = None if events is None else _Events(events, t0, y0)
    status = None
    while status is None:
        message = solver.step()
        if solver.status == "finished":
            status = 0
        elif solver.status == "failed":
            status = -1
            break
        t_old, t, y = solver.t_old, solver.t, solver.y
        sol = solver.dense_output() if dense_output else None
        if sol is not None:
            interpolants.append(sol)
        if watch is not None:
            sol, stop = watch.step(solver, sol, t_old, t, y)
            if stop is not None:
                status, t = 1, stop
                y = sol(t)
        if t_eval is None:
            if len(ts) > 1 and ts[-1] == t and dense_output:
                if interpolants:              # a step of zero length: its piece is dropped
                    interpolants.pop()
            else:
                ts.append(t)
                ys.append(y)
        else:
            if solver.direction > 0:
                upto = np.searchsorted(t_eval, t, side="right")     # a t_eval equal to t is in
                here = t_eval[t_eval_i:upto]
            else:
                upto = np.searchsorted(t_eval, t, side="left")
                here = t_eval[upto:t_eval_i][::-1]
            if here.size > 0:
                if sol is None:
                    sol = solver.dense_output()
                ts.append(here)
                ys.append(sol(here))
                t_eval_i = upto
        if ti is not None:
            ti.append(t)
    message = MESSAGES.get(status, message)
    if t_eval is None:
        ts, ys = np.array(ts), np.vstack(ys).T
    elif ts:
        ts, ys = np.hstack(ts), np.hstack(ys)
    dense = None
    if dense_output:
        dense = OdeSolution(ts if t_eval is None else ti, interpolants, alt_segment=False)
    t_events = y_events = None
    if watch is not None:
        t_events = [np.asarray(v) for v in watch.t_events]
        y_events = [np.asarray(v) for v in watch.y_events]
    return OdeResult(t=ts, y=ys, sol=dense, t_events=t_events, y_events=y_events, nfev=solver.nfev,
                     njev=solver.njev, nlu=solver.nlu, status=status, message=message, success=status >= 0)


def _sampling(t_eval, t0: float, tf: float):
    """``t_eval`` checked as scipy checks it, in increasing order, and the index the
    sampling starts from (the end of the array when integrating backwards)."""
    t_eval = np.asarray(t_eval)
    if t_eval.ndim != 1:
        raise ValueError("`t_eval` must be 1-dimensional.")
    if np.any(t_eval < min(t0, tf)) or np.any(t_eval > max(t0, tf)):
        raise ValueError("Values in `t_eval` are not within `t_span`.")
    d = np.diff(t_eval)
    if tf > t0 and np.any(d <= 0) or tf < t0 and np.any(d >= 0):
        raise ValueError("Values in `t_eval` are not properly sorted.")
    if tf > t0:
        return t_eval, 0
    return t_eval[::-1], t_eval.shape[0]


class _Events:
    """The event functions of one integration: their attributes (``terminal``: True or a
    count of occurrences that ends it; ``direction``), their last values, the roots found."""

    def __init__(self, events, t0, y0):
        self.events = (events,) if callable(events) else tuple(events)
        k = len(self.events)
        self.max_events, self.direction = np.empty(k), np.empty(k)
        for i, event in enumerate(self.events):
            terminal = getattr(event, "terminal", None)
            self.direction[i] = getattr(event, "direction", 0)
            if terminal is None or terminal == 0:
                self.max_events[i] = np.inf
            elif int(terminal) == terminal and terminal > 0:
                self.max_events[i] = terminal
            else:
                raise ValueError("The `terminal` attribute of each event must be a boolean or positive integer.")
        self.count = np.zeros(k)
        self.g = [event(t0, y0) for event in self.events]
        self.t_events = [[] for _ in range(k)]
        self.y_events = [[] for _ in range(k)]

    def step(self, solver, sol, t_old, t, y):
        """After a step from t_old to t: record the roots of the events that changed sign
        (in their direction); returns (the step's dense output or ``sol``, the time of a
        terminal event that ends the integration or None)."""
        g_new = [event(t, y) for event in self.events]
        active = self._active(g_new)
        stop = None
        if active.size > 0:
            if sol is None:
                sol = solver.dense_output()
            self.count[active] += 1
            active, roots, terminate = self._roots(sol, active, t_old, t)
            for e, te in zip(active, roots):
                self.t_events[e].append(te)
                self.y_events[e].append(sol(te))
            if terminate:
                stop = roots[-1]
        self.g = g_new
        return sol, stop

    def _active(self, g_new) -> np.ndarray:
        g, g_new = np.asarray(self.g), np.asarray(g_new)
        up = (g <= 0) & (g_new >= 0)
        down = (g >= 0) & (g_new <= 0)
        d = self.direction
        return np.nonzero(up & (d > 0) | down & (d < 0) | (up | down) & (d == 0))[0]

    def _roots(self, sol, active, t_old, t):
        """The roots of the active events on [t_old, t]; where one of them reaches its
        count, those up to the first such root in the direction of integration."""
        roots = np.asarray([_brent(lambda s, ev=self.events[e]: ev(s, sol(s)), t_old, t) for e in active])
        full = self.count[active] >= self.max_events[active]
        if not np.any(full):
            return active, roots, False
        order = np.argsort(roots) if t > t_old else np.argsort(-roots)
        active, roots = active[order], roots[order]
        last = np.nonzero(self.count[active] >= self.max_events[active])[0][0]
        return active[:last + 1], roots[:last + 1], True


def _brent(f, a: float, b: float) -> float:
    """The zero of f on [a, b] by scipy's compiled Brent method, with solve_ivp's
    xtol = rtol = 4·eps and brentq's defaults (100 iterations; a NaN value stops it with
    ValueError).  ``scipy.optimize.brentq`` itself imports scipy.optimize's minimizers for
    its result type; where the compiled routine is not where this scipy had it, brentq
    is called."""
    try:
        from scipy.optimize import _zeros

        core = _zeros._brentq
    except (ImportError, AttributeError):
        core = None
    if core is None:
        from scipy.optimize import brentq

        return brentq(f, a, b, xtol=4 * EPS, rtol=4 * EPS)

    def checked(x):
        fx = f(x)
        if np.isnan(fx):
            raise ValueError(f"The function value at x={x} is NaN; solver cannot continue.")
        return fx
    return core(checked, a, b, 4 * EPS, 4 * EPS, 100, (), False, True)
