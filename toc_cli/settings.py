"""Every tuning constant of toc's numerics, in one place.

Each stage takes its frozen tuning object explicitly (``loop``, ``structure``,
``finish``, ``handoff``, ``verify``, ``search``); :data:`DEFAULT` holds the
values toc uses, and :func:`as_dict` writes them into every result file
(``settings.tuning``).  Every field says its unit and why it has its value.
Fractions "of tf" are relative to the final time of the solution at hand;
"scaled" misses are relative to 1 + max(|x0|, |xf|).

The paper's own parameters (α, δ, β of Fig. 1, R, tf0, the collocation
tolerance, sign_k of eq. 32) are not here: they are the problem's, set in the
YAML ``solver`` section.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

#: × max(|x0|, |xf|, 1): an iterate (BVP Newton, finish) or integration whose states
#: exceed this box has diverged; it ends at once instead of refining around a blow-up.
X_MAX_FACTOR = 1e3


@dataclass(frozen=True)
class LoopTuning:
    """The Fig. 1 loop (toc_cli.loop.fig1) and what prepares it (toc_cli.solve.pipeline)."""

    #: See :data:`X_MAX_FACTOR`.
    x_max_factor: float = X_MAX_FACTOR
    #: Scaled boundary-condition residual above which solve_bvp's "success" is refused.
    bc_tol: float = 1e-6
    #: Intervals of the uniform grid on which eq. 21's rates and the interior
    #: fraction are evaluated (independent of the adaptive mesh).
    rate_grid: int = 1000
    #: Floor of the ratios Λ_i / max Λ in eq. 23 (keeps R positive definite).
    r_floor: float = 1e-6
    #: Mesh pruning: a node is dropped when the chord of its kept neighbours
    #: reproduces every component to this fraction of its range ...
    prune_rel: float = 1e-4
    #: ... unless fewer than this many nodes would remain.
    prune_keep_min: int = 50
    #: Fast strategy: an attempt's mesh may grow to this multiple of the last accepted one ...
    node_growth: float = 2.0
    #: ... but never below this many nodes (an infeasible tf otherwise refines to max_nodes).
    min_node_cap: int = 500
    #: Fast strategy, steps from a feasible solution: one mesh refinement that multiplies
    #: the nodes by more than this means Newton's method failed on most of the mesh, and
    #: the attempt ends there (solve_bvp would solve again on the tripled mesh first).
    refine_growth: float = 2.5
    #: Fraction of a control's range from a bound within which it counts as at the bound.
    at_bound: float = 0.05
    #: A failed solve is retried by κ homotopy only while some control is away from
    #: its bounds for more than this fraction of tf (sticking arcs change topology;
    #: a mostly saturated control's failure is taken at its word).
    homotopy_interior: float = 0.2
    #: Most continuation steps in κ (eq. 32) of one homotopy.
    max_kappa_steps: int = 12
    #: First κ of the homotopy, as a fraction of eq. 32's κ: at tf0, and later.
    kappa_start_tf0: float = 0.01
    kappa_start: float = 0.1
    #: Homotopy step in log10 κ: first, largest, and smallest before giving up (decades).
    kappa_step: float = 0.5
    kappa_step_max: float = 1.0
    kappa_step_min: float = 1e-2
    #: Fast strategy on sign() problems: the loop first runs on eq. 32's κ times this
    #: (a softer smoothing has easier TPBVPs and the same switching structure,
    #: which is all the finish, on the true sign(), needs from the loop).
    fast_kappa_scale: float = 0.1
    #: Times solver.tf0 is doubled when the TPBVP has no solution at tf0 itself.
    max_tf0_doublings: int = 4
    #: Warm-start controls beyond this multiple of a bound trigger a warning.
    bound_warn_ratio: float = 2.0
    #: δ within this fraction above α counts as δ <= α (round-off of the δ/β divisions).
    alpha_slack: float = 1e-9
    #: Relative tolerance of the Riccati integration of the warm start (eqs 14–16).
    warm_rtol: float = 1e-8
    #: TPBVPs of at most this many equations (2n) are solved with a banded LU
    #: (toc_cli.loop.collocation), larger ones with scipy's solve_bvp (sparse LU).  Measured
    #: on chains of integrators: the band is 2.2x faster at 36 equations, slower at 48.
    banded_max_equations: int = 40


@dataclass(frozen=True)
class StructureTuning:
    """Reading a switching structure from a sampled control (toc_cli.model.structure)."""

    #: Fraction of the range from a bound within which a control counts as at the bound.
    at_bound: float = 0.05
    #: Largest fraction of tf a control may spend away from its bounds to count as bang-bang.
    max_interior: float = 0.1
    #: An excursion from a bound reaching this fraction of the way to the midpoint
    #: without crossing it is read as a short opposite arc being born.
    bump: float = 0.5
    #: Shortest run (fraction of tf) of a control at one level when reading singular arcs;
    #: shorter ones are a coarse mesh's blurred junctions and join a neighbour.
    min_singular_run: float = 0.03
    #: For a control with an interior law (toc_cli.model.interior): within this fraction of
    #: its range from a bound it is at the bound.  A smooth interior control comes close to a
    #: bound without reaching it (the linear tangent law), so at_bound's band would read its
    #: ends as bang arcs; IPOPT puts an active bound within direct.bound_snap of it.
    interior_at_bound: float = 1e-3
    #: Length (fraction of tf) of the bang arcs that the direct reading's variants add
    #: at the ends of a singular structure (structure.with_short_end_arcs): a third of
    #: min_singular_run, shorter than any run the reading itself keeps.
    short_end_arc: float = 0.01
    #: Uniform points on which a loop solution's control is sampled to read it.
    samples: int = 20001
    #: Intervals of the piecewise-constant copy of the loop's own control (each at the
    #: mean of its samples) that the "own controls" entry moves onto the target: on the
    #: F-8 to a pitch angle, 100 / 200 / 400 put tf 1.0e-4 / 3.0e-5 / 1.2e-5 (relative)
    #: above the loop's, in 0.7 / 1.0 / 2.8 s.
    own_control_intervals: int = 200


@dataclass(frozen=True)
class FinishTuning:
    """The switching-time optimizer (toc_cli.finish.switching): min tf s.t. x(tf; z) = x_f."""

    #: Terminal tolerance on ‖x(tf) − x_f‖ (state units) of the KKT Newton ...
    tol: float = 1e-10
    #: ... and the miss (state units) a finished control may keep after the polish and
    #: the degenerate-arc removal: 100 × tol, still 100 × below verify.terminal_tol.
    accept_miss: float = 1e-8
    #: Integration tolerance of the last iterations (looser ones while far off).
    rtol: float = 1e-12
    #: atol of every integration, as a fraction of its rtol.
    atol_ratio: float = 0.1
    #: Integration tolerances of the KKT Newton while its merit is above 1e-3, above 1e-6.
    rtol_far: float = 1e-8
    rtol_near: float = 1e-10
    merit_far: float = 1e-3
    merit_near: float = 1e-6
    #: See :data:`X_MAX_FACTOR`.
    x_max_factor: float = X_MAX_FACTOR
    #: Integration tolerance of the SLSQP fallback (whatever the finish's own rtol).
    slsqp_rtol: float = 1e-12
    #: Refits after removing arcs that shrank to nothing.
    max_refits: int = 6
    #: Iterations of one KKT Newton run.
    max_newton: int = 20
    #: An iterate with tf beyond this multiple of its start's tf counts as diverged
    #: (it would only integrate for long).
    tf_horizon: float = 10.0
    #: Events of sign arguments that vanish at the target are not applied in this
    #: last fraction of tf while iterating (toc_cli.flow.integrate_arcs).
    end_guard: float = 0.03
    #: A full Newton step may raise the merit by up to this factor (not twice in a row).
    nonmonotone: float = 3.0
    #: Newton gives up after this many steps in a row damped to λ <= stall_lambda.
    stall_steps: int = 2
    stall_lambda: float = 0.125
    #: Smallest λ of the backtracking (accepted even without descent) and the one that fails.
    lambda_accept: float = 0.05
    lambda_fail: float = 1e-3
    #: Newton stops when |c| < tol × this, |g| < tol × the next, max|dz| < tol × the third × tf.
    stop_c: float = 1e-2
    stop_g: float = 10.0
    stop_dz: float = 0.1
    #: After max_newton iterations, |c| and |g| below these are good enough for the polish ...
    done_c: float = 1e-8
    done_g: float = 1e-6
    #: ... and below these, close enough for a fresh Newton start from there.
    near_c: float = 1e-4
    near_g: float = 1e-2
    #: Forward-difference step of the Hessian: max(hess_min, √rtol × hess_sqrt) × max(1, tf).
    hess_min: float = 1e-7
    hess_sqrt: float = 0.1
    #: SR1 update skipped when |rᵀs| < this × |r||s|.
    sr1_skip: float = 1e-8
    #: Arcs shorter than this fraction of tf are merged after a fit ...
    merge_arc: float = 1e-7
    #: ... and arcs shorter than this fraction of tf are tried removed after convergence;
    #: the fewer-arc solution is kept when its tf is at most this fraction above.
    degenerate_arc: float = 1e-3
    degenerate_slack: float = 1e-12
    #: Restoration: minimum-norm steps onto x(tf) = x_f before the KKT Newton, each
    #: changing no time by more than restore_step × tf and going at most
    #: restore_frac of the way to reordering the switches; at integration rtol_far.
    restore_iters: int = 4
    restore_step: float = 0.1
    restore_frac: float = 0.9
    #: A restoration that reaches this miss stops early.
    restore_done: float = 1e-8
    #: Minimum-norm Newton steps of the final polish of x(tf) = x_f.
    polish_iters: int = 8
    #: SLSQP fallback: iterations and ftol.
    slsqp_maxiter: int = 200
    slsqp_ftol: float = 1e-15
    #: Switch times may be out of order by this much (round-off) in a result.
    order_slack: float = 1e-12
    #: Feasibility stage of a multistart seed: integration rtol and atol/rtol,
    #: least-squares tolerances and evaluations, how far from 0 and T the switch times start.
    feasible_rtol: float = 1e-9
    feasible_atol_ratio: float = 1e-2
    feasible_lsq_tol: float = 1e-14
    feasible_nfev: int = 40
    feasible_margin: float = 1e-9
    #: A feasibility stage that leaves a larger miss than this rejects the seed.
    feasible_miss: float = 1e-6
    #: Most friction events in one integration (chattering at a zero velocity).
    max_events: int = 200
    #: Abnormal extremals (p₀ = 0, toc_cli.finish.switching._abnormal): tried from an
    #: iterate whose S has a singular value ratio below abnormal_trigger; Gauss-Newton
    #: iterations; converged when |F| < tol × stop_c; kept only where the solution is
    #: isolated (condition number of its Jacobian below abnormal_cond) and, after a
    #: normal fit, within abnormal_gap (relative) of its tf.
    abnormal_trigger: float = 1e-3
    #: An SLSQP iterate tries it when also its miss is below this (× 1 + max |boundary value|).
    abnormal_near: float = 1e-4
    abnormal_iters: int = 12
    abnormal_cond: float = 1e8
    abnormal_gap: float = 1e-4


@dataclass(frozen=True)
class HandoffTuning:
    """The fast strategy's hand-off from the loop to the finish (toc_cli.solve.pipeline)."""

    #: Largest fraction of tf a control may be away from its bounds for the hand-off to try.
    max_interior: float = 0.75
    #: Give up on a structure that needs a tf this fraction above the loop's ...
    tf_cap: float = 0.02
    #: ... or still misses the target by this much (scaled) after the restoration
    #: (right structures reach ~1e-5 or less).
    restore_miss: float = 1e-3
    #: Iterations of the hand-off's KKT Newton (no SLSQP: the loop goes on instead).
    max_newton: int = 10
    #: A structure (or bumped structure) that failed is tried again once the loop's tf is
    #: this fraction lower than at its last try.
    retry: float = 0.01
    #: The loop stops once the direct candidate (evaluated on the other core) is a verified
    #: extremal more than this fraction below the loop's tf: the hand-off would finish a
    #: structure near the loop's tf (within tf_cap above it; a few % below in practice), a
    #: candidate that loses to the direct one.  None: the loop never yields.
    yield_margin: float | None = 0.2
    #: A loop step (its BVP solves, seconds) at least this long offers its solution to the
    #: hand-off before the first failure too: where one BVP solve costs seconds (a chain
    #: of 40 integrators: 80 equations, 6 to 30 s), a finish attempt costs less than the
    #: steps it can save.
    early_step_seconds: float = 5.0


@dataclass(frozen=True)
class VerifyTuning:
    """Replay and necessary conditions (toc_cli.check.replay, toc_cli.check.necessary) and acceptance."""

    #: Terminal miss ‖x(tf) − x_f‖ (state units) below which a replayed control is verified.
    terminal_tol: float = 1e-8
    #: Replay integration tolerances (DOP853).
    rtol: float = 1e-11
    atol: float = 1e-12
    #: Most restarts at sign() zero crossings in one control segment.
    max_restarts: int = 200
    #: Round-off guards of the replay, as fractions of max(1, tf): a segment shorter
    #: than the first is done; an event within the second of the start is the one
    #: just passed, and the integration steps the third past it.
    segment_eps: float = 1e-14
    start_event_eps: float = 1e-12
    step_past: float = 1e-9
    #: Uniform points (plus the switch times) on which a replay is stored.
    grid_points: int = 2001
    #: A tabulated (loop) control is replayed with steps of at most tf / this.
    loop_steps: int = 4000
    #: Bounds of one replay: right-hand side evaluations (count; a loop control of a seed
    #: problem takes up to ~70 000) and wall seconds. A smoothed control replayed on sign()
    #: dynamics can chatter on a switching surface for minutes; at a bound the replay
    #: stops and is not verified (Replay.stopped names the bound).
    replay_max_rhs: int = 500_000
    replay_max_seconds: float = 60.0
    #: Time points of the costate sweep of the necessary-condition check, and the
    #: tolerances of its integrations (forward with sensitivities, backward costate).
    costate_points: int = 2001
    necessary_rtol: float = 1e-12
    #: Bound of the costate sweep: right-hand side evaluations on one piece (about
    #: 10 s); beyond it the necessary conditions are reported not checked.
    sweep_max_rhs: int = 1_000_000
    necessary_atol: float = 1e-13
    #: Singular values of ∂x(tf)/∂z below this × the largest are zero when the
    #: multipliers ν (the costates at tf) are computed (a degenerate terminal condition).
    multiplier_rcond: float = 1e-10
    #: ∂x(tf)/∂z of the fixed states whose smallest singular value is below this × the
    #: largest is rank-deficient: a terminal condition degenerate at the answer
    #: (toc_cli.necessary.check_necessary takes the costate at tf over every state then).
    degenerate_ratio: float = 1e-4
    #: Candidate control values per control at which "u minimizes H" is checked.
    minimizer_levels: int = 21
    #: H(v) < H(u) − this × (1 + |H|) counts as a better control value.
    minimizer_tol: float = 1e-6
    #: Points within this fraction of tf of a switch are not checked for the minimizer.
    switch_window: float = 2e-3
    #: Consistent when max − min of H is below this, and σ at every switch is below
    #: the next (relative to σ's range).
    hamiltonian_spread: float = 1e-5
    sigma_at_switch: float = 1e-3
    #: max |σ_i| over [0, tf] (H units, p0 = 1) below which control i does not set tf
    #: (non-unique): round-off of an exact extremal is ~1e-15, a control that matters O(1).
    non_unique_sigma: float = 1e-9
    #: Largest |∂H/∂u_i| accepted on an interior arc (absolute: H = 1 + pᵀf is scaled by
    #: the cost of time), and the least ∂²H/∂u_i² is held to −glc_tol (Legendre–Clebsch).
    interior_gradient: float = 1e-6
    #: Least value of the generalized Legendre–Clebsch quantity accepted on a singular arc
    #: (it must be ≥ 0; this much below is round-off).
    glc_tol: float = 1e-8
    #: A finished tf more than this fraction above the loop's is a wrong local solution
    #: (not for sign() problems whose necessary conditions hold: the loop solved eq. 32).
    loop_tf_slack: float = 1e-3
    #: A candidate replaces the current answer only when faster by this fraction of tf.
    improvement: float = 1e-9
    #: An accepted candidate whose tf differs from the answer's by more than this
    #: (relative to max(1, tf)) ended at another extremal: the message names it.
    other_extremal: float = 1e-6
    #: The eq. 32 comparison finish: terminal and integration tolerances, and the
    #: integration tolerance of its restoration and first Newton steps (FinishTuning's
    #: ``rtol_far``; it tightens to ``smoothed_rtol`` before converging).  The steep atan
    #: makes each integration of this model costly: on the spring-mass 1e-6 there took
    #: the comparison from 0.163 s to 0.118 s, and its tf moved by 3e-16.
    smoothed_tol: float = 1e-9
    smoothed_rtol: float = 1e-9
    smoothed_rtol_far: float = 1e-6
    #: Seconds a background job (another core) may take before it counts as failed.
    background_timeout: float = 600.0


@dataclass(frozen=True)
class SearchTuning:
    """Global search (toc_cli.candidates.multistart) and the sweep's neighbour seeds (toc_cli.commands.sweep)."""

    #: Fractions of the loop's tf tried as a seed's final time (a better optimum is shorter).
    t_fractions: tuple[float, ...] = (0.85, 0.7, 0.55, 1.0)
    #: Switch counts tried per control: with one control, and with several.
    k_single: int = 6
    k_multi: int = 3
    #: Random arc-length weights are drawn uniformly from this interval.
    jitter: tuple[float, float] = (0.3, 1.7)
    #: Length of the extra arc of a sweep neighbour seed, as a fraction of tf.
    extra_arc: float = 0.02
    #: Where nothing is accepted, the direct NLP from random bang-bang rollouts
    #: (toc_cli.candidates.direct.rollout_search): how many at most, within how many
    #: seconds, their T as fractions of the best tf so far, switches per control at most.
    rollouts: int = 40
    rollout_seconds: float = 20.0
    rollout_spread: tuple[float, float] = (0.7, 1.3)
    rollout_switches: int = 4
    #: A rollout solution whose own (mesh) control, replayed on the original dynamics,
    #: misses the target by more than this fraction of 1 + the boundary values' largest
    #: is a mesh artefact (coarse intervals over stiff dynamics), and is not read.
    rollout_replay_miss: float = 0.05
    #: Wall seconds the evaluations of one source's readings may take together (the
    #: direct candidate's, the rollouts', one own control): a reading of a stiff or
    #: spurious solution can take minutes of finish iterations.
    evaluation_seconds: float = 60.0
    #: Two structures with the same arc values whose switch times agree within this
    #: fraction of tf finish at the same extremal (the second is not finished again).
    same_switch: float = 0.05


@dataclass(frozen=True)
class DirectTuning:
    """The direct collocation candidate (toc_cli.candidates.direct, CasADi + IPOPT)."""

    #: Mesh intervals: coarse, the direct solution only has to reveal the switching structure.
    intervals: int = 40
    #: Degree of the Legendre collocation polynomial on each interval.
    degree: int = 3
    #: IPOPT's tolerance and iteration limit.
    tol: float = 1e-8
    max_iter: int = 1000
    #: Wall-time budget of the whole direct stage (s): IPOPT's max_cpu_time, and no
    #: second guess once it is spent.  An NLP with constraint rows is also stopped at the
    #: stage's remaining budget (an iteration callback), so that the stage as a whole
    #: keeps it: each of its solves had max_cpu_time to itself.
    max_seconds: float = 60.0
    #: Seconds the direct job's child may take beyond max_seconds for its follow-up
    #: (the eq. 32 comparison finished from the direct structure) before it is dropped.
    follow_up_seconds: float = 60.0
    #: A control within this fraction of its range from a bound is at the bound
    #: (IPOPT's interior-point solution never sits exactly on it).
    bound_snap: float = 1e-3
    #: Kalman rank test of the linear model: singular values below this × the largest are zero.
    kalman_rtol: float = 1e-9
    #: The direct warm start of the loop: tf0 this fraction above the direct tf, and the
    #: costates scaled so the unbounded control law reaches this multiple of the bounds.
    warm_margin: float = 0.1
    warm_gain: float = 3.0
    #: The symmetry-breaking guess: constant controls this fraction of the half range
    #: off their midpoints, drawn uniformly from this seed.
    perturb: float = 0.5
    perturb_seed: int = 0
    #: Relative tolerance of the rollout guesses (states under constant bound controls).
    rollout_rtol: float = 1e-6
    #: Horizons of the rollout guesses as fractions of solver.tf0, shortest first: the
    #: first horizon from which IPOPT solves ends the stage.  After a straight-line or
    #: warm-start solution, the rollouts run at the one horizon ``rollout_after`` only
    #: (the other side of a symmetric problem; they run on the core beside the loop);
    #: 0: not after a solution (the direct-first solve, where nothing runs beside them).
    rollout_horizons: tuple = (0.25, 0.5, 1.0)
    rollout_after: float = 0.5
    #: Where no guess solves: IPOPT from the ``extremal_tries`` closest of
    #: ``extremal_rollouts`` motions of the canonical system under the control that
    #: minimizes H, each ``extremal_horizon``·tf0 long, its tf the closest approach's time
    #: × (1 + ``extremal_margin``) (toc_cli.candidates.direct.extremal_guesses); 0: none.
    extremal_rollouts: int = 32
    extremal_horizon: float = 1.5
    extremal_tries: int = 3
    extremal_margin: float = 0.2
    #: ... each solved on a transcription of this many intervals per arc of the motion
    #: (between ``intervals`` and four times as many).
    extremal_intervals_per_arc: int = 6
    #: Smallest admissible tf (keeps h = T/N positive).
    min_tf: float = 1e-3
    #: Start the time-optimal NLP from the fixed-tf minimum-energy NLP's solution at each
    #: guess's tf (a feasibility phase; the guess itself where that NLP does not solve
    #: within ``energy_max_iter`` iterations or ``energy_max_seconds``).  On for constrained
    #: problems.  The seconds bound a guess on which IPOPT's linear algebra degenerates (a
    #: bead's straight line at v = 0, where ∂f/∂θ = 0 on every node: each restoration
    #: step refactored for 0.5 s, and the phase ran into max_seconds, 69 s).
    energy_first: bool = False
    energy_max_iter: int = 150
    energy_max_seconds: float = 5.0
    #: Seconds of the time-optimal NLP started from a guess the feasibility phase could
    #: not make feasible (tried only when no feasible-started guess solved).  Where such a
    #: start solves it takes a fraction of a second (0.19 s on the held-out problems that
    #: needed one); on a problem the constraints make infeasible IPOPT's restoration on a
    #: degenerate KKT matrix refactored for 0.5–0.8 s an iteration and ran to max_seconds
    #: from each guess (110 s for two).  Constrained NLPs only (see ``max_seconds``).
    infeasible_start_seconds: float = 10.0
    #: With ``energy_first``: the best solution's tf lowered by δ while the fixed-tf
    #: minimum-energy NLP has a solution there (Fig. 1 on the direct NLP): δ from
    #: ``descent``, divided by ``descent_beta`` on a failure, until δ <= ``descent_min``.
    descent: float = 0.1
    descent_beta: float = 2.0
    descent_min: float = 0.005
    #: IPOPT's bound_relax_factor (its default; 0 on constrained problems: bounds held
    #: exactly, where the oscillator touching x >= -0.5 at rest needed 900 iterations
    #: from a feasible start, and 32 with it).
    bound_relax: float = 1e-8
    #: MUMPS's scaling of the KKT matrix (IPOPT's mumps_scaling; None: IPOPT's default,
    #: automatic).  Off: on a degenerate KKT matrix (a steering angle's straight-line
    #: guess at b = 0 under a climb limit) the default's scaling took 0.46 s an iteration,
    #: 10 iterations in the feasibility phase's 5 s, where without it the phase solved in
    #: 0.5 s; over 39 problem files (the repo's and held-out ones) the same answers, the
    #: sum of wall times 160 s against 171 s.
    mumps_scaling: int | None = 0
    #: States are boxed at this multiple of max(|x0|, |xf|, 1) (IPOPT must not wander off).
    x_box: float = 1e3


@dataclass(frozen=True)
class RoundOff:
    """Round-off guards of the piecewise integration (toc_cli.model.flow), as fractions of
    max(1, tf) unless said otherwise: not tuning, but named so that none is hidden."""

    #: An arc shorter than this is done.
    arc_eps: float = 1e-15
    #: An event within this of a piece's start is the one just flipped.
    start_event_eps: float = 1e-12
    #: A velocity that friction would hold at zero is only an error this far from the arc's end.
    stick_eps: float = 1e-9
    #: |g(x)| below this (absolute) counts as sitting on a friction surface.
    surface_eps: float = 1e-13
    #: A target value within this (absolute) of a sign argument's zero puts it on the zero.
    target_eps: float = 1e-12
    #: A sign argument that vanishes at the target and crosses zero within this of tf
    #: arrives there: the necessary-conditions check does not apply that event (its
    #: zero-length last segment and saltation at tf made ν wrong and H NaN).
    arrival_eps: float = 1e-8
    #: Default integration tolerances of the flow (DOP853): rtol, atol.
    rtol: float = 1e-12
    atol: float = 1e-13
    #: Steps one arc's DOP853 integration may take (scipy's ode ``nsteps``): a bound,
    #: not a tolerance; an arc that needs more fails as a divergence and says so.
    max_steps: int = 200_000


@dataclass(frozen=True)
class SingularTuning:
    """Singular arcs: the symbolic derivation of their laws (toc_cli.model.singular) and the
    shooting that follows laws which vary along the arc (toc_cli.finish.singular_finish)."""

    #: Highest order q of a singular arc searched for (u_i looked for up to d^{2q}σ/dt^{2q}).
    max_order: int = 3
    #: Wall-clock seconds ``toc check`` lets the derivation of one control's law take.
    check_seconds: float = 20.0
    #: Seconds a solve lets it take (its own time limit holds the alarm timer, so the
    #: derivation runs in a child process); beyond it the control gets no singular arcs.
    solve_seconds: float = 5.0
    #: sp.simplify is applied only to expressions of at most this many operations.
    simplify_max_ops: int = 40
    #: sp.cancel is applied only to expressions of at most this many operations.
    cancel_max_ops: int = 400
    #: Largest d^kσ/dt^k (operations of its p-gradient, after bounded simplification)
    #: differentiated further: beyond it sympy's time grows without bound.
    max_ops: int = 5_000
    #: Sample points of the numerical tests (zero coefficients, the H = 0 rank test).
    samples: int = 6
    #: Digits of the high-precision evaluation that decides whether a coefficient is
    #: identically zero (round-off of double precision would decide it wrongly).
    zero_digits: int = 30
    #: |value| below which a coefficient counts as zero at a sample point (at zero_digits).
    zero_tol: float = 1e-20
    #: Seed and relative spread of the sample points around the x0–x_f segment.
    sample_seed: int = 20240601
    sample_spread: float = 0.3
    #: Largest derivative (operations) quoted in a reason; larger ones are named only.
    shown_max_ops: int = 30
    #: Largest n×n minor (operations) whose determinant the H = 0 test computes.
    det_max_ops: int = 2_000
    #: Most combinations of the other controls' bang values tried in the rank test.
    max_bang_combos: int = 16
    #: An arc value farther than this fraction of the range from both bounds is a
    #: singular arc's (closer: at the bound, a bang arc).
    arc_rel: float = 1e-9
    #: Integration tolerance of the shooting (relative; atol is shoot_atol_ratio × it).
    shoot_rtol: float = 1e-12
    shoot_atol_ratio: float = 0.1
    #: Residual (max norm) below which the shooting has converged.
    shoot_tol: float = 1e-10
    #: Residual evaluations of the shooting's least squares.
    shoot_max_eval: int = 400
    #: Wall-time budget of one shooting (s): a residual integrates every arc at shoot_rtol
    #: in Python, and a 7-state law can make 400 of them last minutes.
    shoot_max_seconds: float = 30.0
    #: The same budget for the interior-arc shooting (toc_cli.model.interior) from the
    #: direct candidate: single shooting converges in well under a second on the steering
    #: problems, and where it does not (a stiff F-8 model) more time has not helped.
    interior_shoot_seconds: float = 10.0
    #: A ``numeric`` interior law (H neither trigonometric nor polynomial in u): the grid of
    #: values searched before a bounded scalar search (absolute tolerance xatol) refines
    #: the best one.
    interior_levels: int = 41
    interior_xatol: float = 1e-13


@dataclass(frozen=True)
class ConstraintTuning:
    """Problems with path or terminal constraints (toc_cli.solve.constrained)."""

    #: The direct candidate's mesh and IPOPT iteration limit there (finer than the
    #: unconstrained default: the boundary arcs and junctions are read from it; a guess
    #: that runs into a keep-out zone head on can take IPOPT's whole limit).
    intervals: int = 100
    max_iter: int = 300
    #: Reading the direct candidate's arcs: a control within ``at_bound`` of its range is
    #: at its bound; on an interval where controls are off their bounds, as many of the
    #: constraints nearest to active ride, those with |g| <= ``active`` × their scale at an
    #: end of the interval (the finish makes them exact, or fails).
    at_bound: float = 1e-3
    active: float = 1e-3
    #: The vertex reading (constraints that couple the controls, affine in them): a control
    #: within ``vertex_snap`` of its range (in every control) of a vertex of its polytope is
    #: at that vertex; farther from every vertex, its interval is no arc.
    vertex_snap: float = 0.25
    #: The face reading is also tried with each arc of free constants split into 2 … this
    #: many arcs, each with its own (a non-unique control that has to vary along its face).
    face_pieces: int = 4
    #: A state constraint with |g| <= ``held`` × its scale at both ends of ``held_run`` or
    #: more consecutive mesh intervals is ridden there (a boundary arc).
    held: float = 1e-6
    held_run: int = 3
    #: Interior arcs beside state constraints: a mesh point where g is a local maximum
    #: above −touch × its scale is a touch point of the shooting (an interior point
    #: constraint), where no run of such points is longer than ``held_run``.
    touch: float = 1e-3
    #: The junction-time problem: path-constraint samples per arc, DOP853's tolerance, and
    #: its budget (s).
    samples: int = 24
    #: A sample that is a local maximum of g stands for the maximum between its neighbours
    #: (a touch point inside an arc) where its parabola peaks above −peak_margin × scale.
    peak_margin: float = 1e-2
    rtol: float = 1e-12
    max_seconds: float = 30.0
    #: The restoration onto the constraints before SLSQP: residual evaluations at most.
    restore_evaluations: int = 60
    #: The verdict: the largest violation of a path constraint (relative to its scale) and
    #: the KKT residual an answer may have and be converged; the finished tf must agree
    #: with the direct candidate's within ``agree`` (relative; collocation enforces the
    #: constraints at its points only, so its tf may be a little lower).
    violation_tol: float = 1e-9
    kkt_tol: float = 1e-6
    agree: float = 1e-2
    #: A finished tf above the direct candidate's by more than ``refute_rtol`` (relative)
    #: is checked against the direct control with the path constraints tightened, at most
    #: ``tighten_rounds`` times, until it holds them; faster by ``refute_rtol``, it refutes
    #: the finished answer (toc_cli.solve.constrained._against_direct).
    refute_rtol: float = 1e-7
    tighten_rounds: int = 3
    #: The polish of a bang-arc answer on Pontryagin's conditions (H(tf) = 0, σ = 0 at the
    #: switches): Gauss–Newton iterations and the residual it stops at.
    polish_iterations: int = 15
    polish_tol: float = 1e-12


@dataclass(frozen=True)
class ExactTuning:
    """The exact evaluation of a linear time-invariant problem's bang-bang candidates in
    ball arithmetic (toc_cli.finish.exact_linear), where floating point cannot verify them."""

    #: Off: floating point only (the candidates it does not accept stay rejected).
    enabled: bool = True
    #: Working precision (bits) of the KKT Newton at its start, plus 6 bits per state;
    #: doubled (up to the second) where a step cannot be solved or taken at the current one.
    prec_bits: int = 192
    max_prec_bits: int = 2048
    #: Newton iterations (feasibility and KKT, each) and wall seconds of one evaluation.
    max_newton: int = 60
    max_seconds: float = 120.0
    #: The KKT residual (state units, and H and σ in H units) at which the Newton stops.
    tol: float = 1e-30
    #: A Newton step that lowers no residual above this stops the finish (the seed is too
    #: far); below it, the precision is doubled (round-off at the current one).
    stall_residual: float = 1e-12
    #: Digits of the switch times and tf that the answer reports and its replay starts from.
    digits: int = 45


@dataclass(frozen=True)
class Tuning:
    """All tuning of one solve."""

    loop: LoopTuning = field(default_factory=LoopTuning)
    structure: StructureTuning = field(default_factory=StructureTuning)
    finish: FinishTuning = field(default_factory=FinishTuning)
    handoff: HandoffTuning = field(default_factory=HandoffTuning)
    verify: VerifyTuning = field(default_factory=VerifyTuning)
    search: SearchTuning = field(default_factory=SearchTuning)
    direct: DirectTuning = field(default_factory=DirectTuning)
    roundoff: RoundOff = field(default_factory=RoundOff)
    singular: SingularTuning = field(default_factory=SingularTuning)
    constraints: ConstraintTuning = field(default_factory=ConstraintTuning)
    exact: ExactTuning = field(default_factory=ExactTuning)


DEFAULT = Tuning()


def as_dict(tuning: Tuning = DEFAULT) -> dict:
    """The tuning as plain JSON-able data (written to every result)."""
    return asdict(tuning)


@dataclass(frozen=True)
class SolveOptions:
    """What the user chose for a solve: shared by solve, batch, sweep and compare, and
    stored in every result file (``settings.options``).

    Attributes
    ----------
    finish : bool
        Run the exact bang-bang finish after the loop (``--no-finish`` turns it off).
    strategy : str
        ``fast`` (step growth, early hand-off to the finish) or ``paper`` (the verbatim Fig. 1 loop).
    multistart : int
        Starts of the global search (1: the loop's only).
    seed : int
        Random seed of the multistart.
    workers : int or None
        Processes of the multistart (None: the cores).
    overrides : tuple of str
        ``--set KEY=VALUE`` items the problem was loaded with.
    direct : bool
        Evaluate the direct collocation candidate beside the loop (fast strategy only).
    time_limit : float or None
        Seconds the solve may take (``--time-limit``); None: the problem's ``solver.time_limit``.
    """

    finish: bool = True
    strategy: str = "fast"
    multistart: int = 1
    seed: int = 0
    workers: int | None = None
    overrides: tuple[str, ...] = ()
    direct: bool = True
    time_limit: float | None = None
    tuning: Tuning = DEFAULT

    STRATEGIES = ("fast", "paper")

    def as_dict(self) -> dict:
        """The options without the tuning (which :func:`as_dict` writes on its own)."""
        d = asdict(self)
        d.pop("tuning")
        d["overrides"] = list(self.overrides)
        return d

