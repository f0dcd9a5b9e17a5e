"""The contract on rclpy: QoS profiles and message writers (NumPy -> message or CDR bytes).

Two kinds of writer with one payload layout per stream (the ``*_payload`` functions): ``fill_*``
fill a message object built once per publisher (names set once; tests and occasional messages),
``encode_*`` write the same message as CDR bytes through a rps3_msgs_py.cdr encoder (the 1 kHz
publishers: ``publisher.publish(bytes)`` skips rclpy's conversion and serialisation).
"""
from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Duration, Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from . import cdr, contract as c

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos_profile(spec: c.QosSpec) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
                      reliability=_RELIABILITY[spec.reliability], durability=_DURABILITY[spec.durability])


def topic_qos(topic: c.Topic, clock_mode: str, recorder: bool = False) -> QoSProfile:
    return qos_profile(c.qos_for(topic, clock_mode, recorder))


def doubles(values) -> array.array:
    """A float64 buffer rclpy accepts for sequence<double> without per-element checks."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def set_stamp(header, stamp_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)


def time_msg(stamp_ns: int) -> Time:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


# ---- writers -------------------------------------------------------------------------------------
def pressure_payload(p_a, p_b, p_s: float) -> np.ndarray:
    """The pressure stream's effort: p_a (3), p_b (3), p_s, in Pa (contract.PRESSURE_NAMES)."""
    return np.concatenate([p_a, p_b, [p_s]])


def estimate_payload(theta, theta_b, load=None) -> np.ndarray:
    """The estimate stream's position: theta row by row, theta_b, then the load deviation (zeros
    for None) (contract.ESTIMATE_NAMES)."""
    return np.concatenate([np.ravel(theta), np.ravel(theta_b),
                           np.zeros(len(c.LOAD_NAMES)) if load is None else np.ravel(load)])


def encode_plan(encoder: cdr.JointTrajectoryEncoder, episode: c.Episode, trajectory, first: int = 0,
                count: int | None = None) -> np.ndarray:
    """desired(k) of samples ``first`` .. ``first + count - 1`` of ``episode`` (default: all from
    ``first``) from its plan (a rps3.trajectory.JointTrajectory, clamped to its ends as
    JointTrajectory.reference is), row k - first of a (count, bytes) uint8 array: what
    :func:`encode_desired` gives for each sample, encoded at once."""
    last = episode.samples if count is None else min(first + count, episode.samples)
    k = np.arange(first, last)
    row = np.clip(k, 0, trajectory.time.size - 1)
    t = trajectory
    return encoder.encode_all(episode.start_ns + k * c.CONTROL_PERIOD_NS,
                              np.hstack([t.position[row], t.posture[row]]),
                              np.hstack([t.velocity[row], t.posture_dot[row]]),
                              np.hstack([t.acceleration[row], t.posture_ddot[row]]),
                              np.hstack([t.jerk[row], t.posture_dddot[row]]), k * c.CONTROL_PERIOD_NS)


def desired_payload(ref) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The desired-trajectory stream's point: rods then posture, for the positions, velocities,
    accelerations and (jerk) effort fields (contract.DESIRED_NAMES); ``ref`` a
    rps3.trajectory.JointReference."""
    return (np.concatenate([ref.position, ref.posture]),
            np.concatenate([ref.velocity, ref.posture_dot]),
            np.concatenate([ref.acceleration, ref.posture_ddot]),
            np.concatenate([ref.jerk, ref.source.posture_dddot[ref.index]]))


def named_state(names) -> JointState:
    msg = JointState()
    msg.name = list(names)
    return msg


def fill_joint_states(msg: JointState, stamp_ns: int, rods) -> JointState:
    set_stamp(msg.header, stamp_ns)
    msg.position = doubles(rods)
    return msg


def fill_pressures(msg: JointState, stamp_ns: int, p_a, p_b, p_s: float) -> JointState:
    set_stamp(msg.header, stamp_ns)
    msg.effort = doubles(pressure_payload(p_a, p_b, p_s))
    return msg


def fill_valve_voltages(msg: JointState, stamp_ns: int, u, epoch: int | None = None, key=None) -> JointState:
    """``epoch``: the controller's initialisation epoch, carried in header.frame_id with the
    command's seal when a ``key`` (rps3.authentication.CommandKey) is given (contract)."""
    set_stamp(msg.header, stamp_ns)
    if epoch is not None:
        seal = None if key is None else key.seal_command(stamp_ns, epoch, u)
        msg.header.frame_id = c.epoch_frame_id(epoch, seal)
    msg.effort = doubles(u)
    return msg


def fill_estimates(msg: JointState, stamp_ns: int, theta, theta_b, load=None) -> JointState:
    set_stamp(msg.header, stamp_ns)
    msg.position = doubles(estimate_payload(theta, theta_b, load))
    return msg


def fill_vector(msg: JointState, stamp_ns: int, values) -> JointState:
    set_stamp(msg.header, stamp_ns)
    msg.position = doubles(values)
    return msg


def desired_message() -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = list(c.DESIRED_NAMES)
    msg.points = [JointTrajectoryPoint()]
    return msg


def fill_desired(msg: JointTrajectory, stamp_ns: int, k: int, ref) -> JointTrajectory:
    set_stamp(msg.header, stamp_ns)
    p = msg.points[0]
    p.positions, p.velocities, p.accelerations, p.effort = (doubles(v) for v in desired_payload(ref))
    sec, nsec = divmod(k * c.CONTROL_PERIOD_NS, 1_000_000_000)
    p.time_from_start = Duration(sec=sec, nanosec=nsec)
    return msg


def state_encoder(names) -> cdr.JointStateEncoder:
    return cdr.JointStateEncoder(names)


def encode_joint_states(encoder: cdr.JointStateEncoder, stamp_ns: int, rods) -> bytes:
    return encoder.encode(stamp_ns, position=rods)


def encode_pressures(encoder: cdr.JointStateEncoder, stamp_ns: int, p_a, p_b, p_s: float) -> bytes:
    return encoder.encode(stamp_ns, effort=pressure_payload(p_a, p_b, p_s))


def encode_valve_voltages(encoder: cdr.JointStateEncoder, stamp_ns: int, u, epoch: int, key=None) -> bytes:
    """valve_voltages(k), sealed with ``key`` (rps3.authentication.CommandKey) when one is given."""
    seal = None if key is None else key.seal_command(stamp_ns, epoch, u)
    return encoder.encode(stamp_ns, effort=u, frame_id=c.epoch_frame_id(epoch, seal))


def encode_estimates(encoder: cdr.JointStateEncoder, stamp_ns: int, theta, theta_b,
                     load=None) -> bytes:
    return encoder.encode(stamp_ns, position=estimate_payload(theta, theta_b, load))


def encode_vector(encoder: cdr.JointStateEncoder, stamp_ns: int, values) -> bytes:
    return encoder.encode(stamp_ns, position=values)


def desired_encoder() -> cdr.JointTrajectoryEncoder:
    return cdr.JointTrajectoryEncoder(c.DESIRED_NAMES)


def encode_desired(encoder: cdr.JointTrajectoryEncoder, stamp_ns: int, k: int, ref) -> bytes:
    return encoder.encode(stamp_ns, *desired_payload(ref), k * c.CONTROL_PERIOD_NS)


