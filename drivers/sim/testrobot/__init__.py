"""The hip test robot of Richter et al. 2014, simulated from its paper.

A vertical ballscrew stage (q1), a rotary stage for the thigh (q2) and a passive
prosthetic knee with a damper (q3), over a treadmill: the PRR robot of sec. 3 of
Richter, Simon, Smith & Samorezov, "Dynamic modeling, parameter estimation and control of
a leg prosthesis test robot", Appl. Math. Model. 39 (2015) 559-573 (online 2014).
`params` holds Table 1 and the other constants of sec. 2-4; `model` the equations.
Dataflow position: a plant of its own, not yet behind the device interfaces.
"""
