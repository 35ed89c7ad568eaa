"""The console's 3D leg: thigh and orthosis, shank and prosthesis, shoe, cable, torques.

Dataflow position: the console process. `Console.run` calls `LegScene.update` with the
newest telemetry sample at the screen rate (25-30 Hz); the scene moves nodes it built
once, so each update sends some twenty small pose and property messages to the browsers:
0.5-0.8 kB on the wire, 16-25 kB/s at 30 Hz while walking (measured).

World frame: +x anterior (the walking direction), +z up, the sagittal plane is x-z and
the camera looks from -y, so the wearer walks to the right of the screen and angles
that turn x towards z (counter-clockwise on the screen) are positive segment angles.

Geometry (metres), with the rig's values copied since the console may not import them:

- hip to knee axis 0.45, knee axis to ankle axis 0.45 (`thigh_length_m`,
  `shank_length_m` of drivers/sim/wearer_params.py);
- ankle axis 0.08 above the sole; the shoe runs from 0.06 behind to 0.20 ahead of the
  axis (0.26 long), perpendicular to the shank at alpha = 0;
- the cable's heel end is the tip of a lever r_ankle = 0.15 behind the ankle axis, at the
  axis' level, and its thigh end is a bracket of the knee orthosis r_knee = 0.06 behind
  the knee axis, at the axis' level (`ankle_lever_arm_m`, `knee_lever_arm_m` of
  drivers/params/bowden_actuator.py): for a cable along the shank those are its moment
  arms, and knee flexion or plantarflexion shortens its path as x_L does in
  docs/conventions.md;
- the cable, its lever and bracket lie 0.075 lateral (camera side) of the leg's midplane,
  and the torque arcs 0.11, so the segments do not hide them.

Pose: the samples carry the knee and ankle angles but no thigh angle. The shank's
segment angle (distal end anterior positive) is the leaky integral of minus the shank
gyroscope's rate (positive when the distal end moves backward), with a 2 s leak that
removes the gyro's bias and the drift of integrating 1 kHz data at the screen rate; the
thigh angle is shank + knee. The leak pulls towards a vertical thigh (shank = -knee)
rather than a vertical shank: over a stride the thigh's mean angle is near 0 (about
+5 deg) while the shank's is about -15 deg (the knee's mean is about 20 deg), so a leak
to a vertical shank would draw the whole leg some 15 deg forward, the heel striking in
the air; standing with a straight knee, both end vertical. The hip sits above the belt's
centre at 0.90 m, raised whenever that would put the shoe into the belt, so the stance
foot rolls on the belt and the swing foot clears it. A non-finite value keeps the last
good one.
"""

from __future__ import annotations

import math
import threading
from typing import Literal

import numpy as np
import numpy.typing as npt
import viser

from console.leg_geometry import (
    _ALUMINIUM,
    _ANKLE_AT_STOP,
    _ANKLE_OK,
    _ANKLE_TORQUE,
    _CABLE_SLACK,
    _CARBON,
    _DARK,
    _KNEE_TORQUE,
    _ORTHOSIS,
    _PELVIS_OFFSET_M,
    _SHOE,
    _SHORTS,
    _SKIN,
    ANKLE_ARC_RADIUS_M,
    ANKLE_HEIGHT_M,
    ANKLE_MAX_RAD,
    ANKLE_MIN_RAD,
    ARC_Y_M,
    ARROW_HEAD_M,
    BELT_LENGTH_M,
    BELT_WIDTH_M,
    CABLE_COLOUR_STEP_N,
    CABLE_PIECE_LENGTH_M,
    CABLE_PIECES,
    CABLE_POINTS,
    CABLE_RADIUS_M,
    CABLE_SLACK_FORCE_N,
    CABLE_TAUT_FORCE_N,
    CABLE_Y_M,
    HEEL_BEHIND_ANKLE_M,
    HIP_HEIGHT_MIN_M,
    KNEE_ARC_RADIUS_M,
    MAX_STEP_S,
    R_ANKLE_M,
    R_KNEE_M,
    SHANK_ANGLE_LIMIT_RAD,
    SHANK_LEAK_TIME_CONSTANT_S,
    SHANK_LENGTH_M,
    SIDE_VIEW_FOV_RAD,
    SIDE_VIEW_LOOK_AT_M,
    STRIPE_COUNT,
    STRIPE_SPACING_M,
    THIGH_LENGTH_M,
    TOE_AHEAD_OF_ANKLE_M,
    TORQUE_HIDDEN_BELOW_NM,
    Rgb,
    Vec,
    _about_lateral,
    cable_color,
    cable_piece_poses,
    cable_points,
    leg_points,
    side_view_position,
    torque_arc,
)
from contract.messages import TelemetrySample


def _box_mesh(
    size_x: float, size_y: float, size_z: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """Vertices and outward-wound faces of a box centred on the origin."""
    corners = np.array(
        [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)],
        dtype=np.float32,
    ) * np.array([size_x, size_y, size_z], dtype=np.float32)
    faces = np.array(
        [
            [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # -x, +x
            [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # -y, +y
            [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],  # -z, +z
        ],
        dtype=np.uint32,
    )  # fmt: skip
    return corners, faces


def _cylinder_mesh(
    radius: float, height: float, segments: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """Vertices and outward-wound faces of a closed cylinder along z, centred on the origin."""
    angles = np.arange(segments) * (2.0 * math.pi / segments)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    bottom = np.column_stack([ring, np.full(segments, -height / 2.0)])
    top = np.column_stack([ring, np.full(segments, height / 2.0)])
    centres = np.array([[0.0, 0.0, -height / 2.0], [0.0, 0.0, height / 2.0]])
    vertices = np.vstack([bottom, top, centres]).astype(np.float32)
    low, high = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i]]  # the side
        faces += [[low, j, i], [high, segments + i, segments + j]]  # the two caps
    return vertices, np.array(faces, dtype=np.uint32)


def _finite(value: float, last: float) -> float:
    return value if math.isfinite(value) else last


def side_view(client: viser.ClientHandle) -> None:
    """Point one browser's camera at the leg from the side, +z up, walking to the right.

    Call it once a client is connected (`on_client_connect`). The view is sized to the
    client's canvas, and sized again when the canvas changes shape (the page's panels
    settle about a second after connecting, the window is resized) for as long as the
    operator has not moved the view.
    """
    camera = client.camera
    framed: list[tuple[tuple[int, int], Vec]] = []
    lock = threading.Lock()

    def frame(width: int, height: int) -> None:
        position = side_view_position(width / height if width > 0 and height > 0 else 1.6)
        camera.fov = SIDE_VIEW_FOV_RAD
        camera.position = position
        camera.look_at = SIDE_VIEW_LOOK_AT_M
        camera.up_direction = (0.0, 0.0, 1.0)
        framed[:] = [((width, height), position)]

    def reframe(updated: viser.CameraHandle) -> None:
        with lock:
            size = (updated.image_width, updated.image_height)
            (last_size, position), *_ = framed
            ours = np.allclose(updated.position, position, atol=1e-3) and np.allclose(
                updated.look_at, SIDE_VIEW_LOOK_AT_M, atol=1e-3
            )
            if size != last_size and ours:
                frame(*size)

    with lock:
        frame(camera.image_width, camera.image_height)
    camera.on_update(reframe)


_KNEE_ARC = (KNEE_ARC_RADIUS_M, 0.0)
"""Radius and start angle of the knee torque arc: from the front of the knee."""
_ANKLE_ARC = (ANKLE_ARC_RADIUS_M, math.pi / 2.0)
"""Radius and start angle of the ankle torque arc: from the pylon above the ankle."""
_LATERAL_AXIS = (math.cos(math.pi / 4.0), math.sin(math.pi / 4.0), 0.0, 0.0)
"""wxyz turning a cylinder's axis (local z) onto y, for hinges and axles."""


Shape = Literal["box", "cylinder", "sphere"]
Part = tuple[str, Shape, tuple[float, ...], Rgb, tuple[float, float, float], bool]
"""name, shape, size (box: x, y, z; cylinder: radius, height; sphere: radius), colour,
position in the parent frame, and whether a cylinder's axis is turned onto y."""

_O = (0.0, 0.0, 0.0)
_ORTHOSIS_Y_M = CABLE_Y_M + 0.004
"""The orthosis' side bars and hinge, just inside the cable."""
_SHOE_LENGTH_M = HEEL_BEHIND_ANKLE_M + TOE_AHEAD_OF_ANKLE_M
_SHOE_X_M = (TOE_AHEAD_OF_ANKLE_M - HEEL_BEHIND_ANKLE_M) / 2.0
_TREADMILL_PARTS: tuple[Part, ...] = (
    ("frame", "box", (BELT_LENGTH_M + 0.16, BELT_WIDTH_M + 0.12, 0.08), (120, 124, 130),
     (0.0, 0.0, -0.065), False),
    ("belt", "box", (BELT_LENGTH_M, BELT_WIDTH_M, 0.02), (38, 38, 42), (0.0, 0.0, -0.01), False),
    ("roller_front", "cylinder", (0.03, BELT_WIDTH_M + 0.02), (90, 92, 96),
     (BELT_LENGTH_M / 2, 0.0, -0.02), True),
    ("roller_rear", "cylinder", (0.03, BELT_WIDTH_M + 0.02), (90, 92, 96),
     (-BELT_LENGTH_M / 2, 0.0, -0.02), True),
)  # fmt: skip
_THIGH_PARTS: tuple[Part, ...] = (
    ("hip", "sphere", (0.069,), _SHORTS, _O, False),
    ("shorts", "cylinder", (0.069, 0.16), _SHORTS, (0.0, 0.0, -0.08), False),
    ("segment", "cylinder", (0.062, THIGH_LENGTH_M - 0.04), _SKIN,
     (0.0, 0.0, -THIGH_LENGTH_M / 2), False),
    ("cuff", "cylinder", (0.07, 0.1), _ORTHOSIS, (0.0, 0.0, -THIGH_LENGTH_M + 0.18), False),
    ("bar", "box", (0.025, 0.01, 0.24), _ALUMINIUM,
     (0.0, _ORTHOSIS_Y_M, -THIGH_LENGTH_M + 0.12), False),
    ("bracket", "box", (R_KNEE_M + 0.01, 0.01, 0.02), _ALUMINIUM,
     (-R_KNEE_M / 2, _ORTHOSIS_Y_M, -THIGH_LENGTH_M + 0.005), False),
    ("cable_eyelet", "sphere", (0.012,), _DARK, (-R_KNEE_M, CABLE_Y_M, -THIGH_LENGTH_M), False),
)  # fmt: skip
_SHANK_PARTS: tuple[Part, ...] = (
    ("knee", "sphere", (0.058,), _SKIN, _O, False),
    ("hinge", "cylinder", (0.03, 0.02), _ALUMINIUM, (0.0, _ORTHOSIS_Y_M, 0.0), True),
    ("bar", "box", (0.025, 0.01, 0.14), _ALUMINIUM, (0.0, _ORTHOSIS_Y_M, -0.07), False),
    ("cuff", "cylinder", (0.062, 0.06), _ORTHOSIS, (0.0, 0.0, -0.1), False),
    ("shell", "cylinder", (0.052, 0.2), _CARBON, (0.0, 0.0, -0.17), False),
    ("sea", "box", (0.06, 0.075, 0.15), (80, 86, 98), (0.035, 0.0, -0.33), False),
    ("motor", "cylinder", (0.026, 0.05), (45, 45, 50), (0.035, -0.05, -0.29), True),
    ("spring", "cylinder", (0.012, 0.12), (230, 180, 40), (-0.018, 0.0, -0.36), False),
    ("pylon", "cylinder", (0.017, 0.2), _ALUMINIUM, (0.0, 0.0, -SHANK_LENGTH_M + 0.1), False),
)  # fmt: skip
_FOOT_PARTS: tuple[Part, ...] = (
    ("axle", "cylinder", (0.012, 2.0 * abs(CABLE_Y_M)), _ALUMINIUM, _O, True),
    ("adapter", "box", (0.06, 0.06, 0.03), _CARBON, (0.0, 0.0, -0.025), False),
    ("shoe", "box", (_SHOE_LENGTH_M, 0.1, 0.055), _SHOE,
     (_SHOE_X_M, 0.0, -ANKLE_HEIGHT_M + 0.04), False),
    ("sole", "box", (_SHOE_LENGTH_M + 0.005, 0.104, 0.014), (25, 25, 25),
     (_SHOE_X_M, 0.0, -ANKLE_HEIGHT_M + 0.007), False),
    ("lever", "box", (R_ANKLE_M, 0.012, 0.022), _ALUMINIUM, (-R_ANKLE_M / 2, CABLE_Y_M, 0.0),
     False),
    ("cable_eyelet", "sphere", (0.013,), _DARK, (-R_ANKLE_M, CABLE_Y_M, 0.0), False),
)  # fmt: skip


def _add_part(scene: viser.SceneApi, frame: str, part: Part) -> viser.SceneNodeHandle:
    name, shape, size, colour, position, lateral = part
    name = f"{frame}/{name}"
    if shape == "box":
        dimensions = (size[0], size[1], size[2])
        return scene.add_box(name, color=colour, dimensions=dimensions, position=position)
    if shape == "sphere":
        return scene.add_icosphere(name, radius=size[0], color=colour, position=position)
    wxyz = _LATERAL_AXIS if lateral else (1.0, 0.0, 0.0, 0.0)
    return scene.add_cylinder(
        name, radius=size[0], height=size[1], color=colour, wxyz=wxyz, position=position
    )


def _add_torque(
    scene: viser.SceneApi,
    name: str,
    colour: Rgb,
    position: tuple[float, float, float],
    geometry: tuple[float, float],
) -> tuple[viser.SplineCatmullRomHandle, viser.ArrowsHandle]:
    """A torque arc and its arrow head, hidden until a torque shows."""
    arc, head = torque_arc(0.0, *geometry)
    spline = scene.add_spline_catmull_rom(
        name, arc, thickness=0.012, color=colour, position=position, visible=False
    )
    arrow = scene.add_arrows(
        f"{name}_head",
        head,
        colour,
        shaft_radius=0.006,
        head_radius=0.02,
        head_length=ARROW_HEAD_M,
        position=position,
        visible=False,
    )
    return spline, arrow


class LegScene:
    """The leg on its treadmill in one viser scene, moved by telemetry samples."""

    def __init__(self, scene: viser.SceneApi) -> None:
        """Build every node once (lights, treadmill, thigh+orthosis, shank+prosthesis,
        foot+shoe, cable, torque arrows)."""
        self._shank_rad = 0.0
        self._knee_rad = 0.0
        self._ankle_rad = 0.0
        self._force_N = 0.0
        self._taut = False
        self._ankle_torque_Nm = 0.0
        self._knee_torque_Nm = 0.0
        self._belt_travel_m = 0.0
        self._last_seq: int | None = None

        scene.configure_environment_map(None)
        scene.configure_default_lights(enabled=False, cast_shadow=False)
        scene.set_up_direction("+z")
        scene.add_light_ambient("/leg_lights/ambient", intensity=0.9)
        scene.add_light_hemisphere(
            "/leg_lights/sky", sky_color=(235, 240, 255), ground_color=(90, 85, 80), intensity=0.8
        )
        scene.add_light_directional("/leg_lights/key", intensity=2.2, position=(1.0, -2.5, 3.0))
        scene.add_light_directional("/leg_lights/back", intensity=0.7, position=(-2.0, 1.5, 1.0))

        self._build_treadmill(scene)
        self._build_leg(scene)
        self._apply()

    # building ---------------------------------------------------------------------------

    def _build_treadmill(self, scene: viser.SceneApi) -> None:
        for part in _TREADMILL_PARTS:
            _add_part(scene, "/treadmill", part)
        vertices, faces = _box_mesh(0.025, BELT_WIDTH_M - 0.04, 0.004)
        self._stripes = scene.add_batched_meshes_simple(
            "/treadmill/stripes",
            vertices,
            faces,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (STRIPE_COUNT, 1)),
            batched_positions=self._stripe_positions(),
            batched_colors=(205, 205, 210),
            flat_shading=True,
            cast_shadow=False,
            lod="off",
        )

    def _build_leg(self, scene: viser.SceneApi) -> None:
        # the pelvis keeps its orientation, the segments are a chain of frames
        self._pelvis = _add_part(
            scene, "/leg", ("pelvis", "cylinder", (0.1, 0.3), _SHORTS, _O, True)
        )
        self._thigh = scene.add_frame("/leg/thigh", show_axes=False)
        self._shank = scene.add_frame(
            "/leg/thigh/shank", show_axes=False, position=(0.0, 0.0, -THIGH_LENGTH_M)
        )
        self._foot = scene.add_frame(
            "/leg/thigh/shank/foot", show_axes=False, position=(0.0, 0.0, -SHANK_LENGTH_M)
        )
        for frame, parts in (
            ("/leg/thigh", _THIGH_PARTS),
            ("/leg/thigh/shank", _SHANK_PARTS),
            ("/leg/thigh/shank/foot", _FOOT_PARTS),
        ):
            for part in parts:
                _add_part(scene, frame, part)
        self._ankle_housing = scene.add_cylinder(
            "/leg/thigh/shank/foot/housing",
            radius=0.03,
            height=0.09,
            color=_ANKLE_OK,
            wxyz=_LATERAL_AXIS,
        )
        # the Bowden sheath, from the bracket up the back of the thigh to the off-board
        # actuator; its pull on the inner cable ends at the bracket
        scene.add_spline_catmull_rom(
            "/leg/thigh/sheath",
            np.array(
                [
                    [-R_KNEE_M, CABLE_Y_M, -THIGH_LENGTH_M + 0.01],
                    [-0.075, CABLE_Y_M, -THIGH_LENGTH_M + 0.2],
                    [-0.085, CABLE_Y_M, -0.1],
                    [-0.16, CABLE_Y_M, 0.03],
                    [-0.32, CABLE_Y_M, 0.05],
                ]
            ),
            thickness=0.014,
            color=_DARK,
        )
        # the cable is drawn with rigid pieces moved by pose updates: a browser applies
        # those every frame, while new geometry (a spline's points) waits for its UI to
        # re-render and so lags the leg on a busy page. The pieces are instances of one
        # batched mesh: a frame moves all of them with two messages, not eighteen.
        vertices, faces = _cylinder_mesh(CABLE_RADIUS_M, CABLE_PIECE_LENGTH_M, 8)
        self._cable = scene.add_batched_meshes_simple(
            "/leg/cable",
            vertices,
            faces,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (CABLE_PIECES, 1)),
            batched_positions=np.zeros((CABLE_PIECES, 3)),
            batched_colors=_CABLE_SLACK,
            cast_shadow=False,
            lod="off",
        )
        self._cable_colour: Rgb = _CABLE_SLACK
        self._cable_points = np.zeros((CABLE_POINTS, 3), dtype=np.float32)
        # torque arcs about the knee and ankle axes, in the shank's frame
        self._knee_arc, self._knee_head = _add_torque(
            scene, "/leg/thigh/shank/knee_torque", _KNEE_TORQUE, (0.0, ARC_Y_M, 0.0), _KNEE_ARC
        )
        self._ankle_arc, self._ankle_head = _add_torque(
            scene,
            "/leg/thigh/shank/ankle_torque",
            _ANKLE_TORQUE,
            (0.0, ARC_Y_M, -SHANK_LENGTH_M),
            _ANKLE_ARC,
        )

    # updating ---------------------------------------------------------------------------

    def update(self, sample: TelemetrySample, belt_speed_m_s: float, dt_s: float) -> None:
        """Move the nodes to this sample; dt_s is the wall time since the previous update
        (for the belt and the shank-angle estimate)."""
        step_s = min(max(dt_s, 0.0), MAX_STEP_S) if math.isfinite(dt_s) else 0.0
        self._knee_rad = _finite(sample.knee_angle_rad, self._knee_rad)
        self._ankle_rad = _finite(sample.ankle_angle_rad, self._ankle_rad)
        rate = sample.shank_angular_velocity_rad_s
        # a repeated sample (telemetry stalled) must not integrate its rate again
        if math.isfinite(rate) and sample.seq != self._last_seq and step_s > 0.0:
            # exact step of shank' = -rate - (shank - rest) / tau, rate and rest held
            tau = SHANK_LEAK_TIME_CONSTANT_S
            keep = math.exp(-step_s / tau)
            rest = -self._knee_rad  # the shank angle of a vertical thigh
            shank = keep * self._shank_rad + (1.0 - keep) * (rest - tau * rate)
            limit = SHANK_ANGLE_LIMIT_RAD
            self._shank_rad = min(max(shank, -limit), limit)
        self._last_seq = sample.seq
        self._force_N = _finite(sample.bowden_force_N, self._force_N)
        if self._force_N > CABLE_TAUT_FORCE_N:
            self._taut = True
        elif self._force_N < CABLE_SLACK_FORCE_N:
            self._taut = False
        self._ankle_torque_Nm = _finite(sample.ankle_torque_Nm, self._ankle_torque_Nm)
        self._knee_torque_Nm = _finite(sample.knee_torque_Nm, self._knee_torque_Nm)
        if math.isfinite(belt_speed_m_s):
            travel = self._belt_travel_m + belt_speed_m_s * step_s
            self._belt_travel_m = travel % BELT_LENGTH_M
        self._apply()

    def _apply(self) -> None:
        ankle = min(max(self._ankle_rad, ANKLE_MIN_RAD), ANKLE_MAX_RAD)
        points = self.joint_positions
        thigh = self.thigh_angle_rad
        self._thigh.position = points["hip"]
        self._pelvis.position = points["hip"] + _PELVIS_OFFSET_M
        self._thigh.wxyz = _about_lateral(thigh)
        self._shank.wxyz = _about_lateral(-self._knee_rad)
        self._foot.wxyz = _about_lateral(ankle)
        at_stop = not ANKLE_MIN_RAD + 0.01 < self._ankle_rad < ANKLE_MAX_RAD - 0.01
        self._ankle_housing.color = _ANKLE_AT_STOP if at_stop else _ANKLE_OK

        lateral = np.array([0.0, CABLE_Y_M, 0.0])
        self._cable_points = cable_points(
            points["cable_thigh"] + lateral, points["cable_heel"] + lateral, self.cable_taut
        )
        step = CABLE_COLOUR_STEP_N
        colour = cable_color(round(self._force_N / step) * step)
        poses = cable_piece_poses(self._cable_points)
        self._cable.batched_positions = np.array([centre for centre, _ in poses])
        self._cable.batched_wxyzs = np.array([wxyz for _, wxyz in poses])
        if colour != self._cable_colour:
            self._cable.batched_colors = np.array(colour, dtype=np.uint8)
            self._cable_colour = colour

        self._show_torque(self._knee_arc, self._knee_head, self._knee_torque_Nm, _KNEE_ARC)
        self._show_torque(self._ankle_arc, self._ankle_head, self._ankle_torque_Nm, _ANKLE_ARC)
        self._stripes.batched_positions = self._stripe_positions()

    @staticmethod
    def _show_torque(
        arc: viser.SplineCatmullRomHandle,
        head: viser.ArrowsHandle,
        torque_Nm: float,
        geometry: tuple[float, float],
    ) -> None:
        shown = abs(torque_Nm) >= TORQUE_HIDDEN_BELOW_NM
        if shown:
            arc.points, head.points = torque_arc(torque_Nm, *geometry)
        arc.visible = shown
        head.visible = shown

    def _stripe_positions(self) -> npt.NDArray[np.float32]:
        """The belt's top moves backward (-x) under the walker, wrapping at its ends."""
        x0 = -BELT_LENGTH_M / 2.0
        offsets = (np.arange(STRIPE_COUNT) * STRIPE_SPACING_M - self._belt_travel_m) % (
            BELT_LENGTH_M
        )
        positions = np.zeros((STRIPE_COUNT, 3), dtype=np.float32)
        positions[:, 0] = x0 + offsets
        positions[:, 2] = 0.002
        return positions

    # read-only views, for the console's tests -------------------------------------------

    @property
    def shank_angle_rad(self) -> float:
        """The shank's segment angle estimated from the gyroscope."""
        return self._shank_rad

    @property
    def thigh_angle_rad(self) -> float:
        return self._shank_rad + self._knee_rad

    @property
    def joint_positions(self) -> dict[str, Vec]:
        """leg_points of the drawn pose, in world coordinates (hip raised as needed)."""
        ankle = min(max(self._ankle_rad, ANKLE_MIN_RAD), ANKLE_MAX_RAD)
        points = leg_points(self.thigh_angle_rad, self._knee_rad, ankle)
        reach = -min(float(points["heel"][2]), float(points["toe"][2]))
        hip = np.array([0.0, 0.0, max(HIP_HEIGHT_MIN_M, reach)])
        return {name: point + hip for name, point in points.items()}

    @property
    def ankle_at_end_stop(self) -> bool:
        """The ankle joint is drawn red: the measured angle is at an end stop (or beyond)."""
        return self._ankle_housing.color == _ANKLE_AT_STOP

    @property
    def cable_taut(self) -> bool:
        return self._taut

    @property
    def cable_points(self) -> npt.NDArray[np.float32]:
        """The polyline the cable's pieces follow, world frame."""
        return self._cable_points.copy()

    @property
    def cable_pieces(self) -> list[tuple[Vec, Vec]]:
        """(position, wxyz) of the cable's pieces as sent, world frame."""
        cable = self._cable
        return list(
            zip(np.array(cable.batched_positions), np.array(cable.batched_wxyzs), strict=True)
        )

    @property
    def cable_color(self) -> Rgb:
        return self._cable_colour

    @property
    def ankle_arc_points(self) -> npt.NDArray[np.float32] | None:
        """The ankle torque arc as sent, about the ankle axis; None while hidden."""
        return np.array(self._ankle_arc.points) if self._ankle_arc.visible else None

    @property
    def knee_arc_points(self) -> npt.NDArray[np.float32] | None:
        """The knee torque arc as sent, about the knee axis; None while hidden."""
        return np.array(self._knee_arc.points) if self._knee_arc.visible else None

    @property
    def stripe_x_m(self) -> npt.NDArray[np.float32]:
        """The belt stripes' x positions as sent."""
        return np.array(self._stripes.batched_positions[:, 0])

    @property
    def segment_poses(self) -> dict[str, tuple[Vec, Vec]]:
        """(position, wxyz) of the thigh, shank and foot frames as sent, each in its parent."""
        return {
            name: (np.array(handle.position), np.array(handle.wxyz))
            for name, handle in (
                ("thigh", self._thigh),
                ("shank", self._shank),
                ("foot", self._foot),
            )
        }
