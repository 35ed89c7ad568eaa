"""The console's 3D leg: thigh and orthosis, shank and prosthesis, shoe, cable, torques.

Dataflow position: the console process. `Console.run` calls `LegScene.update` with the
newest telemetry sample at the screen rate (25-30 Hz); the scene moves nodes it built
once, so each update sends some twenty small pose and property messages to the browsers:
0.5-0.8 kB on the wire, 16-25 kB/s at 30 Hz while walking (measured).

World frame: +x anterior (the walking direction), +z up, the sagittal plane is x-z and
the camera looks from -y, so the wearer walks to the right of the screen and angles
that turn x towards z (counter-clockwise on the screen) are positive segment angles.

Geometry (metres): the rig's, as its server describes it (`RigGeometry` of
contract/description.py; the nominal rig's until it answers, and for a rig without a
description); `set_geometry` rebuilds the leg for another one. Its parts, sized from
the geometry: console/leg_parts.py.

- hip to knee axis and knee axis to ankle axis: `thigh_length_m`, `shank_length_m`
  (0.45 and 0.45 on the nominal rig);
- the ankle axis `ankle_height_m` above the sole; the shoe runs from
  `heel_behind_ankle_m` behind to `toe_ahead_of_ankle_m` ahead of the axis (0.06 and
  0.20), perpendicular to the shank at alpha = 0;
- the cable's heel end is the tip of a lever r_ankle (`ankle_lever_arm_m`, 0.15) behind
  the ankle axis, at the axis' level, and its thigh end is a bracket of the knee orthosis
  r_knee (`knee_lever_arm_m`, 0.06) behind the knee axis, at the axis' level: for a cable
  along the shank those are its moment arms, and knee flexion or plantarflexion shortens
  its path as x_L does in docs/conventions.md;
- the ankle is drawn within its end stops (`ankle_min_rad`, `ankle_max_rad`), red at them;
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

import numpy as np
import numpy.typing as npt
import viser

from console.leg_geometry import (
    _ANKLE_AT_STOP,
    _ANKLE_OK,
    _ANKLE_TORQUE,
    _CABLE_SLACK,
    _DARK,
    _KNEE_TORQUE,
    _PELVIS_OFFSET_M,
    _SHORTS,
    ANKLE_ARC_RADIUS_M,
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
    HIP_HEIGHT_MIN_M,
    KNEE_ARC_RADIUS_M,
    MAX_STEP_S,
    SHANK_ANGLE_LIMIT_RAD,
    SHANK_LEAK_TIME_CONSTANT_S,
    SIDE_VIEW_FOV_RAD,
    SIDE_VIEW_LOOK_AT_M,
    STRIPE_COUNT,
    TORQUE_HIDDEN_BELOW_NM,
    Rgb,
    Vec,
    _about_lateral,
    at_end_stop,
    cable_color,
    cable_piece_poses,
    cable_points,
    drawn_ankle_rad,
    leg_points,
    side_view_position,
    stripe_positions,
    torque_arc,
)
from console.leg_parts import (
    LATERAL_AXIS,
    ORIGIN,
    TREADMILL_PARTS,
    add_part,
    box_mesh,
    cylinder_mesh,
    foot_parts,
    shank_parts,
    thigh_parts,
)
from contract.description import RigGeometry
from contract.messages import TelemetrySample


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


def studio_lights(scene: viser.SceneApi) -> None:
    """The scene's lights, +z up, no environment map; the same for every rig type."""
    scene.configure_environment_map(None)
    scene.configure_default_lights(enabled=False, cast_shadow=False)
    scene.set_up_direction("+z")
    scene.add_light_ambient("/leg_lights/ambient", intensity=0.9)
    scene.add_light_hemisphere(
        "/leg_lights/sky", sky_color=(235, 240, 255), ground_color=(90, 85, 80), intensity=0.8
    )
    scene.add_light_directional("/leg_lights/key", intensity=2.2, position=(1.0, -2.5, 3.0))
    scene.add_light_directional("/leg_lights/back", intensity=0.7, position=(-2.0, 1.5, 1.0))


_KNEE_ARC = (KNEE_ARC_RADIUS_M, 0.0)
"""Radius and start angle of the knee torque arc: from the front of the knee."""
_ANKLE_ARC = (ANKLE_ARC_RADIUS_M, math.pi / 2.0)
"""Radius and start angle of the ankle torque arc: from the pylon above the ankle."""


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

    def __init__(self, scene: viser.SceneApi, geometry: RigGeometry | None = None) -> None:
        """Build every node once (lights, treadmill, thigh+orthosis, shank+prosthesis,
        foot+shoe, cable, torque arrows), for `geometry` (the nominal rig's if None)."""
        self._scene = scene
        self._geometry = RigGeometry() if geometry is None else geometry
        self._shank_rad = 0.0
        self._knee_rad = 0.0
        self._ankle_rad = 0.0
        self._force_N = 0.0
        self._taut = False
        self._ankle_torque_Nm = 0.0
        self._knee_torque_Nm = 0.0
        self._belt_travel_m = 0.0
        self._last_seq: int | None = None

        studio_lights(scene)
        self._build_treadmill(scene)
        self._build_leg(scene, self._geometry)
        self._apply()

    @property
    def geometry(self) -> RigGeometry:
        """The rig geometry the leg is drawn with."""
        return self._geometry

    def remove(self) -> None:
        """Take the leg and its treadmill off the scene (another rig type is drawn); the
        lights stay."""
        for node in (*self._treadmill, self._stripes, self._pelvis, self._thigh, self._cable):
            node.remove()

    def set_geometry(self, geometry: RigGeometry) -> None:
        """Draw the leg of another rig (another server's description): rebuilt, same pose."""
        if geometry == self._geometry:
            return
        self._geometry = geometry
        for node in (self._pelvis, self._thigh, self._cable):
            node.remove()  # with every node under it
        self._build_leg(self._scene, geometry)
        self._apply()

    # building ---------------------------------------------------------------------------

    def _build_treadmill(self, scene: viser.SceneApi) -> None:
        self._treadmill = [add_part(scene, "/treadmill", part) for part in TREADMILL_PARTS]
        vertices, faces = box_mesh(0.025, BELT_WIDTH_M - 0.04, 0.004)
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

    def _build_leg(self, scene: viser.SceneApi, g: RigGeometry) -> None:
        # the pelvis keeps its orientation, the segments are a chain of frames
        thigh, shank, r_knee = (
            g.segments.thigh_length_m,
            g.segments.shank_length_m,
            g.knee_lever_arm_m,
        )
        self._pelvis = add_part(
            scene, "/leg", ("pelvis", "cylinder", (0.1, 0.3), _SHORTS, ORIGIN, True)
        )
        self._thigh = scene.add_frame("/leg/thigh", show_axes=False)
        self._shank = scene.add_frame(
            "/leg/thigh/shank", show_axes=False, position=(0.0, 0.0, -thigh)
        )
        self._foot = scene.add_frame(
            "/leg/thigh/shank/foot", show_axes=False, position=(0.0, 0.0, -shank)
        )
        for frame, parts in (
            ("/leg/thigh", thigh_parts(g)),
            ("/leg/thigh/shank", shank_parts(g)),
            ("/leg/thigh/shank/foot", foot_parts(g)),
        ):
            for part in parts:
                add_part(scene, frame, part)
        self._ankle_housing = scene.add_cylinder(
            "/leg/thigh/shank/foot/housing",
            radius=0.03,
            height=0.09,
            color=_ANKLE_OK,
            wxyz=LATERAL_AXIS,
        )
        # the Bowden sheath, from the bracket up the back of the thigh to the off-board
        # actuator; its pull on the inner cable ends at the bracket
        scene.add_spline_catmull_rom(
            "/leg/thigh/sheath",
            np.array(
                [
                    [-r_knee, CABLE_Y_M, -thigh + 0.01],
                    [-0.075, CABLE_Y_M, -thigh + 0.2],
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
        vertices, faces = cylinder_mesh(CABLE_RADIUS_M, CABLE_PIECE_LENGTH_M, 8)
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
            (0.0, ARC_Y_M, -shank),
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
        ankle = drawn_ankle_rad(self._ankle_rad, self._geometry)
        points = self.joint_positions
        thigh = self.thigh_angle_rad
        self._thigh.position = points["hip"]
        self._pelvis.position = points["hip"] + _PELVIS_OFFSET_M
        self._thigh.wxyz = _about_lateral(thigh)
        self._shank.wxyz = _about_lateral(-self._knee_rad)
        self._foot.wxyz = _about_lateral(ankle)
        at_stop = at_end_stop(self._ankle_rad, self._geometry)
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
        return stripe_positions(self._belt_travel_m)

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
        ankle = drawn_ankle_rad(self._ankle_rad, self._geometry)
        points = leg_points(self.thigh_angle_rad, self._knee_rad, ankle, self._geometry)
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
