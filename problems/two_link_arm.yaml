name: two_link_arm
title: "Planar two-link arm, unit point masses at the tips, unit lengths, no gravity, |tau_i| <= 1: rest at (0, 0) to rest at (pi/2, pi/2)"
states: [q1, q2, w1, w2]
controls: [tau1, tau2]
# joint angles; masses, lengths and time are normalized (no units)
units: {q1: rad, q2: rad}
# M(q2) wdot = tau - h(q2, w),
#   M = [[3 + 2 cos q2, 1 + cos q2], [1 + cos q2, 1]],  det M = 2 - cos(q2)**2
#   h = (-sin q2 (2 w1 w2 + w2**2), sin q2 w1**2)
definitions:
  c2: cos(q2)
  s2: sin(q2)
  det: 2 - c2**2
  Minv11: 1 / det
  Minv12: -(1 + c2) / det
  Minv22: (3 + 2*c2) / det
  h1: -s2 * (2*w1*w2 + w2**2)
  h2: s2 * w1**2
dynamics:
  q1: w1
  q2: w2
  w1: Minv11 * (tau1 - h1) + Minv12 * (tau2 - h2)
  w2: Minv12 * (tau1 - h1) + Minv22 * (tau2 - h2)
bounds:
  tau1: [-1, 1]
  tau2: [-1, 1]
initial: {q1: 0, q2: 0, w1: 0, w2: 0}
final:   {q1: pi/2, q2: pi/2, w1: 0, w2: 0}
solver:
  tf0: 6
  R: [1, 1]
literature:
  - {method: "Best known (expected)", tf: 3.913734164180154, source: "independent direct solve + switching-time refinement (bench/reference_direct.py)", expect: true}
