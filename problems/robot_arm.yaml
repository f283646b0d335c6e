name: robot_arm
title: Robot arm (paper §4.2, eqs 26-30)
states: [rho, theta, phi, rho_dot, theta_dot, phi_dot]
controls: [u1, u2, u3]
# the angles; the paper gives no unit for rho, L or the controls
units: {theta: rad, phi: rad, theta_dot: rad/s, phi_dot: rad/s}
constants:
  L: 5
definitions:
  I_phi: ((L - rho)**3 + rho**3) / 3
  I_theta: I_phi * sin(phi)**2
dynamics:
  rho: rho_dot
  theta: theta_dot
  phi: phi_dot
  rho_dot: u1 / L
  theta_dot: u2 / I_theta
  phi_dot: u3 / I_phi
bounds:
  u1: [-1, 1]
  u2: [-1, 1]
  u3: [-1, 1]
initial: {rho: 4.5, theta: 0, phi: pi/4, rho_dot: 0, theta_dot: 0, phi_dot: 0}
final:   {rho: 4.5, theta: 2*pi/3, phi: pi/4, rho_dot: 0, theta_dot: 0, phi_dot: 0}
solver:
  tf0: 20
  R: [1, 1, 1]
literature:
  - {method: "Direct method", tf: 9.14101, source: "paper ref. [4]"}
  - {method: "Paper", tf: 9.14123, source: "paper §4.2"}
  - {method: "Best known (expected)", tf: 9.140911745914964, source: "independent switching-time shooting (tests/data/references.json)", expect: true}
