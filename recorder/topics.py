"""The topics of a recording: name -> (schema name, JSON schema). Every message is a JSON object; times are
seconds on the application's monotonic clock, ``t`` (when it was logged) first.

The schemas give each top level's fields and types (what Foxglove lists and plots); nested objects stay loose.
A NaN or infinite number is written as null (JSON has neither).
``/camera/depth`` is Foxglove's own ``foxglove.CompressedImage`` (a 16-bit PNG) plus our ``seq``, so Foxglove's
Image panel shows it; its ``timestamp`` is wall time like every message's log time.
"""

from __future__ import annotations

from typing import Any

Schema = dict[str, Any]

NUM: Schema = {"type": "number"}
INT: Schema = {"type": "integer"}
STR: Schema = {"type": "string"}
BOOL: Schema = {"type": "boolean"}
OBJ: Schema = {"type": "object"}
OBJ_OR_NULL: Schema = {"type": ["object", "null"]}
NUM_OR_NULL: Schema = {"type": ["number", "null"]}
VEC3: Schema = {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3}
QUAT: Schema = {"type": "array", "items": NUM, "minItems": 4, "maxItems": 4}
TRAJ: Schema = {
    "type": ["object", "null"],
    "description": "A piecewise quintic: per segment, coeffs[axis][power] (3 x 6), NED metres, from stamp_s.",
    "properties": {
        "stamp_s": NUM,
        "segments": {"type": "array", "items": {"type": "object", "properties": {
            "duration_s": NUM, "coeffs": {"type": "array", "items": {"type": "array", "items": NUM}}}}},
        "planner": STR,
    },
}


def _obj(title: str, props: dict[str, Schema]) -> Schema:
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


def _msg(title: str, **props: Schema) -> tuple[str, Schema]:
    return title, _obj(title, {"t": NUM, **props})


TOPICS: dict[str, tuple[str, Schema]] = {
    "/config": _msg("flightstack.Config", onboard=OBJ, perception=OBJ_OR_NULL, planners=OBJ_OR_NULL,
                    model=OBJ_OR_NULL, version=STR),
    "/vehicle/state": _msg("flightstack.VehicleState", pos_stamp_s=NUM, pos_ned_m=VEC3, vel_ned_m_s=VEC3,
                           acc_ned_m_s2=VEC3, yaw_rad=NUM, flight_mode=STR, armed=BOOL, landed_state=STR,
                           fix=STR),
    "/rc": _msg("flightstack.RC", pulse_us=NUM_OR_NULL, valid=BOOL, rtg=NUM_OR_NULL, source=STR),
    "/gcs/command": _msg("flightstack.Command", command=STR, params=OBJ, result=STR),
    "/gcs/param": _msg("flightstack.Param", name=STR, value={}),
    "/camera/depth": ("foxglove.CompressedImage", _obj("foxglove.CompressedImage", {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                                       "nsec": {"type": "integer", "minimum": 0,
                                                                "maximum": 999999999}}},
        "frame_id": STR,
        "format": {"type": "string", "description": "png: 16-bit grayscale, depth in the camera's units"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "seq": INT,
    })),
    "/map/fused": _msg("flightstack.FusedFrame", seq=INT, stamp_s=NUM, frame_index=INT,
                       pose=_obj("pose", {"pos_ned_m": VEC3, "q_ned_frd": QUAT}), depth_scale_m=NUM,
                       intrinsics=_obj("intrinsics", {"width": INT, "height": INT, "fx": NUM, "fy": NUM,
                                                      "cx": NUM, "cy": NUM}),
                       layout={"type": "string", "enum": ["sampled", "full", "off"],
                               "description": "the /camera/depth frame of this seq: strided, whole, or none"},
                       shape={"type": "array", "items": INT, "description": "[rows, cols]; [] without a frame"},
                       stride_px=INT),
    "/planner/step": _msg("flightstack.PlanStep", step=INT, frames_fused=INT, pos_ned_m=VEC3, yaw_rad=NUM,
                          ref_pos_ned_m=VEC3, ref_vel_ned_m_s=VEC3, ref_acc_ned_m_s2=VEC3, goal_ned_m=VEC3,
                          rtg=NUM_OR_NULL, held=BOOL, current=TRAJ,
                          result=_obj("result", {"planner": STR, "reasons": {"type": "array", "items": STR},
                                                 "plan": TRAJ, "meta": OBJ}),
                          decision=_obj("decision", {"flown": TRAJ, "new": BOOL, "gated": BOOL,
                                                     "reason": {"type": ["string", "null"]}}),
                          latency_ms=NUM),
    "/setpoint": _msg("flightstack.Setpoint", pos_ned_m=VEC3, vel_ned_m_s=VEC3, acc_ned_m_s2=VEC3, yaw_rad=NUM,
                      planner=STR),
    "/safety/geofence": _msg("flightstack.Geofence", home_ned_m=VEC3, config=OBJ),
    "/safety/watchdog": _msg("flightstack.Watchdog", name=STR, age_s=NUM, max_age_s=NUM, action=STR, new=BOOL),
    "/mode": _msg("flightstack.Transition", t_s=NUM, **{"from": STR, "to": STR}, cause=STR),
    "/recorder/status": _msg("flightstack.RecorderStatus", text=STR),
}
"""Every topic a recording has, in registration order."""

DEPTH_TOPIC = "/camera/depth"
STATUS_TOPIC = "/recorder/status"
