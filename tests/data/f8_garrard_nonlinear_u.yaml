name: f8_garrard_nonlinear_u
title: 'F-8 (Garrard model, paper §4.4 coefficients) from alpha(0) = 0.3599 rad: its
  bang-bang extremal fails the minimum condition (f has u**2 and u**3 terms)'
states:
- x1
- x2
- x3
controls:
- u
units:
  x1: rad
  x2: rad
  x3: rad/s
  u: rad
  t: s
constants:
  c13: 0.0892
dynamics:
  x1: -0.877*x1 + x3 - c13*x1*x3 + 0.47*x1**2 - 0.019*x2**2 - x1**2*x3 + 3.846*x1**3
    - 0.215*u + 0.28*x1**2*u + 0.47*x1*u**2 + 0.63*u**3
  x2: x3
  x3: -4.208*x1 - 0.396*x3 - 0.47*x1**2 - 3.564*x1**3 - 20.967*u + 6.265*x1**2*u +
    46*x1*u**2 + 61.4*u**3
bounds:
  u:
  - -0.05236
  - 0.05236
initial:
  x1: 0.3599
  x2: 0
  x3: 0
final:
  x1: 0
  x2: 0
  x3: 0
linear_model:
  A:
  - - -0.891
    - 0
    - 0.954
  - - 0
    - 0
    - 1
  - - -4.23
    - 0
    - -0.4
  B:
  - - -0.424
  - - 0
  - - -20.895
solver:
  tf0: 10
  R:
  - 1
