name: zermelo
title: "Zermelo's ship in a shear current (x' = cos theta - y, y' = sin theta) from (3.5, -1.8) to the origin; the heading crosses +-pi on the optimum"
states: [x, y]
controls: [theta]
dynamics:
  x: cos(theta) - y
  y: sin(theta)
bounds:
  theta: [-pi, pi]
initial: {x: 3.5, y: -1.8}
final:   {x: 0, y: 0}
solver:
  tf0: 10
literature:
  - {method: "Independent shooting", tf: 5.264932065914256, source: "tests/analytic.py zermelo_optimum: shooting on the textbook conditions (p_x constant, p_y' = p_x, theta = atan2(-p_y, -p_x)) at rtol 1e-13", expect: true}
  - {method: "Betts, Practical Methods, ex. 10.148", tf: 5.26493205, source: "collocation"}
