"""The hip test robot of Richter et al. 2014, controlled: references, sliding-mode control
and the offline run.

`trajectory` derives the thigh and hip-height references from the normative curves,
`sliding_mode` is the independent-joint law of sec. 5 (eq. 22-23) with a boundary layer,
`simulate` runs both against the plant of drivers/sim/testrobot at 1 kHz, in the air or
landed on the belt (docs/testrobot.md, "Control").
Dataflow position: beside the bypass rig's stack; no bus or console yet.
"""
