name: spacecraft_slew_q4
title: "The 180 deg slew of problems/spacecraft_slew.yaml in the regular form: q4(tf) = 0 fixed, q3 free (q3 = +-1 on |q| = 1)"
states: [q1, q2, q3, q4, w1, w2, w3]
controls: [u1, u2, u3]
# qdot = 1/2 Omega(w) q, q = (q1, q2, q3) vector part, q4 scalar part:
# a constant rate w3 about z gives q3 = sin(theta/2), q4 = cos(theta/2), theta = w3 t.
dynamics:
  q1: ( w1*q4 - w2*q3 + w3*q2) / 2
  q2: ( w1*q3 + w2*q4 - w3*q1) / 2
  q3: (-w1*q2 + w2*q1 + w3*q4) / 2
  q4: (-w1*q1 - w2*q2 - w3*q3) / 2
  w1: u1
  w2: u2
  w3: u3
bounds:
  u1: [-1, 1]
  u2: [-1, 1]
  u3: [-1, 1]
initial: {q1: 0, q2: 0, q3: 0, q4: 1, w1: 0, w2: 0, w3: 0}
# q3 is left free.  The straight line (free states kept at x0) keeps q3 = 0 and so
# shrinks |q| to 0.71 halfway; IPOPT finds no solution from it, and the linear model
# is uncontrollable.  A rollout under bound controls held for tf0 = 6 spins the body
# up for several turns: toc once reported that winding extremal (8.7767) converged.
final:   {q1: 0, q2: 0, q4: 0, w1: 0, w2: 0, w3: 0}
solver:
  tf0: 6
  R: [1, 1, 1]
