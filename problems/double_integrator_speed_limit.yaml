name: double_integrator_speed_limit
title: "Double integrator with a speed limit |v| <= 0.5: accelerate, cruise at the limit, brake"
states: [x, v]
controls: [u]
dynamics:
  x: v
  v: u
bounds:
  u: [-1, 1]
constraints:
  - "-0.5 <= v <= 0.5"
initial: {x: -1, v: 0}
final:   {x: 0, v: 0}
solver:
  tf0: 4
literature:
  - {method: "Closed form", tf: 2.5, source: "accelerate for 0.5, cruise 1.5 at v = 0.5, brake for 0.5: tf = D/V + V/A", expect: true}
