name: jerk_limited_move
title: "Jerk-limited rest-to-rest move of 5: |j| <= 2, |a| <= 1, |v| <= 1 (the seven-segment profile)"
states: [x, v, a]
controls: [j]
dynamics:
  x: v
  v: a
  a: j
bounds:
  j: [-2, 2]
constraints:
  - "-1 <= a <= 1"
  - "-1 <= v <= 1"
initial: {x: 0, v: 0, a: 0}
final:   {x: 5, v: 0, a: 0}
solver:
  tf0: 8
literature:
  - {method: "Closed form", tf: 6.5, source: "seven segments, tf = D/V + V/A + A/J = 5 + 1 + 0.5", expect: true}
