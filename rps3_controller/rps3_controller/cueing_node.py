"""Cueing node (issue 16): the controllers' reference from a vehicle's motion, in the trajectory
node's place (same node name, same ``desired`` stream, same pacing).

Identification episodes get the scenario's excitation, as the trajectory node gives it; tracking
episodes get the motion cueing of parameter ``source``:

* a telemetry file (a ``.csv``, or a bag directory holding sensor_msgs/Imu), cued once per episode
  (rps3.cueing_input.CueingPlan: the same causal chain the live path runs); lockstep or real time;
* ``udp:PORT`` / ``udp:HOST:PORT``, real time only (rps3.cueing_input.LiveCueing): the packets
  waiting are taken and the cueing steps once per sample: measurement(k) publishes
  desired(k + LIVE_LEAD).

Lockstep publishes a window of ``lead`` samples ahead and tops it up on episode_status, as the
trajectory node does. All the maths is in rps3.cueing / rps3.cueing_input; this node moves messages.

/diagnostics (WARN with "N messages refused" once telemetry was refused): episode and samples
published; the input guard's counters (``input.*``: accepted,
refused by reason, lost, superseded, losses, restarts); the UDP receiver's (``udp.*``: received,
and malformed by reason); the reader's malformed rows; the soft box's workspace check
(``workspace.*``) and, for a file, the plan's stroke clearance, Jacobian condition and largest
tilt rate (``plan.*``); live, the latency from each packet's arrival to its reference and to the
valve command that carried it (``latency.*``, rps3.cueing_input.LiveCueing).
"""
from __future__ import annotations

import json
import sys
import time

from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from rps3.cueing_input import euler_to_quaternion
from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import ros
from rps3_graph.node import GraphNode, describe
from rps3_graph.process import run_node
from rps3_graph.run import scenario_of, settings_of, trajectory_of


# Live: measurement(k) makes desired(k + LIVE_LEAD). This node's wake-ups on a busy 2-core host
# come more than a period late about half the time: one sample ahead, 53 % of the commands ran on
# an older reference than their own; three ahead, 34-52 % (rps3 bench cueing, docs/benchmarks.md),
# and a packet reaches the valves no later.
LIVE_LEAD = 3
# live: SCHED_FIFO priorities, below the controller's callbacks (40) and beside every receive thread
# of the 1 kHz path (45); about 40 us of work per sample (rps3.cueing_input.LiveCueing.step)
LIVE_CALLBACK_PRIORITY = 35
LIVE_RECEIVE_PRIORITY = 45


class CueingNode(GraphNode):
    def __init__(self):
        super().__init__(c.TRAJECTORY_NODE.node_name)
        from rps3.config.cueing import check_against_platform, load_cueing_config
        from rps3.cueing_input import LiveCueing, load_telemetry, parse_source
        from rps3.kinematics import PlatformGeometry
        self.settings = settings_of(self.options)
        self.scenario = scenario_of(self.options)
        self.declare_parameter("source", "", describe(
            "telemetry: a .csv file, a bag directory with sensor_msgs/Imu, or udp:PORT (real time); "
            "'' = the run's cueing parameter"))
        self.declare_parameter("cueing_config", "", describe("cueing.yaml ('' = the packaged one)"))
        self.declare_parameter("lead", 1000, describe(
            "lockstep: samples published ahead of the loop (< the stream's QoS depth)", 1,
            c.LOCKSTEP.depth // 2, integer=True))
        self.lead = self.get_parameter("lead").value
        self.cfg = load_cueing_config(self.get_parameter("cueing_config").value or None)
        platform = self.settings.platform
        self.geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
        self.workspace = check_against_platform(self.cfg, self.geom)
        self.dt = platform.simulation.control_period
        source = self.get_parameter("source").value or self.options.cueing
        if not source:
            raise ValueError("parameter source: required (a .csv file, a bag directory or udp:PORT)")
        kind, where = parse_source(source)
        if kind == "udp" and self.clock_mode == "lockstep":
            raise ValueError(f"parameter source = {source!r}: live telemetry needs clock_mode real_time")
        self.live = LiveCueing(self.cfg, self.geom, self.dt, *where) if kind == "udp" else None
        # live, each sample's reference waits on this node's wake-up: it is on the 1 kHz path, as
        # the controller is (docs/real-time.md, "Priorities")
        self.declare_priorities(LIVE_CALLBACK_PRIORITY if self.live else 0,
                                LIVE_RECEIVE_PRIORITY if self.live else 0)
        self.telemetry = None if self.live else load_telemetry(source, self.cfg.gravity)
        self.get_logger().info(f"cueing from {source}" + ("" if self.live else
                                                          f": {len(self.telemetry[0])} samples"))
        self.episode: c.Episode | None = None
        self.plan = None                 # the episode's reference source (None: live)
        self.next_k = 0
        self.published = 0
        self.stepped_late = 0                # live: cueing steps caught up after a late wake-up
        self.last_status: dict | None = None
        self.pub = self.publisher(c.DESIRED, JointTrajectory)
        self.encoder = ros.desired_encoder()
        self.subscription(c.EPISODE, String, self.on_episode)
        if self.clock_mode == "lockstep":
            self.subscription(c.EPISODE_STATUS, String, self.on_status)
        else:
            self.subscription(c.JOINT_STATES, JointState, self.on_rods, raw=True)
        # live: the valve commands, taken once a sample, for the end-to-end latency (LiveCueing);
        # the telemetry taken, on vehicle_motion
        self.commands = self.batch_subscription(c.VALVE_VOLTAGES, JointState) if self.live else None
        self.pub_vehicle = self.publisher(c.VEHICLE_MOTION, Imu) if self.live else None
        self.vehicle_msg = Imu()
        self.vehicle_msg.header.frame_id = "vehicle"

    def on_episode(self, msg: String) -> None:
        from rps3.cueing_input import CueingPlan
        episode = c.Episode.from_json(msg.data)
        if self.episode is not None and episode.index <= self.episode.index:
            return
        if episode.phase == "identification":
            self.plan = trajectory_of(episode, self.scenario, self.settings)
        elif self.live is None:
            samples, counts = self.telemetry
            self.plan = CueingPlan(samples, self.cfg, self.geom, self.dt, episode.samples, counts)
            self.rejected = self.plan.refused        # /diagnostics: WARN, "N messages refused"
        else:
            self.plan = None
        self.episode = episode
        status = self.last_status
        start = (status["k"] if self.clock_mode == "lockstep" and status is not None
                 and status["episode"] == episode.index else 0)
        self.next_k = start
        self.get_logger().info(f"episode {episode.index}: {episode.phase} ({episode.samples} samples, "
                               f"{'scenario excitation' if episode.phase == 'identification' else 'cueing'})")
        self.took_episode(episode.index)
        if self.plan is not None:
            self.publish_up_to(start + self.lead if self.clock_mode == "lockstep" else 0)
        else:                                   # live: from rest, the first LIVE_LEAD at once
            start = episode.start_ns * 1e-9 + time.monotonic() - time.time()
            self.live.reset(start=start)
            for k in range(LIVE_LEAD):
                self.live_step(k)
            self.next_k = LIVE_LEAD

    def on_status(self, msg: String) -> None:
        status = json.loads(msg.data)
        self.last_status = status
        if self.episode is not None and status["episode"] == self.episode.index:
            self.publish_up_to(status["k"] + self.lead)

    def on_rods(self, raw: bytes) -> None:
        if self.episode is None:
            return
        try:
            k = self.episode.index_of(cdr.stamp_ns(raw))
        except (ValueError, cdr.CdrError):
            return
        if k is None:
            return
        if self.plan is not None:
            self.publish_up_to(k + 1)
        elif self.next_k <= k + LIVE_LEAD < self.episode.samples:     # live: a step per sample
            ahead = k + LIVE_LEAD
            # the filters advance one period per step: the samples this node woke too late for
            # are stepped now (published if still ahead of the plant), or the cued motion would
            # run slow whenever the host is busy
            for late in range(self.next_k, ahead):
                ref = self.live.step(poll=False)
                self.stepped_late += 1
                if late >= k:
                    self.publish(late, ref)
            self.live_step(ahead)
            self.next_k = ahead + 1
            self.rejected = self.live.refused
            self.commands_arrived()

    def live_step(self, k: int) -> None:
        """desired(k) from the packets waiting, and the sample it took on vehicle_motion."""
        stamp = self.episode.stamp_ns(k)
        self.publish(k, self.live.step(stamp_ns=stamp))
        sample = self.live.taken
        if sample is not None:
            msg = self.vehicle_msg
            ros.set_stamp(msg.header, stamp)
            a, w = msg.linear_acceleration, msg.angular_velocity
            a.x, a.y, a.z = (float(v) for v in sample.specific_force)
            w.x, w.y, w.z = (float(v) for v in sample.angular_rate)
            q = msg.orientation
            q.x, q.y, q.z, q.w = euler_to_quaternion(*sample.attitude)
            self.pub_vehicle.publish(msg)

    def commands_arrived(self) -> None:
        monotonic_minus_system = time.monotonic_ns() - time.time_ns()
        for raw, received_ns in self.commands.take():
            try:
                stamp = cdr.stamp_ns(raw)
            except cdr.CdrError:
                continue                       # the plant refuses and counts it; not a latency
            self.live.command_arrived(stamp, (stamp + monotonic_minus_system) * 1e-9,
                                      (received_ns + monotonic_minus_system) * 1e-9)

    def publish_up_to(self, k: int) -> None:
        k = min(k, self.episode.samples - 1)
        if self.clock_mode != "lockstep":
            self.next_k = max(self.next_k, k)      # real time: no backlog of stale samples
        while self.next_k <= k:
            self.publish(self.next_k, self.plan.reference(self.next_k))
            self.next_k += 1

    def publish(self, k: int, ref) -> None:
        self.pub.publish(ros.encode_desired(self.encoder, self.episode.stamp_ns(k), k, ref))
        self.published += 1

    def diagnostic_values(self) -> dict:
        episode = self.episode
        out = {"episode": -1 if episode is None else episode.index,
               "phase": "" if episode is None else episode.phase,
               "samples_published": self.next_k, "published_total": self.published,
               "source": self.get_parameter("source").value}
        out.update({f"workspace.{k}": (f"{v:.4g}" if isinstance(v, float) else v)
                    for k, v in self.workspace.items() if k != "region"})
        if self.live is not None:
            out["samples_stepped_late"] = self.stepped_late
            out.update(self.live.diagnostics())
        elif hasattr(self.plan, "counts"):
            out.update({f"input.{k}": v for k, v in sorted(self.plan.counts.items())})
            out.update({f"plan.{k}": v for k, v in self.plan.health().items()})
        return out

    def close(self) -> None:
        if self.live is not None:
            self.live.close()


def main(args=None) -> int:
    return run_node(CueingNode, args)


if __name__ == "__main__":
    sys.exit(main())
