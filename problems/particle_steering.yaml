name: particle_steering
title: "Particle steering (COPS 3.0): x'' = 100 cos u, y'' = 100 sin u, |u| <= pi/2, from rest to y = 5, x' = 45, y' = 0 with x free: the linear tangent law"
states: [x, y, vx, vy]
controls: [u]
dynamics:
  x: vx
  y: vy
  vx: 100*cos(u)
  vy: 100*sin(u)
bounds:
  u: [-pi/2, pi/2]
initial: {x: 0, y: 0, vx: 0, vy: 0}
final:   {y: 5, vx: 45, vy: 0}
solver:
  tf0: 1
literature:
  - {method: "Independent shooting", tf: 0.5545708783346032, source: "tests/analytic.py steering_optimum: shooting on the textbook conditions (p_x = 0, p_y and p_vx constant, p_vy' = -p_y, u = atan2(-p_vy, -p_vx)) at rtol 1e-13", expect: true}
  - {method: "COPS 3.0 (Dolan, More, Munson); Betts 10.73", tf: 0.554570879, source: "collocation"}
