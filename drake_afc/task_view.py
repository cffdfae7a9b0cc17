"""How a replay frames a force-control task in Meshcat: the camera, the surface plate and the contact force.

Used by both replays (the live recording of ``drake-afc run`` and ``drake-afc replay``), so they look the same:

- :func:`task_view` chooses the camera (aimed between the contact point and the arm, the whole arm in view, seen
  from the arm's side, turned towards the front of the tool, and from above) and the plate that draws the
  surface: a 40 cm square on the contact plane, reaching from just behind the contact point forward along the
  tool (away from the arm, which at the paper's q(0) passes through the plane a few centimetres behind the
  tool; the plate is translucent so that the wrist below it stays visible).
- :class:`ForceDisplay` draws the contact force on the tool as an arrow from the tool point (its length scaled to
  the run's desired force) with a label of its magnitude in N (seven-segment digits, so that it is part of the
  scene and of the recording); :class:`drake_afc.systems.force_display.ForceDisplaySystem` draws it from a diagram's ports while it simulates.

Positions are in metres and the world frame W (z up), forces in newtons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatCone, Rgba
from pydrake.math import RigidTransform, RotationMatrix

TASK_VIEW_PATH = "task_view"  # Meshcat path of what this module draws (plate, force arrow, force label)
PLATE_PATH = f"{TASK_VIEW_PATH}/surface_plate"
FORCE_ARROW_PATH = f"{TASK_VIEW_PATH}/contact_force"
FORCE_LABEL_PATH = f"{TASK_VIEW_PATH}/contact_force_label"
MIN_DRAWN_FORCE = 1e-3  # N: below this the arrow and the label are hidden


@dataclass(frozen=True)
class TaskViewConfig:
    """How the task is framed and drawn (m, deg, N)."""

    plate_size: float = 0.40  # m, side of the square plate on the contact plane
    plate_thickness: float = 0.01  # m, below the contact plane
    plate_margin: float = 0.05  # m, plate edge behind the contact point (towards the arm)
    plate_rgba: tuple = (0.62, 0.58, 0.50, 0.6)  # translucent: the wrist may lie below
    camera_azimuth_deg: float = 35.0  # from the arm's side towards the front of the tool
    camera_elevation_deg: float = 35.0  # above the horizontal
    camera_fov_deg: float = 75.0  # Meshcat's default vertical field of view
    camera_fill: float = 0.95  # the share of the half field of view (from its centre) the points may fill
    arrow_length_at_desired_force: float = 0.25  # m of arrow for the run's desired force
    arrow_radius: float = 0.008  # m, shaft radius (the head is 3 radii wide and 5 long)
    arrow_rgba: tuple = (0.9, 0.15, 0.1, 1.0)
    label_height: float = 0.06  # m, digit height
    label_rgba: tuple = (0.1, 0.1, 0.1, 1.0)


@dataclass(frozen=True)
class TaskView:
    """The camera position and target (m, W), and the plate's pose: centre of its top face, +z the surface's
    outward normal."""

    camera: np.ndarray
    target: np.ndarray
    X_WPlate: RigidTransform


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _horizontal(v, fallback=(1.0, 0.0, 0.0)) -> np.ndarray:
    """The unit horizontal part of ``v`` (``fallback`` when ``v`` is vertical)."""
    h = np.array([v[0], v[1], 0.0])
    return _unit(h) if np.linalg.norm(h) > 1e-9 else np.asarray(fallback, dtype=float)


def plate_pose(contact_point, outward_normal, tool_axis, config: TaskViewConfig = TaskViewConfig()) -> RigidTransform:
    """The plate's pose: on the contact plane through ``contact_point`` (normal ``outward_normal``, out of the
    surface), its centre moved forward along ``tool_axis`` (the tool's direction, flange to tip) projected on the
    plane, so that its back edge is ``plate_margin`` behind the contact point (centred when the tool is normal)."""
    n = _unit(outward_normal)
    forward = np.asarray(tool_axis, dtype=float) - np.dot(tool_axis, n) * n
    if np.linalg.norm(forward) < 1e-6:
        R = RotationMatrix.MakeFromOneVector(n, 2)
        return RigidTransform(R, np.asarray(contact_point, dtype=float))
    forward = _unit(forward)
    R = RotationMatrix(np.column_stack([forward, np.cross(n, forward), n]))
    offset = 0.5 * config.plate_size - config.plate_margin
    return RigidTransform(R, np.asarray(contact_point, dtype=float) + offset * forward)


def task_view(contact_point, outward_normal, tool_axis, arm_points, arrow_length: float = 0.0,
              config: TaskViewConfig = TaskViewConfig()) -> TaskView:
    """The camera and plate for a tool touching the plane through ``contact_point`` (m, W; ``outward_normal``
    out of the surface) with ``tool_axis`` (W), the arm's link origins at ``arm_points`` (m, W, one per row, the
    base first), and a force arrow of up to ``arrow_length`` m (with its label) along the normal.

    The target is half way between the contact point and the centre of the arm's points; the camera looks at it
    from the arm's side, turned ``camera_azimuth_deg`` towards the front of the tool and raised
    ``camera_elevation_deg``, as close as keeps every point, the arrow and its label in a square field of view of
    ``camera_fov_deg`` (of which they fill ``camera_fill``).
    """
    contact = np.asarray(contact_point, dtype=float)
    arrow_top = contact + (arrow_length + 2 * config.label_height) * _unit(outward_normal)
    points = np.vstack([np.asarray(arm_points, dtype=float), contact, arrow_top])
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    target = 0.5 * (contact + centre)
    front = _horizontal(contact - points[0], fallback=_horizontal(tool_axis))
    side = np.cross([0.0, 0.0, 1.0], front)
    azimuth, elevation = np.deg2rad([config.camera_azimuth_deg, config.camera_elevation_deg])
    direction = np.cos(elevation) * (np.cos(azimuth) * side + np.sin(azimuth) * front) + np.sin(elevation) * np.array(
        [0.0, 0.0, 1.0])  # from the target to the camera
    right = _unit(np.cross(-direction, [0.0, 0.0, 1.0]))
    up = np.cross(right, -direction)
    offsets = points - target
    # A point at (right, up) offsets r, u and depth D - offset.direction is in view when |r|, |u| <= t * depth.
    t = np.tan(0.5 * np.deg2rad(config.camera_fov_deg)) * config.camera_fill
    distance = float(np.max(np.maximum(np.abs(offsets @ right), np.abs(offsets @ up)) / t + offsets @ direction))
    return TaskView(camera=target + distance * direction, target=target,
                    X_WPlate=plate_pose(contact, outward_normal, tool_axis, config))


def force_drawn(force) -> np.ndarray:
    """Whether each force (N, rows of 3 or one vector) is drawn: finite (not a NaN sensor dropout) and at least
    MIN_DRAWN_FORCE."""
    magnitude = np.linalg.norm(np.asarray(force, dtype=float), axis=-1)
    return np.isfinite(magnitude) & (magnitude > MIN_DRAWN_FORCE)


def arrow_pose(origin, force) -> RigidTransform:
    """The pose whose +z axis points along ``force`` with its origin at ``origin`` (W)."""
    return RigidTransform(RotationMatrix.MakeFromOneVector(np.asarray(force, dtype=float), 2),
                          np.asarray(origin, dtype=float))


def _rgba(values) -> Rgba:
    return Rgba(*values)


def show_task(meshcat: Meshcat, view: TaskView, config: TaskViewConfig = TaskViewConfig()) -> None:
    """Aims ``meshcat``'s camera as ``view`` says and draws the surface plate (kept in StaticHtml)."""
    meshcat.SetCameraPose(view.camera, view.target)
    meshcat.SetObject(PLATE_PATH, Box(config.plate_size, config.plate_size, config.plate_thickness),
                      _rgba(config.plate_rgba))
    meshcat.SetTransform(PLATE_PATH, view.X_WPlate @ RigidTransform([0.0, 0.0, -0.5 * config.plate_thickness]))


# Seven-segment glyphs: segment name -> (centre x, centre y, horizontal?) in a cell of width 0.6 and height 1.
_SEGMENTS = {"a": (0.3, 1.0, True), "b": (0.6, 0.75, False), "c": (0.6, 0.25, False), "d": (0.3, 0.0, True),
             "e": (0.0, 0.25, False), "f": (0.0, 0.75, False), "g": (0.3, 0.5, True)}
_DIGITS = {"0": "abcdef", "1": "bc", "2": "abdeg", "3": "abcdg", "4": "bcfg", "5": "acdfg", "6": "acdefg",
           "7": "abc", "8": "abcdefg", "9": "abcdfg", " ": ""}
_LABEL_DIGITS = 4  # up to 999.9 N: three before the decimal point, one after
_CELL_PITCH = 0.85  # digit cells per digit height
_STROKE = 0.12  # segment thickness per digit height
_POINT_GAP = 0.3  # extra room for the decimal point before the last digit, per digit height


def _cell_x(cell: int) -> float:
    """The left edge of digit cell ``cell`` per digit height (the cells after the decimal point move right)."""
    return cell * _CELL_PITCH + (_POINT_GAP if cell >= _LABEL_DIGITS - 1 else 0.0)


def label_segments(force_newtons: float) -> dict:
    """The lit segments of the label for ``force_newtons`` (one decimal, right-aligned, clipped to 999.9):
    digit cell index -> segment names, e.g. 5.04 N -> {2: "acdfg", 3: "abcdef"} (" 5.0")."""
    text = f"{min(abs(float(force_newtons)), 999.9):5.1f}".replace(".", "")  # 4 characters
    return {cell: _DIGITS[ch] for cell, ch in enumerate(text[-_LABEL_DIGITS:]) if _DIGITS[ch]}


def _segment_box(horizontal: bool, h: float) -> Box:
    long, thin = (0.6 - _STROKE) * h if horizontal else (0.5 - _STROKE) * h, _STROKE * h
    return Box(long, thin, 0.2 * thin) if horizontal else Box(thin, long, 0.2 * thin)


class ForceDisplay:
    """The contact-force arrow and its label in ``meshcat``: :meth:`draw` places them for one force (N, W, on
    the tool) at the tool point (m, W), at a time of the recording (or now).

    The arrow is ``arrow_length_at_desired_force`` m long at ``desired_force`` N; the label (the magnitude in
    N) stands beside the arrow's tip, facing the camera of ``view``. Only changed segments are sent."""

    def __init__(self, meshcat: Meshcat, view: TaskView, desired_force: float,
                 config: TaskViewConfig = TaskViewConfig()):
        self._meshcat = meshcat
        self._config = config
        self._meters_per_newton = config.arrow_length_at_desired_force / max(float(desired_force), 1e-9)
        look = _unit(view.target - view.camera)
        right = _horizontal(np.cross(look, [0.0, 0.0, 1.0]))
        up = np.cross(right, look)
        self._R_WLabel = RotationMatrix(np.column_stack([right, up, -look]))
        self._right = right
        self._lit = {}
        self._visible = None
        radius = config.arrow_radius
        self._head_length = 5 * radius
        meshcat.Delete(FORCE_ARROW_PATH)
        meshcat.Delete(FORCE_LABEL_PATH)
        rgba = _rgba(config.arrow_rgba)
        meshcat.SetObject(f"{FORCE_ARROW_PATH}/shaft", Cylinder(radius, 1.0), rgba)
        meshcat.SetTransform(f"{FORCE_ARROW_PATH}/shaft", RigidTransform([0.0, 0.0, 0.5]))
        meshcat.SetObject(f"{FORCE_ARROW_PATH}_head", MeshcatCone(self._head_length, 1.5 * radius, 1.5 * radius),
                          rgba)
        h = config.label_height
        label_rgba = _rgba(config.label_rgba)
        for cell in range(_LABEL_DIGITS):
            x0 = _cell_x(cell) * h
            for name, (x, y, horizontal) in _SEGMENTS.items():
                path = self._segment_path(cell, name)
                meshcat.SetObject(path, _segment_box(horizontal, h), label_rgba)
                meshcat.SetTransform(path, RigidTransform([x0 + x * h, y * h, 0.0]))
        # The decimal point before the last digit, and an "N" after it.
        x_point = 0.5 * (_cell_x(_LABEL_DIGITS - 2) + 0.6 + _cell_x(_LABEL_DIGITS - 1)) * h  # between the cells
        meshcat.SetObject(f"{FORCE_LABEL_PATH}/point", Box(_STROKE * h, _STROKE * h, 0.02 * h), label_rgba)
        meshcat.SetTransform(f"{FORCE_LABEL_PATH}/point", RigidTransform([x_point, 0.0, 0.0]))
        x_n = (_cell_x(_LABEL_DIGITS) + 0.3) * h
        for name, x, angle in (("n_left", 0.0, 0.0), ("n_right", 0.6, 0.0), ("n_diagonal", 0.3, np.arctan(0.6))):
            length = h / np.cos(angle)
            meshcat.SetObject(f"{FORCE_LABEL_PATH}/{name}", Box(_STROKE * h, length, 0.02 * h), label_rgba)
            meshcat.SetTransform(f"{FORCE_LABEL_PATH}/{name}",
                                 RigidTransform(RotationMatrix.MakeZRotation(angle), [x_n + x * h, 0.5 * h, 0.0]))

    @staticmethod
    def _segment_path(cell: int, name: str) -> str:
        return f"{FORCE_LABEL_PATH}/digit{cell}/{name}"

    def arrow_length(self, force) -> float:
        """The arrow's shaft length (m) for ``force`` (N)."""
        return float(np.linalg.norm(force)) * self._meters_per_newton

    def draw(self, force, tool_point, time: float | None = None) -> None:
        """Draws ``force`` (N, W, 3) from ``tool_point`` (m, W) at ``time`` (s; None: now, not recorded).
        Hidden when it is not :func:`force_drawn`."""
        meshcat = self._meshcat
        force = np.asarray(force, dtype=float)
        visible = bool(force_drawn(force))
        args = () if time is None else (float(time),)
        if visible != self._visible:
            for path in (FORCE_ARROW_PATH, f"{FORCE_ARROW_PATH}_head", FORCE_LABEL_PATH):
                meshcat.SetProperty(path, "visible", visible, *args)
            self._visible = visible
        if not visible:
            return
        length = self.arrow_length(force)
        X_WA = arrow_pose(tool_point, force)
        meshcat.SetTransform(FORCE_ARROW_PATH, X_WA, *args)
        meshcat.SetProperty(FORCE_ARROW_PATH, "scale", [1.0, 1.0, length], *args)
        # The cone's apex is its frame origin and it opens along +z: flip it so the apex is the arrow's tip.
        X_AH = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, length + self._head_length])
        meshcat.SetTransform(f"{FORCE_ARROW_PATH}_head", X_WA @ X_AH, *args)
        tip = X_WA.translation() + (length + self._head_length) * X_WA.rotation().col(2)
        p_WLabel = tip + 0.6 * self._config.label_height * self._right
        meshcat.SetTransform(FORCE_LABEL_PATH, RigidTransform(self._R_WLabel, p_WLabel), *args)
        lit = label_segments(float(np.linalg.norm(force)))
        for cell in range(_LABEL_DIGITS):
            for name in _SEGMENTS:
                on = name in lit.get(cell, "")
                if self._lit.get((cell, name)) != on:
                    meshcat.SetProperty(self._segment_path(cell, name), "visible", on, *args)
                    self._lit[(cell, name)] = on
