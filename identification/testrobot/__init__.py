"""The hip test robot's parameters from the experiments of Richter et al. 2014 sec. 4.

Pure fits on arrays (time, voltages, encoder positions, forces): `free_fall` (eq. 20),
`static_gain` (k_1, k_2), `swept_sine` (eq. 21), `pendulum` (I_3z, c_3), `damper`
(b_k, eq. 9-10); `chain` runs them in the paper's order on a set of recordings and
`report` sets what they found beside the truth and Table 1.
Dataflow position: after the experiments (server/testrobot/identify_experiments.py).
"""
