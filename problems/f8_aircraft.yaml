name: f8_aircraft
title: "F-8 aircraft as printed in the paper (§4.4, eqs 33-37; x1*x3 coefficient 0.0088). The published times in Table 2 were computed with the standard 0.088 model: compare them with f8_aircraft_garrard"
states: [x1, x2, x3]
controls: [u]
# angle of attack, pitch angle, pitch rate, tail deflection (|u| <= 0.05236 rad = 3 deg)
units: {x1: rad, x2: rad, x3: rad/s, u: rad, t: s}
constants:
  c13: 0.0088
dynamics:
  x1: -0.877*x1 + x3 - c13*x1*x3 + 0.47*x1**2 - 0.019*x2**2 - x1**2*x3 + 3.846*x1**3 - 0.215*u + 0.28*x1**2*u + 0.47*x1*u**2 + 0.63*u**3
  x2: x3
  x3: -4.208*x1 - 0.396*x3 - 0.47*x1**2 - 3.564*x1**3 - 20.967*u + 6.265*x1**2*u + 46*x1*u**2 + 61.4*u**3
bounds:
  u: [-0.05236, 0.05236]
initial: {x1: 0.4655, x2: 0, x3: 0}
final:   {x1: 0, x2: 0, x3: 0}
linear_model:            # eq. 37
  A: [[-0.891, 0, 0.954], [0, 0, 1], [-4.230, 0, -0.400]]
  B: [[-0.424], [0], [-20.895]]
solver:
  tf0: 10
  R: [1]
literature:
  - {method: "STC (Kaya & Noakes 1996)", tf: 6.3867, source: "paper Table 2, ref. [20]"}
  - {method: "CPET (Lee et al. 1997)", tf: 6.0350, source: "paper Table 2, ref. [21]"}
  - {method: "TOS (Kaya & Noakes 2003)", tf: 5.74217, source: "paper Table 2, ref. [19]"}
  - {method: "Combined (Xie & Kunisch 2005)", tf: 5.72994, source: "paper Table 2, ref. [23]"}
  - {method: "Two-Phase (Huang & Tseng 2006)", tf: 5.7422, source: "paper Table 2, ref. [22]"}
  - {method: "Paper (proposed method)", tf: 5.71949, source: "paper Table 2"}
  - {method: "Best known (expected)", tf: 3.8089154859107, source: "global optimum, independent shooting (tests/data/references.json)", expect: true}
