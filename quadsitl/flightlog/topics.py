"""The flight log's topics: the one place that names them and says what their messages hold.

Every channel is JSON (message encoding "json") with a JSON Schema (schema encoding
"jsonschema"), so Foxglove plots any field and its 3D panel shows the foxglove.* topics without
configuration. Log time (MCAP log_time and publish_time) is *simulated* time in ns: the
autopilot's clock, HIL_SENSOR.time_usec × 1000. Units are SI and in the field names; frames are
tagged (_ned: local NED at the EKF origin, the first 3-D GPS fix; _frd: body front-right-down).
NaN (an uncontrolled setpoint axis, PX4 semantics) is written as null.

Stable topics (analysis tools may rely on the fields marked *):

/mavlink/<link>/<in|out>   every MAVLink frame on a link (sim, gcs, api), in each direction: msgid*,
                           name*, sysid*, compid*, seq, raw_b64* (the whole frame, header to
                           CRC/signature); decode lazily with flightlog.reader.decode_frame.
/estimator/state           EKF output per control tick: pos_ned_m*, vel_ned_mps*, q_wxyz*,
                           rpy_rad*, rates_frd_radps, biases, cov_diag (16, the order of
                           estimator.state.ERROR_STATE_NAMES), pos_std_ned_m*, att_std_ned_rad.
/control/cascade           per control tick: mode*, armed*, landed, controller*, branch*,
                           solve_s*, cycle_s, pos_ran, trajectory* (the navigator's setpoint:
                           pos_ned_m*, vel_ned_mps, acc_ned_mps2, yaw_rad*), rpy_sp_rad*, then
                           each cascade level: position (vel_sp_ned_mps, acc_sp_ned_mps2,
                           thrust_sp_ned_n, q_sp_wxyz*, integrators, saturation), attitude
                           (rates_sp_frd_radps, att_err_frd_rad), rate (ang_acc_sp_frd_radps2,
                           errors, integrators), torque_sp_frd_nm, mixer (rotor_thrust_n,
                           thrust_n, torque_frd_nm), motor_cmd* (what was sent, [0, 1]). A
                           controller status of another shape is logged whole under "cascade".
/truth/state               the simulator's ground truth (HIL_STATE_QUATERNION on the sim link):
                           pos_ned_m* (null until the origin is known), vel_ned_mps*, q_wxyz*,
                           rpy_rad*, rates_frd_radps, lat_deg, lon_deg, alt_m.
/events                    kind* (mode, armed, landed, statustext, log_start, ...), text*, and
                           kind-specific fields; written when something changes.
/mission/plan              the mission items (seq*, command*, frame, x, y, z, param1..4) and their
                           NED points* (pos_ned_m, null for items without a place); written at the
                           start of every file and whenever the plan changes.
/recorder/stats            the recorder's own health, 1 Hz of wall time: written, dropped, queue,
                           wall seconds the lockstep loop waited for the writer (catch_up_s).
/tf                        foxglove.FrameTransforms: map (ENU, z up, for the 3D panel) → ned →
                           base_link_frd (estimate) and ned → truth_frd (ground truth); at
                           every viz_every-th tick / truth sample (decimated: the 3D panel
                           needs no more).
/vehicle/pose, /truth/pose foxglove.PoseInFrame in frame "ned".
/setpoint/pose             foxglove.PoseInFrame: the navigator's position setpoint and yaw (the
                           trajectory above), at the /vehicle/pose rate; absent while a
                           position axis is free (NaN).
/mission/path              foxglove.PosesInFrame: the planned path's waypoints in frame "ned".

Live view only (``--foxglove-port``, flightlog.live_view; not in the MCAP file, where Foxglove
draws a path from /vehicle/pose's history instead):

/vehicle/path              foxglove.SceneUpdate: the flown path (the estimate) as one line strip
                           in frame "ned", a point per 0.25 m moved, re-sent a few times a second.
/mission/scene             foxglove.SceneUpdate: the planned path as a line strip through the
                           mission's waypoints with a sphere at each; re-sent when it changes
                           and to each client that subscribes.
"""
from __future__ import annotations

import json

MAVLINK_PREFIX = "/mavlink/"
ESTIMATOR_STATE = "/estimator/state"
CONTROL_CASCADE = "/control/cascade"
TRUTH_STATE = "/truth/state"
EVENTS = "/events"
MISSION_PLAN = "/mission/plan"
RECORDER_STATS = "/recorder/stats"
TF = "/tf"
VEHICLE_POSE = "/vehicle/pose"
TRUTH_POSE = "/truth/pose"
SETPOINT_POSE = "/setpoint/pose"
MISSION_PATH = "/mission/path"
VEHICLE_PATH = "/vehicle/path"      # live view only
MISSION_SCENE = "/mission/scene"    # live view only
LIVE_ONLY = (VEHICLE_PATH, MISSION_SCENE)

FRAME_MAP = "map"
FRAME_NED = "ned"
FRAME_BODY = "base_link_frd"
FRAME_TRUTH = "truth_frd"

DIRECTIONS = ("in", "out")


def mavlink_topic(link: str, direction: str) -> str:
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be 'in' or 'out', got {direction!r}")
    if not link or "/" in link:
        raise ValueError(f"link name must be a non-empty word, got {link!r}")
    return f"{MAVLINK_PREFIX}{link}/{direction}"


# ---- JSON Schema helpers -----------------------------------------------------------------
def _num(desc: str) -> dict:
    return {"type": ["number", "null"], "description": desc}


def _vec(n: int, desc: str) -> dict:
    return {"type": "array", "items": {"type": ["number", "null"]}, "minItems": n,
            "maxItems": n, "description": desc}


def _obj(title: str, desc: str, props: dict, required=(), extra: bool = False) -> dict:
    s = {"title": title, "description": desc, "type": "object", "properties": props}
    if required:
        s["required"] = list(required)
    if extra:
        s["additionalProperties"] = True
    return s


_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC3 = {"title": "foxglove.Vector3", "type": "object",
         "properties": {k: {"type": "number"} for k in "xyz"}, "required": ["x", "y", "z"]}
_QUAT = {"title": "foxglove.Quaternion", "type": "object",
         "properties": {k: {"type": "number"} for k in "xyzw"},
         "required": ["x", "y", "z", "w"]}
_POSE = {"title": "foxglove.Pose", "type": "object",
         "properties": {"position": _VEC3, "orientation": _QUAT},
         "required": ["position", "orientation"]}

# Foxglove's well-known schemas (their JSON Schema files, trimmed to the fields we write); the
# names must be exactly these for the 3D panel to recognise them.
FOXGLOVE_FRAME_TRANSFORM = _obj(
    "foxglove.FrameTransform", "A transform between two reference frames in 3D space",
    {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
     "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT},
    ("timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"))
FOXGLOVE_FRAME_TRANSFORMS = _obj(
    "foxglove.FrameTransforms", "An array of FrameTransform messages",
    {"transforms": {"type": "array", "items": FOXGLOVE_FRAME_TRANSFORM}}, ("transforms",))
FOXGLOVE_POSE_IN_FRAME = _obj(
    "foxglove.PoseInFrame", "A timestamped pose for an object or reference frame in 3D space",
    {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    ("timestamp", "frame_id", "pose"))
FOXGLOVE_POSES_IN_FRAME = _obj(
    "foxglove.PosesInFrame", "An array of timestamped poses for an object or reference frame",
    {"timestamp": _TIME, "frame_id": {"type": "string"},
     "poses": {"type": "array", "items": _POSE}},
    ("timestamp", "frame_id", "poses"))

_COLOR = {"title": "foxglove.Color", "type": "object",
          "properties": {k: {"type": "number"} for k in "rgba"}}
_DURATION = {"type": "object", "title": "duration",
             "properties": {"sec": {"type": "integer"},
                            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_LINE = _obj("foxglove.LinePrimitive", "A primitive representing a series of points connected "
             "by lines", {
                 "type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, "
                          "2 LINE_LIST"},
                 "pose": _POSE, "thickness": {"type": "number"},
                 "scale_invariant": {"type": "boolean"},
                 "points": {"type": "array", "items": _VEC3 | {"title": "foxglove.Point3"}},
                 "color": _COLOR, "colors": {"type": "array", "items": _COLOR},
                 "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}})
_SPHERE = _obj("foxglove.SpherePrimitive", "A primitive representing a sphere or ellipsoid",
               {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_ANY_ARRAY = {"type": "array", "items": {"type": "object"}}
_ENTITY = _obj(
    "foxglove.SceneEntity", "A visual element in a 3D scene",
    {"timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
     "lifetime": _DURATION, "frame_locked": {"type": "boolean"}, "metadata": _ANY_ARRAY,
     "arrows": _ANY_ARRAY, "cubes": _ANY_ARRAY,
     "spheres": {"type": "array", "items": _SPHERE}, "cylinders": _ANY_ARRAY,
     "lines": {"type": "array", "items": _LINE}, "triangles": _ANY_ARRAY,
     "texts": _ANY_ARRAY, "models": _ANY_ARRAY})
FOXGLOVE_SCENE_UPDATE = _obj(
    "foxglove.SceneUpdate", "An update to the entities displayed in a 3D scene",
    {"deletions": _ANY_ARRAY, "entities": {"type": "array", "items": _ENTITY}})

MAVLINK_FRAME = _obj(
    "quadsitl.MavlinkFrame", "One MAVLink frame as it crossed the link (raw bytes, base64)",
    {"msgid": {"type": "integer"}, "name": {"type": "string"},
     "sysid": {"type": "integer"}, "compid": {"type": "integer"},
     "seq": {"type": "integer"},
     "raw_b64": {"type": "string", "description": "the frame, magic byte to checksum"}},
    ("msgid", "name", "sysid", "compid", "raw_b64"))

ESTIMATOR = _obj(
    "quadsitl.EstimatorState", "EKF output at the control tick (output predictor state)",
    {"t_s": _num("simulated time, s"),
     "pos_ned_m": _vec(3, "position, local NED"), "vel_ned_mps": _vec(3, "velocity NED"),
     "q_wxyz": _vec(4, "attitude, body FRD → NED"),
     "rpy_rad": _vec(3, "roll, pitch, yaw (3-2-1)"),
     "rates_frd_radps": _vec(3, "body rates minus gyro bias"),
     "gyro_bias_frd_radps": _vec(3, ""), "accel_bias_frd_mps2": _vec(3, ""),
     "baro_bias_m": _num(""),
     "cov_diag": _vec(16, "error-state variances, ERROR_STATE_NAMES order"),
     "pos_std_ned_m": _vec(3, "1σ position"), "vel_std_ned_mps": _vec(3, "1σ velocity"),
     "att_std_ned_rad": _vec(3, "1σ attitude (NED rotation vector)"),
     "aligned": {"type": "boolean"}, "gps_aided": {"type": "boolean"},
     "converged": {"type": "boolean"}},
    ("t_s", "pos_ned_m", "vel_ned_mps", "q_wxyz", "rpy_rad"))

_TRAJECTORY = _obj(
    "quadsitl.TrajectorySetpoint", "navigator output, PX4 trajectory_setpoint (null = free)",
    {"pos_ned_m": _vec(3, ""), "vel_ned_mps": _vec(3, ""), "acc_ned_mps2": _vec(3, ""),
     "yaw_rad": _num(""), "yaw_rate_radps": _num("")})

CASCADE = _obj(
    "quadsitl.Cascade", "One control tick: setpoints at every cascade level and the outputs",
    {"t_s": _num("simulated time, s"), "mode": {"type": "string"},
     "armed": {"type": "boolean"}, "landed": {"type": "boolean"},
     "controller": {"type": "string", "description": "active controller (pid, mpc, nmpc)"},
     "branch": {"type": "string", "description": "active branch of a switching controller"},
     "solve_s": _num("optimiser solve time (wall), null for PID"),
     "cycle_s": _num("the previous tick's compute (wall)"),
     "trajectory": _TRAJECTORY,
     "pos_ran": {"type": "boolean"},
     "rpy_sp_rad": _vec(3, "attitude setpoint as roll, pitch, yaw"),
     "position": _obj("quadsitl.PositionStage", "position loop outputs", {
         "vel_sp_ned_mps": _vec(3, ""), "acc_sp_ned_mps2": _vec(3, ""),
         "thrust_sp_ned_n": _vec(3, ""), "thrust_sp_n": _num(""),
         "q_sp_wxyz": _vec(4, "attitude setpoint"), "yaw_sp_rad": _num(""),
         "vel_int_ned_mps2": _vec(3, ""), "sat_xy": {"type": "boolean"},
         "sat_z": {"type": "boolean"}, "valid": {"type": "boolean"},
         "failsafe": {"type": "boolean"}}),
     "attitude": _obj("quadsitl.AttitudeStage", "attitude loop outputs", {
         "rates_sp_frd_radps": _vec(3, ""), "att_err_frd_rad": _vec(3, "")}),
     "rate": _obj("quadsitl.RateStage", "rate loop outputs", {
         "ang_acc_sp_frd_radps2": _vec(3, ""), "rate_err_frd_radps": _vec(3, ""),
         "rate_int_frd_radps2": _vec(3, "")}),
     "torque_sp_frd_nm": _vec(3, "torque demand"),
     "mixer": _obj("quadsitl.MixerStage", "allocation", {
         "rotor_thrust_n": _vec(4, ""), "thrust_n": _num(""), "torque_frd_nm": _vec(3, "")}),
     "cascade": {"type": "object", "additionalProperties": True,
                 "description": "another controller's status, whole (instead of the stages)"},
     "motor_cmd": _vec(4, "commands sent to the motors, [0, 1]")},
    ("t_s", "mode", "armed", "trajectory", "motor_cmd"), extra=True)

TRUTH = _obj(
    "quadsitl.TruthState", "The simulator's ground truth (HIL_STATE_QUATERNION)",
    {"t_s": _num("simulated time, s"), "pos_ned_m": _vec(3, "null until the origin is known"),
     "vel_ned_mps": _vec(3, ""), "q_wxyz": _vec(4, "body FRD → NED"), "rpy_rad": _vec(3, ""),
     "rates_frd_radps": _vec(3, ""), "lat_deg": _num(""), "lon_deg": _num(""),
     "alt_m": _num("AMSL")},
    ("t_s", "vel_ned_mps", "q_wxyz"))

EVENT = _obj(
    "quadsitl.Event", "Something changed: mode, arming, landing, a STATUSTEXT, the log itself",
    {"kind": {"type": "string"}, "text": {"type": "string"}, "t_s": _num("")},
    ("kind", "text"), extra=True)

_ITEM = _obj("quadsitl.MissionItem", "", {
    "seq": {"type": "integer"}, "command": {"type": "integer"}, "frame": {"type": "integer"},
    "x": {"type": "integer"}, "y": {"type": "integer"}, "z": _num(""),
    "param1": _num(""), "param2": _num(""), "param3": _num(""), "param4": _num(""),
    "pos_ned_m": _vec(3, "the item's place in local NED, null if it has none")})
MISSION = _obj("quadsitl.MissionPlan", "The mission as the vehicle holds it",
               {"items": {"type": "array", "items": _ITEM}}, ("items",))

STATS = _obj("quadsitl.RecorderStats", "The recorder's own counters", {
    "written": {"type": "integer"}, "dropped": {"type": "integer"},
    "queued": {"type": "integer"}, "bytes": {"type": "integer"}}, extra=True)

# topic → (schema name, schema); /mavlink/... topics all use MAVLINK_FRAME.
SCHEMAS: dict[str, dict] = {
    ESTIMATOR_STATE: ESTIMATOR, CONTROL_CASCADE: CASCADE, TRUTH_STATE: TRUTH, EVENTS: EVENT,
    MISSION_PLAN: MISSION, RECORDER_STATS: STATS, TF: FOXGLOVE_FRAME_TRANSFORMS,
    VEHICLE_POSE: FOXGLOVE_POSE_IN_FRAME, TRUTH_POSE: FOXGLOVE_POSE_IN_FRAME,
    SETPOINT_POSE: FOXGLOVE_POSE_IN_FRAME, MISSION_PATH: FOXGLOVE_POSES_IN_FRAME,
    VEHICLE_PATH: FOXGLOVE_SCENE_UPDATE, MISSION_SCENE: FOXGLOVE_SCENE_UPDATE,
}


def schema_for(topic: str) -> dict:
    if topic.startswith(MAVLINK_PREFIX):
        return MAVLINK_FRAME
    try:
        return SCHEMAS[topic]
    except KeyError:
        raise KeyError(f"{topic!r} is not a flight-log topic (see quadsitl.flightlog.topics)") \
            from None


def schema_bytes(schema: dict) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()
