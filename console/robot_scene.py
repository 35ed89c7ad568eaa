"""The console's 3D hip test robot: its stages, its leg on the treadmill, the ground force.

Dataflow position: the console process. `Console.run` calls `RobotScene.update` with the
newest `RobotSample` at the screen rate (25 Hz), as it does the bypass rig's leg
(console/leg_scene.py) for a rig of that type; the scene moves nodes it built once, so
an update sends a pose per joint, the arrow and the belt's stripes, and a switch's
colour only when the switch changes: about 0.5 kB on the wire, 12 kB/s at 25 Hz over a
swinging and landing leg (measured, one websocket client in the console's process).

What is drawn (Richter et al. 2014, sec. 2 and Fig. 3; docs/testrobot.md): the vertical
stage's column beside the treadmill with its carriage at q1, the rotary stage on the
carriage (the worm gearbox, its motor, and the hip axle d_0 out to the leg), the thigh
(link 2, l_2) at q2, the passive knee and the shank (link 3, l_3) at q3, the rigid foot
whose sole passes through the load cell at the shank's end, the belt s_z below the
paper's origin with its stripes moving backward at the commanded treadmill speed, the
ground force F_GV as an arrow up from the load cell (0.4 m per kN); with the biarticular
prosthesis (its geometry's `ankle_height_m` above 0) the foot turns about its ankle by
the sample's `ankle_angle_rad` (dorsiflexion positive, toe up), else it stays rigid on
the shank; and the three limit
switches (the carriage's upper and lower end of travel on the column, the rotary
stage's home switch on its gearbox) lit amber while they read closed. Frames and the
mapping of the paper's z0-down coordinates onto the console's z-up world:
console/robot_geometry.py; the parts: console/robot_parts.py. Geometry (metres): the
robot's, as its server describes it (`RigDescription.robot`, contract/testrobot.py
`RobotGeometry`); Table 1's until it answers. A non-finite reading keeps the last good
one.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import viser

from console.leg_geometry import BELT_LENGTH_M, MAX_STEP_S, STRIPE_COUNT, stripe_positions
from console.leg_parts import TREADMILL_PARTS, add_part, box_mesh
from console.leg_scene import studio_lights
from console.robot_geometry import (
    ARROW_HEAD_M,
    CARRIAGE_HEIGHT_M,
    COLUMN_SIZE_M,
    COLUMN_Y_M,
    GROUND_FORCE_COLOUR,
    SWITCH_CLOSED,
    SWITCH_RADIUS_M,
    SWITCH_X_M,
    Vec,
    about_lateral,
    ground_force_arrow,
    hip_height_m,
    knee_drawn_rad,
    robot_points,
    switch_colour,
    switch_heights_m,
    thigh_drawn_rad,
)
from console.robot_parts import (
    carriage_parts,
    column_parts,
    foot_parts,
    shank_parts,
    thigh_parts,
)
from contract.testrobot import (
    LOWER_LIMIT_SWITCH,
    ROTARY_LIMIT_SWITCH,
    UPPER_LIMIT_SWITCH,
    RobotGeometry,
    RobotSample,
)

SWITCH_BITS = {
    "upper": UPPER_LIMIT_SWITCH,
    "lower": LOWER_LIMIT_SWITCH,
    "rotary": ROTARY_LIMIT_SWITCH,
}
"""Each switch drawn and its bit of `RobotSample.limit_switches`."""


def _finite(value: float, last: float) -> float:
    return value if math.isfinite(value) else last


class RobotScene:
    """The test robot over its treadmill in one viser scene, moved by robot samples."""

    def __init__(self, scene: viser.SceneApi, geometry: RobotGeometry | None = None) -> None:
        """Build every node once (lights, treadmill, column and switches, carriage and
        rotary stage, thigh, shank, foot, ground force), for `geometry` (Table 1's if
        None), hanging straight at q1 = 0."""
        self._scene = scene
        self._geometry = RobotGeometry() if geometry is None else geometry
        self._carriage_m = 0.0
        self._thigh_rad = math.pi / 2.0
        self._knee_rad = 0.0
        self._ankle_rad = 0.0
        self._force_N = 0.0
        self._switches = 0
        self._belt_travel_m = 0.0
        studio_lights(scene)
        self._build(scene, self._geometry)
        self._apply()

    @property
    def geometry(self) -> RobotGeometry:
        """The robot geometry the scene is drawn with."""
        return self._geometry

    def set_geometry(self, geometry: RobotGeometry) -> None:
        """Draw another robot (another server's description): rebuilt, same pose."""
        if geometry == self._geometry:
            return
        self._geometry = geometry
        self._root.remove()  # with every node under it
        self._build(self._scene, geometry)
        self._apply()

    def remove(self) -> None:
        """Take the robot and its treadmill off the scene (another rig type is drawn); the
        lights stay."""
        self._root.remove()

    # building ---------------------------------------------------------------------------

    def _build(self, scene: viser.SceneApi, g: RobotGeometry) -> None:
        self._root = scene.add_frame("/robot", show_axes=False)
        for part in TREADMILL_PARTS:
            add_part(scene, "/robot/treadmill", part)
        vertices, faces = box_mesh(0.025, 0.46, 0.004)
        self._stripes = scene.add_batched_meshes_simple(
            "/robot/treadmill/stripes",
            vertices,
            faces,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (STRIPE_COUNT, 1)),
            batched_positions=stripe_positions(self._belt_travel_m),
            batched_colors=(205, 205, 210),
            flat_shading=True,
            cast_shadow=False,
            lod="off",
        )
        for part in column_parts(g):
            add_part(scene, "/robot/stage", part)
        upper_z, lower_z = switch_heights_m(g)
        front_y = COLUMN_Y_M - COLUMN_SIZE_M[1] / 2.0 - 0.012
        half = CARRIAGE_HEIGHT_M / 2.0  # the carriage's edge closes the switch
        self._lamps: dict[str, viser.IcosphereHandle] = {
            "upper": scene.add_icosphere(
                "/robot/stage/switch_upper",
                radius=SWITCH_RADIUS_M,
                color=switch_colour(False),
                position=(SWITCH_X_M, front_y, upper_z + half),
            ),
            "lower": scene.add_icosphere(
                "/robot/stage/switch_lower",
                radius=SWITCH_RADIUS_M,
                color=switch_colour(False),
                position=(SWITCH_X_M, front_y, lower_z - half),
            ),
        }
        self._carriage = scene.add_frame("/robot/carriage", show_axes=False)
        self._lamps["rotary"] = scene.add_icosphere(
            "/robot/carriage/switch_rotary",
            radius=SWITCH_RADIUS_M,
            color=switch_colour(False),
            position=(0.075, g.hip_offset_m - 0.04, 0.04),
        )
        self._thigh = scene.add_frame("/robot/carriage/thigh", show_axes=False)
        self._shank = scene.add_frame(
            "/robot/carriage/thigh/shank", show_axes=False, position=(0.0, 0.0, -g.thigh_length_m)
        )
        self._foot = scene.add_frame(
            "/robot/carriage/thigh/shank/foot",
            show_axes=False,
            position=(0.0, 0.0, -(g.shank_length_m - g.ankle_height_m)),
        )
        for frame, parts in (
            ("/robot/carriage", carriage_parts(g)),
            ("/robot/carriage/thigh", thigh_parts(g)),
            ("/robot/carriage/thigh/shank", shank_parts(g)),
            ("/robot/carriage/thigh/shank/foot", foot_parts(g)),
        ):
            for part in parts:
                add_part(scene, frame, part)
        self._lit = dict.fromkeys(SWITCH_BITS, False)
        # the arrow is drawn in the world frame: it stays vertical whatever the shank does
        self._arrow = scene.add_arrows(
            "/robot/ground_force",
            np.zeros((1, 2, 3), dtype=np.float32),
            GROUND_FORCE_COLOUR,
            shaft_radius=0.008,
            head_radius=0.025,
            head_length=ARROW_HEAD_M,
            visible=False,
        )

    # updating ---------------------------------------------------------------------------

    def update(self, sample: RobotSample, dt_s: float) -> None:
        """Move the nodes to this sample; dt_s is the wall time since the previous update
        (for the belt)."""
        step_s = min(max(dt_s, 0.0), MAX_STEP_S) if math.isfinite(dt_s) else 0.0
        self._carriage_m = _finite(sample.carriage_m, self._carriage_m)
        self._thigh_rad = _finite(sample.thigh_angle_rad, self._thigh_rad)
        self._knee_rad = _finite(sample.knee_angle_rad, self._knee_rad)
        self._ankle_rad = _finite(sample.ankle_angle_rad, self._ankle_rad)
        self._force_N = _finite(sample.ground_force_N, self._force_N)
        self._switches = sample.limit_switches
        speed = sample.treadmill_speed_m_s
        if math.isfinite(speed):
            self._belt_travel_m = (self._belt_travel_m + speed * step_s) % BELT_LENGTH_M
        self._apply()

    def _apply(self) -> None:
        g = self._geometry
        self._carriage.position = (0.0, 0.0, hip_height_m(self._carriage_m, g))
        self._thigh.wxyz = about_lateral(thigh_drawn_rad(self._thigh_rad))
        self._shank.wxyz = about_lateral(knee_drawn_rad(self._knee_rad))
        if g.ankle_height_m > 0.0:  # a foot on an ankle: toe up as alpha grows
            self._foot.wxyz = about_lateral(self._ankle_rad)
        arrow = ground_force_arrow(self.joint_positions["foot"], self._force_N)
        if arrow is not None:
            self._arrow.points = arrow
        self._arrow.visible = arrow is not None
        for name, bit in SWITCH_BITS.items():
            closed = bool(self._switches & bit)
            if closed != self._lit[name]:
                self._lamps[name].color = switch_colour(closed)
                self._lit[name] = closed
        self._stripes.batched_positions = stripe_positions(self._belt_travel_m)

    # read-only views, for the console's tests -------------------------------------------

    @property
    def joint_positions(self) -> dict[str, Vec]:
        """robot_points of the drawn pose, in world coordinates."""
        return robot_points(self._carriage_m, self._thigh_rad, self._knee_rad, self._geometry)

    @property
    def segment_poses(self) -> dict[str, tuple[Vec, Vec]]:
        """(position, wxyz) of the carriage, thigh, shank and foot frames as sent, each in
        its parent."""
        return {
            name: (np.array(handle.position), np.array(handle.wxyz))
            for name, handle in (
                ("carriage", self._carriage),
                ("thigh", self._thigh),
                ("shank", self._shank),
                ("foot", self._foot),
            )
        }

    @property
    def ground_force_points(self) -> npt.NDArray[np.float32] | None:
        """The ground force's arrow as sent, world frame; None while hidden."""
        return np.array(self._arrow.points) if self._arrow.visible else None

    @property
    def switches_lit(self) -> dict[str, bool]:
        """Which switches are drawn lit, from the colours sent."""
        return {
            name: tuple(int(c) for c in lamp.color) == SWITCH_CLOSED
            for name, lamp in self._lamps.items()
        }

    @property
    def stripe_x_m(self) -> npt.NDArray[np.float32]:
        """The belt stripes' x positions as sent."""
        return np.array(self._stripes.batched_positions[:, 0])
