"""BENCHMARKS.md §12: the biarticular prosthesis on the hip test robot, swept over kappa.

`python -m bench.testrobot_kappa` walks `server.testrobot.prosthesis_run.run_prosthesis_on_robot`
(the robot under sliding-mode control, the prosthesis under the bypass rig's control
stack, as `biartic simulate --rig-type testrobot --prosthesis biarticular` runs it) at
kappa = 0, 0.1, ..., 1, and tabulates what the cable's knee torque does to the robot's
passive knee (its angles in stance and swing, the swing knee torque), how the ankle
tracks, and how fast the coupled simulation runs. The section replaces its previous one
in BENCHMARKS.md; the plot goes to docs/figures/testrobot_kappa_sweep.png.
Dataflow position: outside the rig, around the coupled offline loop.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt

from bench.can_cycle import ROOT
from bench.sections import write_section
from bench.stats import Spread
from server.testrobot.prosthesis_metrics import knee_summary
from server.testrobot.prosthesis_run import (
    ProsthesisRunConfig,
    run_prosthesis_on_robot,
)

HEADING = "## 12. The biarticular prosthesis on the hip test robot: kappa sweep"
KAPPAS = tuple(k / 10.0 for k in range(11))
DURATION_S = 30.0
FIGURE = ROOT / "docs" / "figures" / "testrobot_kappa_sweep.png"


@dataclass(frozen=True, slots=True)
class KappaRow:
    kappa: float
    strides: int
    knee: dict[str, float | None]
    swing_knee_torque_max_Nm: float | None
    swing_knee_torque_rms_Nm: float | None
    ankle_torque_rmse_Nm: float | None
    prosthesis_torque_rmse_Nm: float | None
    bowden_force_peak_N: float | None
    ground_force_peak_N: float
    realtime_factor: float


def measure() -> list[KappaRow]:
    rows = []
    for kappa in KAPPAS:
        result = run_prosthesis_on_robot(ProsthesisRunConfig(kappa=kappa, duration_s=DURATION_S))
        s = result.prosthesis.summary
        rows.append(
            KappaRow(
                kappa=kappa,
                strides=s.strides,
                knee=knee_summary(result.knee),
                swing_knee_torque_max_Nm=s.swing_knee_torque_max_Nm,
                swing_knee_torque_rms_Nm=s.swing_knee_torque_rms_Nm,
                ankle_torque_rmse_Nm=s.ankle_torque_rmse_Nm,
                prosthesis_torque_rmse_Nm=s.prosthesis_torque_rmse_Nm,
                bowden_force_peak_N=s.bowden_force_peak_N,
                ground_force_peak_N=result.robot.ground_force_peak_N,
                realtime_factor=result.robot.realtime_factor,
            )
        )
    return rows


def _f(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def kappa_lines(rows: list[KappaRow], load: str) -> list[str]:
    speed = Spread.of([r.realtime_factor for r in rows])
    lines = [
        HEADING,
        "",
        "`python -m bench.testrobot_kappa`. `run_prosthesis_on_robot` at 1.0 m/s, landed to "
        f"450 N (user mass 45.9 kg), k_A 4 Nm/rad/kg, {DURATION_S:g} s of simulated time per "
        "kappa; knee angles (flexion positive) are means over the strides after the warm-up, "
        "between true heel strikes; stance flexion peak: the largest knee angle in the first "
        "half of stance. Swing knee torque and tracking: `contract.metrics` as `biartic "
        "simulate --json` has them.",
        "",
        "| kappa | strides | knee stance min, deg | stance max | stance flexion peak | "
        "swing min | swing max | swing knee torque max, Nm | rms | ankle torque RMSE, Nm | "
        "prosthesis RMSE | Bowden peak, N | ground force peak, N |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
        "| ---: |",
    ]
    for r in rows:
        k = r.knee
        lines.append(
            f"| {r.kappa:.1f} | {r.strides} | {_f(k['knee_stance_min_deg'])} | "
            f"{_f(k['knee_stance_max_deg'])} | {_f(k['knee_stance_flexion_peak_deg'])} | "
            f"{_f(k['knee_swing_min_deg'])} | {_f(k['knee_swing_max_deg'])} | "
            f"{_f(r.swing_knee_torque_max_Nm, 2)} | {_f(r.swing_knee_torque_rms_Nm, 2)} | "
            f"{_f(r.ankle_torque_rmse_Nm, 2)} | {_f(r.prosthesis_torque_rmse_Nm, 2)} | "
            f"{_f(r.bowden_force_peak_N, 0)} | {r.ground_force_peak_N:.0f} |"
        )
    lines += [
        "",
        f"The coupled simulation (robot, prosthesis, belt, both control systems) ran "
        f"{speed.median:.1f} times faster than real time (median of the {len(rows)} runs, "
        f"{speed.low:.1f}-{speed.high:.1f}). Load average (1, 5, 15 min) {load} at the end. "
        "Plot: docs/figures/testrobot_kappa_sweep.png.",
    ]
    return lines


def plot(rows: list[KappaRow]) -> None:
    kappa = [r.kappa for r in rows]

    def series(name: str) -> list[float]:
        return [math_nan(r.knee[name]) for r in rows]

    fig, (knee_ax, torque_ax) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for name, label in (
        ("knee_swing_max_deg", "swing max"),
        ("knee_stance_max_deg", "stance max (pre-swing)"),
        ("knee_stance_flexion_peak_deg", "stance flexion peak"),
        ("knee_stance_min_deg", "stance min"),
    ):
        knee_ax.plot(kappa, series(name), marker="o", label=label)
    knee_ax.set_xlabel("kappa")
    knee_ax.set_ylabel("knee angle, deg (flexion +)")
    knee_ax.set_title("the robot's passive knee")
    knee_ax.legend(loc="center right")
    knee_ax.grid(visible=True, alpha=0.3)
    torque_ax.plot(kappa, [math_nan(r.swing_knee_torque_max_Nm) for r in rows], marker="o")
    torque_ax.plot(kappa, [math_nan(r.swing_knee_torque_rms_Nm) for r in rows], marker="s")
    torque_ax.legend(["max", "rms"])
    torque_ax.set_xlabel("kappa")
    torque_ax.set_ylabel("knee torque in swing, Nm")
    torque_ax.set_title("the cable's knee torque in swing")
    torque_ax.grid(visible=True, alpha=0.3)
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    plt.close(fig)


def math_nan(value: float | None) -> float:
    return float("nan") if value is None else value


def main() -> int:
    rows = measure()
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    plot(rows)
    write_section(ROOT / "BENCHMARKS.md", kappa_lines(rows, load))
    return 0


if __name__ == "__main__":
    sys.exit(main())
