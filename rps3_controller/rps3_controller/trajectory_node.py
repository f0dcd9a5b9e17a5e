"""Trajectory node: desired(k) (rods and posture with three derivatives) for the episode.

Publishes a window of ``lead`` samples ahead of the loop when an episode starts and
tops it up whenever the plant's episode_status reports progress (every 100 samples), so desired(k)
is always there before measurement(k) and the node costs no 1 kHz subscription; ``lead`` stays
well below the stream's QoS depth, so no unread sample is ever overwritten. Real time: publishes
the same, ``real_time_lead`` samples ahead (the plan is fixed, so a sample sent early is not
stale; the controller takes them when it acts): no 1 kHz subscription, no wake-up per sample.

/diagnostics (beside the base report): the episode, samples published, the plan's workspace check
(``plan.*``: stroke clearance and Jacobian condition of the checked trajectory, ERROR with the
refusal when it leaves the workspace) and the loop timing (``loop.*``, rps3.supervisor.LoopTiming):
per top-up, real time on the wall clock, lockstep in sample time, with the
lead as budget (an overrun is a top-up that came later than the samples published ahead, i.e. the
controller could have waited for desired(k)).
"""
from __future__ import annotations

import json
import sys
import time

from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from rps3_msgs_py import contract as c
from rps3_msgs_py import ros
from rps3_graph.node import GraphNode, describe
from rps3_graph.process import run_node
from rps3_graph.run import scenario_of, settings_of, trajectory_of


PLAN_BLOCK = 2000      # desired samples encoded at once (about 0.7 MB; an episode's whole plan
#                        could be hours of samples)


class TrajectoryNode(GraphNode):
    def __init__(self):
        super().__init__(c.TRAJECTORY_NODE.node_name)
        self.settings = settings_of(self.options, self.configuration)
        self.scenario = scenario_of(self.options)
        self.episode: c.Episode | None = None
        self.next_k = 0
        self.last_status: dict | None = None      # the plant's newest episode_status
        self.pub = self.publisher(c.DESIRED, JointTrajectory)
        self.encoder = ros.desired_encoder()
        self.declare_parameter("lead", 1000, describe(
            "lockstep: samples published ahead of the loop (< the stream's QoS depth)", 1,
            c.LOCKSTEP.depth // 2, integer=True))
        self.lead = self.get_parameter("lead").value
        from rps3.supervisor import LoopTiming
        dt = self.settings.platform.simulation.control_period
        self.dt = dt
        self.loop_timing = (LoopTiming(dt, budget=self.lead * dt) if self.clock_mode == "lockstep"
                            else LoopTiming(dt))
        self.published = 0               # samples published over the run
        self.plan_health = {"level": "OK", "message": "no episode yet"}
        self.min_lead: int | None = None     # lockstep: fewest samples published ahead at a top-up
        self.subscription(c.EPISODE, String, self.on_episode)
        if self.clock_mode != "lockstep":
            self.declare_parameter("real_time_lead", 300, describe(
                "real time: samples published ahead of the plant's progress (episode_status, every "
                "100 samples); below the controller's desired reader history (2000)", 150, 1500,
                integer=True))
            self.lead = self.get_parameter("real_time_lead").value
            self.loop_timing = LoopTiming(dt, budget=self.lead * dt)
        self.subscription(c.EPISODE_STATUS, String, self.on_status)

    def on_episode(self, msg: String) -> None:
        episode = c.Episode.from_json(msg.data)
        if self.episode is not None and episode.index <= self.episode.index:
            return
        try:
            self.trajectory = trajectory_of(episode, self.scenario, self.settings)
        except ValueError as exc:       # TrajectoryError: the plan leaves the workspace
            self.plan_health = {"level": "ERROR", "message": f"episode {episode.index}: {exc}"}
            self.publish_diagnostics()   # the refusal goes out before the node stops
            raise
        self.plan_health = plan_health(self.trajectory, self.settings)
        self.episode = episode
        self.block = (0, ())             # (first sample, its encoded rows): none yet
        # (Re)started mid-episode in lockstep: the plant's latched status may have come before the
        # episode (and, with the loop stalled for want of desired samples, no other will follow),
        # so the window starts where the plant stands, not at sample 0.
        status = self.last_status
        start = (status["k"] if status is not None and status["episode"] == episode.index else 0)
        self.next_k = start
        self.loop_timing.reset()
        self.min_lead = None
        self.get_logger().info(f"episode {episode.index}: {episode.phase} ({episode.samples} samples)"
                               + (f", from sample {start}" if start else ""))
        self.took_episode(episode.index)
        self.publish_up_to(start + self.lead)

    def on_status(self, msg: String) -> None:
        status = json.loads(msg.data)
        self.last_status = status
        if self.episode is not None and status["episode"] == self.episode.index:
            if self.next_k < self.episode.samples:     # (at the episode's end nothing is left to lead)
                ahead = self.next_k - 1 - status["k"]
                self.min_lead = ahead if self.min_lead is None else min(self.min_lead, ahead)
            self.loop_timing.tick(status["k"] * self.dt if self.clock_mode == "lockstep"
                                  else time.monotonic())
            self.publish_up_to(status["k"] + self.lead)

    def publish_up_to(self, k: int) -> None:
        episode = self.episode
        k = min(k, episode.samples - 1)
        while self.next_k <= k:
            first, rows = self.block
            if not first <= self.next_k < first + len(rows):     # the plan encoded a block at a time
                self.block = first, rows = self.next_k, ros.encode_plan(self.encoder, episode, self.trajectory,
                                                                        self.next_k, PLAN_BLOCK)
            self.pub.publish(rows[self.next_k - first].tobytes())
            self.next_k += 1
            self.published += 1

    def diagnostic_values(self) -> dict:
        episode = self.episode
        out = {"episode": -1 if episode is None else episode.index,
               "phase": "" if episode is None else episode.phase,
               "samples": 0 if episode is None else episode.samples,
               "samples_published": self.next_k, "published_total": self.published,
               "loop.clock": "sample time" if self.clock_mode == "lockstep" else "wall"}
        if self.clock_mode == "lockstep":
            out["lead"] = self.lead
            out["lead_min"] = "-" if self.min_lead is None else self.min_lead
        out.update({f"loop.{k}": v for k, v in self.loop_timing.health().items()})
        out.update({f"plan.{k}": v for k, v in self.plan_health.items()})
        return out


def plan_health(trajectory, settings) -> dict:
    """The workspace check of a plan that passed it (build_joint_trajectory refuses the others):
    how close it comes to the strokes and to a singular pose, against the configured limits."""
    check = settings.control.trajectory
    clearance = trajectory.min_stroke_clearance
    return {"level": "OK", "message": "inside the workspace",
            "min_stroke_clearance": f"{clearance * 1e3:.2f} mm",
            "stroke_margin": f"{check.stroke_margin * 1e3:.1f} mm",
            "max_condition": f"{trajectory.max_condition:.2f}",
            "condition_limit": f"{check.max_condition:g}"}


def main(args=None) -> int:
    return run_node(TrajectoryNode, args)


if __name__ == "__main__":
    sys.exit(main())
