"""`biartic identify --rig-type testrobot`: sec. 4 of Richter et al. on the simulated robot.

    biartic identify --rig-type testrobot [--seed N] [--json]

Perturbs the simulated robot's identified parameters away from Table 1 by a factor in
[0.9, 1.1] drawn from `--seed` (which also seeds the load cell's noise), runs the six
experiments on it (server/testrobot/identify_experiments.py), fits them
(identification/testrobot) and prints each parameter found next to the truth and
Table 1, or with `--json` one JSON object. A fit that fails exits 1 with one line naming
the experiment; a parameter out of its tolerance is marked, and exits 1 as well.
Dataflow position: entry point around the test robot's identification.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from drivers.sim.testrobot.params import TestRobotParams
from identification.errors import IdentificationError
from identification.testrobot.chain import KnownConstants, identify_testrobot
from identification.testrobot.report import PARAMETERS, report_dict, report_lines, report_rows
from server.testrobot.identify_experiments import perturbed_params, run_experiments

PROG = "biartic identify --rig-type testrobot"
ROD_INERTIA_kg_m2 = 0.105
"""J_r of sec. 4.4, the connecting rod and nuts (SolidWorks)."""
BYPASS_OPTIONS = ("file", "experiment", "amplitude", "out")
"""The bypass rig's options, which mean nothing here."""


def known_constants(p: TestRobotParams) -> KnownConstants:
    """What the lab weighs, measures or reads from data sheets: the robot's own values."""
    return KnownConstants(
        reflected_mass_kg=p.ballscrew_reflected_mass_kg,
        thigh_mass_kg=p.thigh_mass_kg,
        shank_mass_kg=p.shank_mass_kg,
        thigh_length_m=p.thigh_length_m,
        shank_length_m=p.shank_length_m,
        thigh_com_offset_m=p.thigh_com_offset_m,
        rotary_motor_inertia_kg_m2=p.rotary_motor_inertia_kg_m2,
        gear_ratio=p.rotary_gear_ratio,
        rod_inertia_kg_m2=ROD_INERTIA_kg_m2,
        damper_offset_m=p.damper_offset_m,
        damper_swing_radius_m=p.damper_swing_radius_m,
        gravity_m_per_s2=p.gravity_m_per_s2,
    )


def _by_field(p: TestRobotParams) -> dict[str, float]:
    values = dataclasses.asdict(p)
    return {q.field: float(values[q.field]) for q in PARAMETERS}


def run(args: argparse.Namespace) -> int:
    for name in BYPASS_OPTIONS:
        if getattr(args, name, None) is not None:
            option = "FILE" if name == "file" else "--" + name.replace("_", "-")
            print(f"{PROG}: error: {option} is not for the test robot", file=sys.stderr)
            return 2
    seed: int = args.seed
    truth = perturbed_params(seed)
    recordings = run_experiments(truth, seed)
    try:
        ident = identify_testrobot(recordings, known_constants(truth))
    except IdentificationError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    rows = report_rows(ident, _by_field(TestRobotParams()), _by_field(truth))
    if args.json:
        print(json.dumps({"seed": seed, **report_dict(ident, rows)}, allow_nan=False))
    else:
        print(f"test robot identification, seed {seed} (truth: Table 1 perturbed by +-10 %)")
        print("\n".join(report_lines(ident, rows)))
    return 0 if all(row.within_tolerance for row in rows) else 1
