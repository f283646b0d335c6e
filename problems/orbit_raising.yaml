name: orbit_raising
title: "Low-thrust orbit raising (Bryson & Ho 2.5) in least time: the mass falls with t, the thrust angle phi is the control"
states: [r, u, v]
controls: [phi]
constants: {T: 0.1405, mdot: 0.0749, rf: 1.5237}
definitions:
  m: 1 - mdot*t
dynamics:
  r: u
  u: v**2/r - 1/r**2 + T*sin(phi)/m
  v: -u*v/r + T*cos(phi)/m
bounds:
  phi: [-pi, pi]
initial: {r: 1, u: 0, v: 1}
final:   {r: rf, u: 0, v: 1/sqrt(rf)}
solver:
  tf0: 5
literature:
  - {method: "Independent shooting", tf: 3.3155671365849506, source: "tests/analytic.py orbit_raising_optimum: shooting on the textbook conditions (phi = atan2(-p_u, -p_v), H(tf) = 0) at rtol 1e-13", expect: true}
  - {method: "Bryson & Ho, Applied Optimal Control, 2.5", tf: 3.3155, source: "about 193 days"}
