"""mobman messages → Foxglove messages: one pure conversion for the live view and the recorder.

``Converter.convert(key_suffix, msg, log_time_ns)`` takes one decoded mobman message
(a msgpack map, as published) and returns the Foxglove messages it makes, as ``Out``
(topic, message). Messages on the topics of ``PROTOBUF_CHANNELS`` are objects of
``foxglove.messages`` (Foxglove's built-in schemas, protobuf on the wire); those of
``JSON_CHANNELS`` are plain dicts with a JSON schema, for the Plot and State panels.

The converter keeps only what it needs to compose the robot (the latest base pose,
joints and gripper opening) and the time the static world was last sent; it does no
I/O. Fields are read defensively: a missing optional field is skipped, never an error;
a message that lacks a field it cannot do without raises ``ConversionError`` (the
caller counts it and goes on).

Frames: ``world`` → ``base`` (the platform: in simulation the true pose and joints of
``truth/state``, one tick together; on hardware ``state/pose`` with ``sensor/joints``) → ``laser`` and ``arm_base`` → ``lwr_link1`` … ``lwr_link7``
(the DH frames of shared/kinematics.py) → ``tool`` → ``camera``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import cv2
import numpy as np
from foxglove import messages as fm

from shared import kinematics, robot
from shared.exceptions import MobmanError

# The capsules the simulator checks for collisions (the arm's one geometric model).
from shared.robot import LINK_CAPSULES, LINK_NAMES
from shared.scenario import MOVER_HEIGHT, Scenario

WORLD, BASE, LASER, ARM_BASE, TOOL, CAMERA = "world", "base", "laser", "arm_base", "tool", "camera"
LINK_FRAMES = tuple(f"lwr_link{i}" for i in range(1, kinematics.N_JOINTS + 1))
WORLD_EVERY_S = 1.0  # the static world again after this much message time: late joiners see it
JPEG_QUALITY = 80
WALL_HEIGHT = 1.0  # m, how tall walls are drawn (the scenario's walls are lines)
WALL_THICKNESS = 0.05  # m
ELLIPSE_SIGMA = 2.0  # the covariance ellipse is drawn at 2 sigma (about 86 % in 2-D)

# Topics and their built-in (protobuf) schemas.
PROTOBUF_CHANNELS: dict[str, Any] = {  # topic -> a foxglove.messages class
    "/world": fm.SceneUpdate,
    "/world/objects": fm.SceneUpdate,
    "/tf": fm.FrameTransforms,
    "/robot": fm.SceneUpdate,
    "/scan": fm.LaserScan,
    "/camera/image": fm.CompressedImage,
    "/camera/calibration": fm.CameraCalibration,
    "/camera/annotations": fm.ImageAnnotations,
    "/pose/estimated": fm.PoseInFrame,
    "/pose/true": fm.PoseInFrame,
    "/pose/covariance": fm.SceneUpdate,
    "/plan/targets": fm.SceneUpdate,
    "/plan/route": fm.SceneUpdate,
}


def _number_block(names: tuple[str, ...]) -> dict:
    return {"type": "object", "properties": {n: {"type": "number"} for n in names}}


_HEADER_SCHEMA = {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
                  "required": ["sec", "nsec"]},
    "stamp": {"type": "number"},
    "tick": {"type": ["integer", "null"]},
}


def _weights_schema(title: str, behaviours: tuple[str, ...], gammas: tuple[str, ...]) -> dict:
    return {
        "title": title, "type": "object",
        "properties": {**_HEADER_SCHEMA, "w": _number_block(behaviours), "alpha": _number_block(behaviours),
                       "gamma": _number_block(gammas)},
        "required": ["timestamp", "stamp", "w", "alpha", "gamma"],
    }


# Topics with a JSON schema (message encoding "json"): the Plot panel draws any number in them.
JSON_CHANNELS: dict[str, dict] = {
    "/weights/top": _weights_schema("mobman.TopLevelWeights (Eq. 3-7: Mobile, Acquisition, Retract)",
                                    ("mobile", "acquisition", "retract"), ("retract_mobile",)),
    "/weights/platform": _weights_schema("mobman.PlatformWeights (Eq. 8-21: target, obstacle)",
                                         ("target", "obstacle"), ("target_obstacle", "obstacle_target")),
    "/weights/tool": _weights_schema("mobman.ToolWeights (Eq. 22-33: target, obstacle)",
                                     ("target", "obstacle"), ("target_obstacle", "obstacle_target")),
    "/mission": {
        "title": "mobman.Mission", "type": "object",
        "properties": {**_HEADER_SCHEMA, "phase": {"type": "string"}, "task": {"type": ["integer", "null"]},
                       "task_name": {"type": ["string", "null"]}, "visual_servo": {"type": "boolean"},
                       "stop": {"type": "boolean"}, "stop_reason": {"type": ["string", "null"]},
                       "d_tar": {"type": ["number", "null"]}},
        "required": ["timestamp", "stamp", "phase"],
    },
}

TOPICS = tuple(PROTOBUF_CHANNELS) + tuple(JSON_CHANNELS)

# The mobman keys (suffixes) the conversion reads.
INPUT_KEYS = ("truth/state", "state/pose", "sensor/joints", "sensor/gripper", "sensor/scan", "sensor/camera",
              "perception/marker", "coord/plan", "coord/weights", "plan/route",
              "telemetry/platform_control/state", "telemetry/arm_control/tool")

# Colours (r, g, b, a).
WALL_RGBA = (0.55, 0.55, 0.6, 1.0)
OBSTACLE_RGBA = (0.6, 0.45, 0.3, 0.9)
MOVER_RGBA = (0.9, 0.5, 0.1, 0.8)
OBJECT_RGBA = (0.85, 0.85, 0.9, 1.0)
MARKER_RGBA = (0.1, 0.8, 0.2, 1.0)
PLACE_RGBA = (0.2, 0.4, 1.0, 0.6)
BASE_RGBA = (0.25, 0.25, 0.28, 0.9)
LINK_RGBA = (0.95, 0.55, 0.1, 1.0)
GRIPPER_RGBA = (0.3, 0.3, 0.35, 1.0)
ELLIPSE_RGBA = (1.0, 0.2, 0.8, 0.4)
ROUTE_RGBA = (0.1, 0.6, 1.0, 1.0)
TARGET_RGBA = (1.0, 0.9, 0.1, 0.9)


class ConversionError(MobmanError):
    """A mobman message lacks what its Foxglove form needs (counted and dropped by the caller)."""


class Out(NamedTuple):
    """One Foxglove message: its topic and either a ``foxglove.messages`` object or a JSON dict."""

    topic: str
    message: Any


@dataclass(frozen=True)
class EncodedSchema:
    """What a channel's schema is in MCAP terms."""

    name: str
    encoding: str  # "protobuf" or "jsonschema"
    data: bytes
    message_encoding: str  # "protobuf" or "json"


def channel_schema(topic: str) -> EncodedSchema:
    """The schema of a Foxglove topic, as written into a recording."""
    if topic in PROTOBUF_CHANNELS:
        s = PROTOBUF_CHANNELS[topic].get_schema()
        return EncodedSchema(s.name, s.encoding, bytes(s.data), "protobuf")
    if topic in JSON_CHANNELS:
        schema = JSON_CHANNELS[topic]
        return EncodedSchema(schema["title"].split(" ")[0], "jsonschema", json.dumps(schema).encode(), "json")
    raise ConversionError(f"no Foxglove channel {topic!r}")


def encode(out: Out) -> bytes:
    """Wire bytes of one message: protobuf for built-in schemas, UTF-8 JSON for the others."""
    if isinstance(out.message, dict):
        return json.dumps(out.message, allow_nan=False).encode()
    return out.message.encode()


# --- small geometry ----------------------------------------------------------------------


def timestamp(stamp: float) -> fm.Timestamp:
    """A Foxglove timestamp from a mobman stamp [s] (simulated time in lockstep, else wall time)."""
    stamp = max(0.0, float(stamp))
    sec = math.floor(stamp)
    return fm.Timestamp(sec=sec, nsec=min(round((stamp - sec) * 1e9), 999_999_999))


def _ts_json(stamp: float) -> dict:
    t = timestamp(stamp)
    return {"sec": t.sec, "nsec": t.nsec}


def quaternion_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (3, 3) (Shepperd's method, w ≥ 0)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    n = math.sqrt(x * x + y * y + z * z + w * w)
    k = (1.0 if w >= 0.0 else -1.0) / n
    return float(k * x), float(k * y), float(k * z), float(k * w)


def _yaw_quat(yaw: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def _pose(x: float, y: float, z: float, q: fm.Quaternion | None = None) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=float(z)),
                   orientation=q if q is not None else fm.Quaternion(w=1.0))


def _pose_of(T: np.ndarray) -> fm.Pose:
    x, y, z, w = quaternion_from_matrix(T[:3, :3])
    return _pose(T[0, 3], T[1, 3], T[2, 3], fm.Quaternion(x=x, y=y, z=z, w=w))


def _color(rgba: tuple[float, float, float, float]) -> fm.Color:
    return fm.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _transform(stamp: fm.Timestamp, parent: str, child: str, T: np.ndarray) -> fm.FrameTransform:
    x, y, z, w = quaternion_from_matrix(T[:3, :3])
    return fm.FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                             translation=fm.Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                             rotation=fm.Quaternion(x=x, y=y, z=z, w=w))


def _segment_cylinder(a: np.ndarray, b: np.ndarray, radius: float, rgba) -> fm.CylinderPrimitive:
    """A cylinder from point a to point b (its axis is the primitive's z)."""
    ax, ay, az = (float(v) for v in a)
    dx, dy, dz = float(b[0]) - ax, float(b[1]) - ay, float(b[2]) - az
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    zx, zy, zz = (dx / length, dy / length, dz / length) if length > 1e-9 else (0.0, 0.0, 1.0)
    # the rotation taking (0, 0, 1) to z: about (0, 0, 1) x z = (-zy, zx, 0) by the angle between them
    s = math.hypot(zx, zy)
    if s < 1e-9:
        q = fm.Quaternion(w=1.0) if zz > 0 else fm.Quaternion(x=1.0, w=0.0)
    else:
        half = math.atan2(s, zz) / 2.0
        k = math.sin(half) / s
        q = fm.Quaternion(x=-zy * k, y=zx * k, z=0.0, w=math.cos(half))
    return fm.CylinderPrimitive(pose=_pose(ax + dx / 2.0, ay + dy / 2.0, az + dz / 2.0, q),
                                size=fm.Vector3(x=2 * radius, y=2 * radius, z=length),
                                bottom_scale=1.0, top_scale=1.0, color=_color(rgba))


def _cylinder(x: float, y: float, z0: float, radius: float, height: float, rgba) -> fm.CylinderPrimitive:
    return fm.CylinderPrimitive(pose=_pose(x, y, z0 + height / 2.0), size=fm.Vector3(x=2 * radius, y=2 * radius, z=height),
                                bottom_scale=1.0, top_scale=1.0, color=_color(rgba))


def _sphere(p, diameter: float, rgba) -> fm.SpherePrimitive:
    return fm.SpherePrimitive(pose=_pose(p[0], p[1], p[2]), size=fm.Vector3(x=diameter, y=diameter, z=diameter),
                              color=_color(rgba))


def _text(p, text: str, size: float = 14.0) -> fm.TextPrimitive:
    return fm.TextPrimitive(pose=_pose(p[0], p[1], p[2]), billboard=True, font_size=size, scale_invariant=True,
                            color=_color((1.0, 1.0, 1.0, 1.0)), text=text)


def _entity(stamp: fm.Timestamp, frame: str, eid: str, **primitives) -> fm.SceneEntity:
    return fm.SceneEntity(timestamp=stamp, frame_id=frame, id=eid, **primitives)


def _num(msg: dict, name: str, default: float | None = None) -> float | None:
    v = msg.get(name, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return default
    return float(v)


def _numd(msg: dict, name: str, default: float) -> float:
    """``msg[name]`` as a finite float, or ``default`` when it is absent or not a finite number."""
    v = _num(msg, name)
    return default if v is None else v


def _need(msg: dict, name: str, key: str) -> Any:
    if name not in msg or msg[name] is None:
        raise ConversionError(f"{key}: {name} is missing")
    return msg[name]


def _array(msg: dict, name: str, key: str, size: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(_need(msg, name, key), dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise ConversionError(f"{key}: {name} holds non-numbers") from exc
    if size is not None and a.size != size:
        raise ConversionError(f"{key}: {name} has {a.size} values, expected {size}")
    if not np.all(np.isfinite(a)):
        raise ConversionError(f"{key}: {name} holds NaN or inf")
    return a


# --- the world ------------------------------------------------------------------------------


def world_scene(scenario: Scenario, stamp: float) -> fm.SceneUpdate:
    """Walls (boxes along the lines), obstacles with their heights, the place targets; one entity each."""
    ts = timestamp(stamp)
    entities = []
    for i, wall in enumerate(scenario.walls):
        a, b = np.asarray(wall.start, float), np.asarray(wall.end, float)
        d = b - a
        mid = (a + b) / 2.0
        cube = fm.CubePrimitive(pose=_pose(mid[0], mid[1], WALL_HEIGHT / 2.0, _yaw_quat(math.atan2(d[1], d[0]))),
                                size=fm.Vector3(x=float(np.linalg.norm(d)), y=WALL_THICKNESS, z=WALL_HEIGHT),
                                color=_color(WALL_RGBA))
        entities.append(_entity(ts, WORLD, f"wall/{i}", cubes=[cube]))
    for i, ob in enumerate(scenario.obstacles):
        cx, cy = float(ob.center[0]), float(ob.center[1])
        label = [_text((cx, cy, ob.height + 0.1), f"obstacle {i} ({ob.height:.2f} m)", 11.0)]
        if ob.shape == "circle":
            entities.append(_entity(ts, WORLD, f"obstacle/{i}", texts=label,
                                    cylinders=[_cylinder(cx, cy, 0.0, ob.radius, ob.height, OBSTACLE_RGBA)]))
        else:
            cube = fm.CubePrimitive(pose=_pose(cx, cy, ob.height / 2.0, _yaw_quat(ob.yaw)),
                                    size=fm.Vector3(x=float(ob.size[0]), y=float(ob.size[1]), z=float(ob.height)),
                                    color=_color(OBSTACLE_RGBA))
            entities.append(_entity(ts, WORLD, f"obstacle/{i}", cubes=[cube], texts=label))
    radii = {o.name: o.radius for o in scenario.objects}
    for i, task in enumerate(scenario.tasks):
        p = np.asarray(task.place, float)
        r = radii.get(task.pick, 0.03) + 0.02
        disc = _cylinder(p[0], p[1], p[2], r, 0.005, PLACE_RGBA)
        entities.append(_entity(ts, WORLD, f"place/{i}", cylinders=[disc],
                                texts=[_text((p[0], p[1], p[2] + 0.15), f"place {i + 1}: {task.pick}", 11.0)]))
    return fm.SceneUpdate(entities=entities)


def objects_scene(scenario: Scenario, stamp: float, objects: dict | None, movers: list | None) -> fm.SceneUpdate:
    """Graspable objects (cylinders with the green marker band) and movers (person-tall cylinders).

    ``objects`` name → base (3,) and ``movers`` (K, 2) from ``truth/state``; None: the scenario's start.
    """
    ts = timestamp(stamp)
    entities = []
    for o in scenario.objects:
        pos = np.asarray(o.position, float)
        if objects and isinstance(objects.get(o.name), (list, tuple)) and len(objects[o.name]) == 3:
            pos = np.asarray(objects[o.name], float)
        band_z = pos[2] + o.grasp_height - robot.MARKER_BAND_HEIGHT / 2.0
        body = _cylinder(pos[0], pos[1], pos[2], o.radius, o.height, OBJECT_RGBA)
        band = _cylinder(pos[0], pos[1], band_z, o.radius * 1.02, robot.MARKER_BAND_HEIGHT, MARKER_RGBA)
        entities.append(_entity(ts, WORLD, f"object/{o.name}", cylinders=[body, band],
                                texts=[_text((pos[0], pos[1], pos[2] + o.height + 0.08), o.name, 11.0)]))
    points = movers if movers is not None else [m.waypoints[0].tolist() for m in scenario.movers]
    for i, (m, p) in enumerate(zip(scenario.movers, points)):
        if len(p) >= 2:
            entities.append(_entity(ts, WORLD, f"mover/{i}",
                                    cylinders=[_cylinder(p[0], p[1], 0.0, m.radius, MOVER_HEIGHT, MOVER_RGBA)]))
    return fm.SceneUpdate(entities=entities)


# --- the robot ------------------------------------------------------------------------------


def _T(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_link(i: int, qi: float) -> np.ndarray:
    """Frame i+1 in frame i (4, 4): the DH step Rz(q) Tz(d) Rx(alpha) of shared/kinematics.py (a = 0)."""
    c, s = math.cos(qi), math.sin(qi)
    ca, sa, d = float(kinematics._COS_ALPHA[i]), float(kinematics._SIN_ALPHA[i]), float(kinematics.DH_D[i])
    return np.array([[c, -s * ca, s * sa, 0.0], [s, c * ca, -c * sa, 0.0], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


_TOOL_IN_FLANGE = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, robot.TOOL_OFFSET], [0, 0, 0, 1.0]])


def robot_transforms(stamp: float, base: tuple[float, float, float], q: np.ndarray) -> fm.FrameTransforms:
    """world → base → laser, arm_base → lwr_link1 … lwr_link7 → tool → camera (each link relative to the last:
    the DH step of its joint, so the chain composes to kinematics.joint_frames)."""
    ts = timestamp(stamp)
    tfs = [
        _transform(ts, WORLD, BASE, robot.platform_to_world(*base)),
        _transform(ts, BASE, LASER, _T(*robot.LASER_MOUNT)),
        _transform(ts, BASE, ARM_BASE, robot.arm_base_in_platform()),
    ]
    parents = (ARM_BASE, *LINK_FRAMES)
    for i, child in enumerate(LINK_FRAMES):
        tfs.append(_transform(ts, parents[i], child, dh_link(i, float(q[i]))))
    tfs.append(_transform(ts, LINK_FRAMES[-1], TOOL, _TOOL_IN_FLANGE))
    tfs.append(_transform(ts, TOOL, CAMERA, robot.camera_in_tool()))
    return fm.FrameTransforms(transforms=tfs)


def robot_scene(stamp: float, q: np.ndarray, opening: float | None) -> fm.SceneUpdate:
    """Footprint (base frame), the link capsules (arm-base frame) and the gripper fingers (tool frame)."""
    ts = timestamp(stamp)
    footprint = _cylinder(0.0, 0.0, 0.0, robot.FOOTPRINT_RADIUS, 0.02, BASE_RGBA)
    body = fm.CubePrimitive(pose=_pose(0.0, 0.0, robot.ARM_MOUNT[2] / 2.0),
                            size=fm.Vector3(x=0.5, y=robot.WHEELBASE - 0.08, z=robot.ARM_MOUNT[2]), color=_color(BASE_RGBA))
    wheels = [fm.CylinderPrimitive(pose=_pose(0.0, side * robot.WHEELBASE / 2.0, robot.WHEEL_DIAMETER / 2.0,
                                              fm.Quaternion(x=math.sin(math.pi / 4), w=math.cos(math.pi / 4))),
                                   size=fm.Vector3(x=robot.WHEEL_DIAMETER, y=robot.WHEEL_DIAMETER, z=0.08),
                                   bottom_scale=1.0, top_scale=1.0, color=_color((0.1, 0.1, 0.1, 1.0))) for side in (-1, 1)]
    frames = kinematics.joint_frames(q)
    cylinders, spheres = [], []
    for (a, b, r), name in zip(LINK_CAPSULES, LINK_NAMES):
        pa, pb = frames[a, :3, 3], frames[b, :3, 3]
        rgba = GRIPPER_RGBA if name == "gripper" else LINK_RGBA
        cylinders.append(_segment_cylinder(pa, pb, r, rgba))
        spheres += [_sphere(pa, 2 * r, rgba), _sphere(pb, 2 * r, rgba)]
    # Fingers: two plates that close along the tool y axis; opening in m between them.
    gap = robot.GRIPPER_MAX_OPENING if opening is None else min(max(opening, 0.0), robot.GRIPPER_MAX_OPENING)
    fingers = [fm.CubePrimitive(pose=_pose(0.0, side * (gap / 2.0 + 0.006), -0.02),
                                size=fm.Vector3(x=0.02, y=0.012, z=0.06), color=_color(GRIPPER_RGBA)) for side in (-1, 1)]
    return fm.SceneUpdate(entities=[
        _entity(ts, BASE, "robot/platform", cylinders=[footprint, *wheels], cubes=[body]),
        _entity(ts, ARM_BASE, "robot/arm", cylinders=cylinders, spheres=spheres),
        _entity(ts, TOOL, "robot/gripper", cubes=fingers,
                texts=[_text((0.0, 0.0, -0.15), f"opening {gap * 100:.1f} cm", 10.0)]),
    ])


# --- sensors, estimate, plan ----------------------------------------------------------------


def laser_scan(msg: dict) -> fm.LaserScan:
    """``sensor/scan`` as a LaserScan in the ``laser`` frame (beams right to left from angle_min)."""
    ranges = _array(msg, "ranges", "sensor/scan")
    a0 = _num(msg, "angle_min")
    inc = _num(msg, "angle_increment")
    if a0 is None or inc is None:
        raise ConversionError("sensor/scan: angle_min or angle_increment is missing")
    return fm.LaserScan(timestamp=timestamp(_numd(msg, "stamp", 0.0)), frame_id=LASER, pose=_pose(0.0, 0.0, 0.0),
                        start_angle=a0, end_angle=a0 + inc * max(len(ranges) - 1, 0), ranges=ranges.tolist())


def camera_image(msg: dict, quality: int = JPEG_QUALITY) -> fm.CompressedImage:
    """``sensor/camera`` (bgr8) as a JPEG CompressedImage in the ``camera`` frame."""
    w, h = int(_need(msg, "width", "sensor/camera")), int(_need(msg, "height", "sensor/camera"))
    data = _need(msg, "data", "sensor/camera")
    if msg.get("encoding", "bgr8") != "bgr8" or not isinstance(data, (bytes, bytearray)) or len(data) != w * h * 3:
        raise ConversionError(f"sensor/camera: expected {w}x{h} bgr8, got {len(data) if hasattr(data, '__len__') else '?'} bytes")
    image = np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ConversionError("sensor/camera: JPEG encoding failed")
    return fm.CompressedImage(timestamp=timestamp(_numd(msg, "stamp", 0.0)), frame_id=CAMERA, data=jpeg.tobytes(), format="jpeg")


def camera_calibration(msg: dict) -> fm.CameraCalibration:
    """The camera's pinhole intrinsics (``sensor/camera.K``), for the 3D panel's camera frustum."""
    K = _array(msg, "K", "sensor/camera", 9)
    w, h = int(_need(msg, "width", "sensor/camera")), int(_need(msg, "height", "sensor/camera"))
    P = [K[0], K[1], K[2], 0.0, K[3], K[4], K[5], 0.0, K[6], K[7], K[8], 0.0]
    return fm.CameraCalibration(timestamp=timestamp(_numd(msg, "stamp", 0.0)), frame_id=CAMERA, width=w, height=h,
                                distortion_model="plumb_bob", D=[0.0] * 5, K=K.tolist(),
                                R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], P=[float(p) for p in P])


def marker_annotations(msg: dict) -> fm.ImageAnnotations:
    """``perception/marker`` drawn on the image: the blob (a circle of its area), where the servo wants it, a label."""
    ts = timestamp(_numd(msg, "stamp", 0.0))
    circles, points, texts = [], [], []
    visible = bool(msg.get("visible", False))
    u, v, area = _numd(msg, "u", 0.0), _numd(msg, "v", 0.0), _numd(msg, "area", 0.0)
    if visible:
        diameter = 2.0 * math.sqrt(max(area, 0.0) / math.pi)
        green = _color((0.1, 1.0, 0.2, 1.0))
        circles.append(fm.CircleAnnotation(timestamp=ts, position=fm.Point2(x=u, y=v), diameter=max(diameter, 4.0),
                                           thickness=2.0, outline_color=green, fill_color=_color((0.1, 1.0, 0.2, 0.15))))
        points.append(fm.PointsAnnotation(timestamp=ts, type=fm.PointsAnnotationType.LineList, thickness=2.0,
                                          points=[fm.Point2(x=u - 6, y=v), fm.Point2(x=u + 6, y=v),
                                                  fm.Point2(x=u, y=v - 6), fm.Point2(x=u, y=v + 6)],
                                          outline_color=green))
    du, dv = _num(msg, "desired_u"), _num(msg, "desired_v")
    if du is not None and dv is not None:
        yellow = _color((1.0, 0.9, 0.1, 1.0))
        points.append(fm.PointsAnnotation(timestamp=ts, type=fm.PointsAnnotationType.LineLoop, thickness=1.0,
                                          points=[fm.Point2(x=du - 5, y=dv - 5), fm.Point2(x=du + 5, y=dv - 5),
                                                  fm.Point2(x=du + 5, y=dv + 5), fm.Point2(x=du - 5, y=dv + 5)],
                                          outline_color=yellow))
    label = (f"marker {msg.get('object') or ''} u={u:.0f} v={v:.0f} area={area:.0f}"
             + (" aligned" if msg.get("aligned") else "")) if visible else "no marker"
    texts.append(fm.TextAnnotation(timestamp=ts, position=fm.Point2(x=4.0, y=14.0), text=label, font_size=12.0,
                                   text_color=_color((1.0, 1.0, 1.0, 1.0)), background_color=_color((0.0, 0.0, 0.0, 0.5))))
    return fm.ImageAnnotations(circles=circles, points=points, texts=texts)


def pose_in_world(stamp: float, x: float, y: float, theta: float) -> fm.PoseInFrame:
    return fm.PoseInFrame(timestamp=timestamp(stamp), frame_id=WORLD, pose=_pose(x, y, 0.0, _yaw_quat(theta)))


def covariance_ellipse(stamp: float, x: float, y: float, theta: float, cov: np.ndarray,
                       sigma: float = ELLIPSE_SIGMA) -> fm.SceneUpdate:
    """The position covariance (the x-y block of ``state/pose.cov``) as a flat ellipse at ``sigma``,
    plus the heading's ±sigma wedge as two lines."""
    ts = timestamp(stamp)
    P = np.asarray(cov, float).reshape(3, 3)
    vals, vecs = np.linalg.eigh((P[:2, :2] + P[:2, :2].T) / 2.0)
    vals = np.maximum(vals, 0.0)
    yaw = math.atan2(vecs[1, 1], vecs[0, 1])  # the major axis (largest eigenvalue last)
    # A visible minimum so a tiny covariance is still a shape, not nothing (1 cm across).
    major, minor = max(2 * sigma * math.sqrt(vals[1]), 0.01), max(2 * sigma * math.sqrt(vals[0]), 0.01)
    ellipse = fm.CylinderPrimitive(pose=_pose(x, y, 0.01, _yaw_quat(yaw)), size=fm.Vector3(x=major, y=minor, z=0.005),
                                   bottom_scale=1.0, top_scale=1.0, color=_color(ELLIPSE_RGBA))
    st = sigma * math.sqrt(max(P[2, 2], 0.0))
    arms = [fm.Point3(x=x, y=y, z=0.02)]
    for a in (theta - st, theta + st):
        arms.append(fm.Point3(x=x + 0.6 * math.cos(a), y=y + 0.6 * math.sin(a), z=0.02))
        arms.append(fm.Point3(x=x, y=y, z=0.02))
    wedge = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0, 0.0), thickness=2.0,
                             scale_invariant=True, points=arms, color=_color(ELLIPSE_RGBA[:3] + (1.0,)))
    return fm.SceneUpdate(entities=[_entity(ts, WORLD, "pose/covariance", cylinders=[ellipse], lines=[wedge])])


def _xy_points(value) -> list[tuple[float, float]]:
    """A route as points: flat [x0, y0, x1, y1, ...] (plan/route), [[x, y], ...], [[x, y, theta], ...] or
    [{"x":…, "y":…}, ...]; bad entries skipped."""
    out: list[tuple[float, float]] = []
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        return out
    if value and all(isinstance(c, (int, float)) for c in value):  # plan/route's flat x0, y0, x1, y1, ...
        value = [value[i:i + 2] for i in range(0, len(value) - 1, 2)]
    for p in value:
        if isinstance(p, dict):
            p = (p.get("x"), p.get("y"))
        if isinstance(p, (list, tuple)) and len(p) >= 2 and all(isinstance(c, (int, float)) and math.isfinite(c) for c in p[:2]):
            out.append((float(p[0]), float(p[1])))
    return out


def route_scene(msg: dict) -> fm.SceneUpdate:
    """``plan/route`` (platform_control's route layer) as a line on the floor through its waypoints."""
    ts = timestamp(_numd(msg, "stamp", 0.0))
    pts: list[tuple[float, float]] = []
    for name in ("waypoints", "points", "route", "path"):
        pts = _xy_points(msg.get(name))
        if pts:
            break
    if not pts:
        return fm.SceneUpdate(deletions=[fm.SceneEntityDeletion(timestamp=ts, type=fm.SceneEntityDeletionType.MatchingId,
                                                                 id="plan/route")])
    line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0, 0.0), thickness=3.0,
                            scale_invariant=True, points=[fm.Point3(x=x, y=y, z=0.03) for x, y in pts],
                            color=_color(ROUTE_RGBA))
    return fm.SceneUpdate(entities=[_entity(ts, WORLD, "plan/route", lines=[line],
                                            spheres=[_sphere((x, y, 0.03), 0.08, ROUTE_RGBA) for x, y in pts])])


def plan_targets(msg: dict) -> fm.SceneUpdate:
    """``coord/plan``: the platform target on the floor and the tool target (a sphere at its pose)."""
    ts = timestamp(_numd(msg, "stamp", 0.0))
    spheres, texts = [], []
    pt = msg.get("platform_target")
    pts = _xy_points([pt]) if pt is not None else []
    if pts:
        spheres.append(_sphere((pts[0][0], pts[0][1], 0.05), 0.12, TARGET_RGBA))
        texts.append(_text((pts[0][0], pts[0][1], 0.3), f"platform target ({msg.get('phase', '')})", 11.0))
    tt = msg.get("tool_target")
    if tt is not None:
        try:
            T = np.asarray(tt, dtype=float).reshape(4, 4)
            if np.all(np.isfinite(T)):
                spheres.append(_sphere(T[:3, 3], 0.04, TARGET_RGBA))
        except (TypeError, ValueError):
            pass  # a malformed optional target is not drawn
    if not spheres:
        return fm.SceneUpdate(deletions=[fm.SceneEntityDeletion(timestamp=ts, type=fm.SceneEntityDeletionType.MatchingId,
                                                                 id="plan/targets")])
    return fm.SceneUpdate(entities=[_entity(ts, WORLD, "plan/targets", spheres=spheres, texts=texts)])


def _header(msg: dict) -> dict:
    stamp = _numd(msg, "stamp", 0.0)
    tick = msg.get("tick")
    return {"timestamp": _ts_json(stamp), "stamp": stamp, "tick": tick if isinstance(tick, int) else None}


def _pick(msg: dict, names: dict[str, str]) -> dict:
    """{out name: msg[field]} for the fields that are there and finite."""
    return {out: v for out, field in names.items() if (v := _num(msg, field)) is not None}


def top_weights(msg: dict) -> dict:
    """``coord/weights`` (Eq. 3-7): w, α per behaviour, γ(retract → mobile)."""
    return {**_header(msg),
            "w": _pick(msg, {"mobile": "w_mobile", "acquisition": "w_acquisition", "retract": "w_retract"}),
            "alpha": _pick(msg, {"mobile": "alpha_mobile", "acquisition": "alpha_acquisition", "retract": "alpha_retract"}),
            "gamma": _pick(msg, {"retract_mobile": "gamma_retract_mobile"})}


def level_weights(msg: dict) -> dict:
    """Platform (Eq. 8-21) or tool (Eq. 22-33) competition from its controller's telemetry."""
    return {**_header(msg),
            "w": _pick(msg, {"target": "w_tar", "obstacle": "w_obs"}),
            "alpha": _pick(msg, {"target": "alpha_tar", "obstacle": "alpha_obs"}),
            "gamma": _pick(msg, {"target_obstacle": "gamma_tar_obs", "obstacle_target": "gamma_obs_tar"})}


def mission_state(plan: dict, d_tar: float | None) -> dict:
    """``coord/plan`` as the mission state: phase, task, servo, stop and its reason."""
    task = plan.get("task")
    reason = plan.get("stop_reason")
    name = plan.get("task_name")
    return {**_header(plan), "phase": str(plan.get("phase", "")), "task": task if isinstance(task, int) else None,
            "task_name": name if isinstance(name, str) else None, "visual_servo": bool(plan.get("visual_servo", False)),
            "stop": bool(plan.get("stop", False)), "stop_reason": reason if isinstance(reason, str) else None,
            "d_tar": d_tar}


# --- the stateful dispatcher ----------------------------------------------------------------


class Converter:
    """Turns each mobman message into its Foxglove messages; holds only the robot's latest state.

    ``scenario`` (optional) gives the static world; without it there is no ``/world``.
    """

    def __init__(self, scenario: Scenario | None = None):
        self.scenario = scenario
        self.base: tuple[float, float, float] | None = None  # platform pose used for world → base
        self.base_is_truth = False
        self.q: np.ndarray | None = None
        self.opening: float | None = None
        self.d_tar: float | None = None
        self._world_sent_at: float | None = None

    def world(self, stamp: float) -> list[Out]:
        """The static world (and the objects at their scenario places) now, whatever the timer."""
        if self.scenario is None:
            return []
        self._world_sent_at = stamp
        return [Out("/world", world_scene(self.scenario, stamp)), Out("/world/objects", objects_scene(self.scenario, stamp, None, None))]

    def _maybe_world(self, stamp: float) -> list[Out]:
        if self.scenario is None:
            return []
        if self._world_sent_at is None or not (0.0 <= stamp - self._world_sent_at < WORLD_EVERY_S):
            self._world_sent_at = stamp
            return [Out("/world", world_scene(self.scenario, stamp))]
        return []

    def _robot(self, stamp: float) -> list[Out]:
        if self.base is None or self.q is None:
            return []
        return [Out("/tf", robot_transforms(stamp, self.base, self.q)), Out("/robot", robot_scene(stamp, self.q, self.opening))]

    def convert(self, key: str, msg: dict) -> list[Out]:
        """The Foxglove messages of one mobman message of key suffix ``key`` (``sensor/scan``).

        Raises ConversionError for a message that lacks what its conversion needs.
        """
        if not isinstance(msg, dict):
            raise ConversionError(f"{key}: not a map")
        stamp = _numd(msg, "stamp", 0.0)
        out = self._maybe_world(stamp)
        if key == "truth/state":
            x, y, th = (_num(msg, n) for n in ("x", "y", "theta"))
            if x is None or y is None or th is None:
                raise ConversionError("truth/state: x, y or theta is missing")
            self.base, self.base_is_truth = (x, y, th), True
            q = msg.get("q")
            if isinstance(q, (list, tuple, np.ndarray)) and len(q) == kinematics.N_JOINTS:
                self.q = _array(msg, "q", key, kinematics.N_JOINTS)
            opening = _num(msg, "gripper_opening")
            self.opening = opening if opening is not None else self.opening
            out.append(Out("/pose/true", pose_in_world(stamp, x, y, th)))
            # In simulation the robot is drawn from the truth of one tick: pose and joints together.
            out += self._robot(stamp)
            if self.scenario is not None:
                objects = msg.get("objects") if isinstance(msg.get("objects"), dict) else None
                movers = msg.get("movers") if isinstance(msg.get("movers"), list) else None
                out.append(Out("/world/objects", objects_scene(self.scenario, stamp, objects, movers)))
        elif key == "state/pose":
            x, y, th = (_num(msg, n) for n in ("x", "y", "theta"))
            if x is None or y is None or th is None:
                raise ConversionError("state/pose: x, y or theta is missing")
            if not self.base_is_truth:
                self.base = (x, y, th)  # hardware: no truth, the robot is drawn where it thinks it is
            out.append(Out("/pose/estimated", pose_in_world(stamp, x, y, th)))
            if msg.get("cov") is not None:
                out.append(Out("/pose/covariance", covariance_ellipse(stamp, x, y, th, _array(msg, "cov", key, 9))))
        elif key == "sensor/joints":
            if not self.base_is_truth:  # hardware: the measured joints on the estimated pose
                self.q = _array(msg, "q", key, kinematics.N_JOINTS)
                out += self._robot(stamp)
        elif key == "sensor/gripper":
            opening = _num(msg, "opening")
            if opening is not None and not self.base_is_truth:
                self.opening = opening  # m between the fingers (sim/gripper.py, the PG70 bridge)
        elif key == "sensor/scan":
            out.append(Out("/scan", laser_scan(msg)))
        elif key == "sensor/camera":
            out.append(Out("/camera/image", camera_image(msg)))
            out.append(Out("/camera/calibration", camera_calibration(msg)))  # ~0.3 kB: with every frame
        elif key == "perception/marker":
            out.append(Out("/camera/annotations", marker_annotations(msg)))
        elif key == "coord/weights":
            self.d_tar = _num(msg, "d_tar")
            out.append(Out("/weights/top", top_weights(msg)))
        elif key == "telemetry/platform_control/state":
            out.append(Out("/weights/platform", level_weights(msg)))
        elif key == "telemetry/arm_control/tool":
            out.append(Out("/weights/tool", level_weights(msg)))
        elif key == "coord/plan":
            out.append(Out("/mission", mission_state(msg, self.d_tar)))
            out.append(Out("/plan/targets", plan_targets(msg)))
        elif key == "plan/route":
            out.append(Out("/plan/route", route_scene(msg)))
        return out
