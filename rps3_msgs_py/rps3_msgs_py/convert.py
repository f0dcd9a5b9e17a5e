"""Messages -> NumPy, duck-typed: the same functions read rclpy messages and rosbags' decoded ones.

Each reader checks the layout of :mod:`rps3_msgs_py.contract` (names, lengths, finite values) and
raises :class:`MessageLayoutError` naming the field, so a malformed message never reaches the core.
The writers (NumPy -> rclpy messages) live in :mod:`rps3_msgs_py.ros`.
"""
from __future__ import annotations

import numpy as np

from . import contract as c


class MessageLayoutError(ValueError):
    """A message does not follow the contract; the text names the field."""


def _names(got, expected, field: str) -> None:
    if tuple(got) != tuple(expected):
        raise MessageLayoutError(f"{field} = {list(got)}: expected {list(expected)}")


def _vector(values, length: int, field: str, allow_empty: bool = False) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if allow_empty and array.size == 0:
        return array
    if array.shape != (length,):
        raise MessageLayoutError(f"{field}: expected {length} values, got {array.size}")
    if not np.isfinite(array).all():
        bad = int(np.flatnonzero(~np.isfinite(array))[0])
        raise MessageLayoutError(f"{field}[{bad}] = {array[bad]}: must be finite")
    return array


def stamp_ns(msg) -> int:
    return c.stamp_to_ns(msg.header.stamp)


def rod_positions(msg) -> np.ndarray:
    """joint_states -> l (3,) m."""
    _names(msg.name, c.ROD_NAMES, "joint_states.name")
    return _vector(msg.position, 3, "joint_states.position")


def pressures(msg) -> tuple[np.ndarray, np.ndarray, float]:
    """pressures -> (p_a (3,), p_b (3,), p_s) Pa absolute."""
    _names(msg.name, c.PRESSURE_NAMES, "pressures.name")
    values = _vector(msg.effort, 7, "pressures.effort")
    return values[0:3], values[3:6], float(values[6])


def valve_voltages(msg, low: float = 0.0, high: float = 10.0) -> np.ndarray:
    """valve_voltages -> u (3,) V, refused outside [low, high]."""
    _names(msg.name, c.VALVE_NAMES, "valve_voltages.name")
    u = _vector(msg.effort, 3, "valve_voltages.effort")
    for i, v in enumerate(u):
        if not low <= v <= high:
            raise MessageLayoutError(f"valve_voltages.effort[{i}] = {v:g} V: must be in {low:g}-{high:g} V")
    return u


def desired(msg) -> dict:
    """desired -> {"time_from_start_ns", "position", "velocity", "acceleration", "jerk" (3,) rods,
    "posture", "posture_dot", "posture_ddot", "posture_dddot" (3,)}."""
    _names(msg.joint_names, c.DESIRED_NAMES, "desired.joint_names")
    if len(msg.points) != 1:
        raise MessageLayoutError(f"desired.points: expected 1 point, got {len(msg.points)}")
    p = msg.points[0]
    q = _vector(p.positions, 6, "desired.points[0].positions")
    v = _vector(p.velocities, 6, "desired.points[0].velocities")
    a = _vector(p.accelerations, 6, "desired.points[0].accelerations")
    j = _vector(p.effort, 6, "desired.points[0].effort (jerk)")
    tfs = p.time_from_start
    return {"time_from_start_ns": int(tfs.sec) * 1_000_000_000 + int(tfs.nanosec),
            "position": q[:3], "velocity": v[:3], "acceleration": a[:3], "jerk": j[:3],
            "posture": q[3:], "posture_dot": v[3:], "posture_ddot": a[3:], "posture_dddot": j[3:]}


def vehicle_motion(msg) -> tuple[np.ndarray, np.ndarray]:
    """vehicle_motion (sensor_msgs/Imu) -> (specific force (3,) m/s^2, angular rate (3,) rad/s)."""
    a, w = msg.linear_acceleration, msg.angular_velocity
    return (_vector([a.x, a.y, a.z], 3, "vehicle_motion.linear_acceleration"),
            _vector([w.x, w.y, w.z], 3, "vehicle_motion.angular_velocity"))


def estimates(msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """estimates -> (theta (3,3) rows [b, A_f, theta3], theta_b (3,), load deviation (4,))."""
    _names(msg.name, c.ESTIMATE_NAMES, "estimates.name")
    values = _vector(msg.position, len(c.ESTIMATE_NAMES), "estimates.position")
    return values[:9].reshape(3, 3), values[9:12], values[12:]


def initial_parameters(msg) -> dict:
    """initial_parameters -> {"theta0" (3,3), "mass", "first_moment" (3,), "inertia" (6,), "condition_number"}."""
    _names(msg.name, c.INITIAL_PARAMETER_NAMES, "initial_parameters.name")
    values = _vector(msg.position, len(c.INITIAL_PARAMETER_NAMES), "initial_parameters.position")
    return {"theta0": values[:9].reshape(3, 3), "mass": float(values[9]),
            "first_moment": values[10:13].copy(), "inertia": values[13:19].copy(),
            "condition_number": float(values[19])}


def ground_truth(msg) -> dict:
    """ground_truth -> {attribute: value(s)} with the GroundTruth attribute names."""
    _names(msg.name, c.GROUND_TRUTH_NAMES, "ground_truth.name")
    values = _vector(msg.position, len(c.GROUND_TRUTH_NAMES), "ground_truth.position")
    return ground_truth_from_vector(values)


def ground_truth_from_vector(values) -> dict:
    out: dict = {}
    for j, (_, attr, i) in enumerate(c.GROUND_TRUTH_FIELDS):
        if i is None:
            out[attr] = float(values[j])
        else:
            out.setdefault(attr, []).append(float(values[j]))
    return {k: (np.array(v) if isinstance(v, list) else v) for k, v in out.items()}


def _whole_attributes(fields) -> tuple[str, ...]:
    """The GroundTruth attributes the ground_truth fields take whole, in order (each array's
    elements 0..n-1 in turn, a scalar once), so that the vector is one concatenation."""
    attributes: list[str] = []
    for _, attr, i in fields:
        if i in (None, 0):
            attributes.append(attr)
        elif attributes[-1] != attr:
            raise ValueError(f"contract.GROUND_TRUTH_FIELDS: {attr}[{i}] does not follow {attr}[{i - 1}]")
    return tuple(attributes)


_GROUND_TRUTH_ATTRIBUTES = _whole_attributes(c.GROUND_TRUTH_FIELDS)


def ground_truth_vector(truth) -> np.ndarray:
    """A GroundTruth-like object (attributes) -> the ``position`` vector of ground_truth."""
    parts = [getattr(truth, attr) for attr in _GROUND_TRUTH_ATTRIBUTES]
    # the plant publishes this every period: np.ravel only where a part is not a flat array
    out = np.concatenate([part if type(part) is np.ndarray and part.ndim == 1 else np.ravel(part)
                          for part in parts])
    if out.size != len(c.GROUND_TRUTH_FIELDS):
        raise ValueError(f"ground truth: {out.size} values for {len(c.GROUND_TRUTH_FIELDS)} fields "
                         "(an attribute has the wrong length)")
    return out
