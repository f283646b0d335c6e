name: f8_pitch_capture
title: "Garrard & Jordan F-8 model: from 20 deg angle of attack to a 0.1 rad pitch angle at rest, tail bound 4 deg"
states: [x1, x2, x3]
controls: [u]
constants:
  c13: 0.088
dynamics:
  x1: -0.877*x1 + x3 - c13*x1*x3 + 0.47*x1**2 - 0.019*x2**2 - x1**2*x3 + 3.846*x1**3 - 0.215*u + 0.28*x1**2*u + 0.47*x1*u**2 + 0.63*u**3
  x2: x3
  x3: -4.208*x1 - 0.396*x3 - 0.47*x1**2 - 3.564*x1**3 - 20.967*u + 6.265*x1**2*u + 46*x1*u**2 + 61.4*u**3
bounds:
  u: [-0.0698, 0.0698]
initial: {x1: 0.349, x2: 0, x3: 0}
final:   {x1: 0, x2: 0.1, x3: 0}
solver:
  tf0: 10
