"""Trajectory node: desired(k) (rods and posture with three derivatives) for the episode.

Lockstep: publishes a window of ``lead`` samples ahead of the loop when an episode starts and
tops it up whenever the plant's episode_status reports progress (every 100 samples), so desired(k)
is always there before measurement(k) and the node costs no 1 kHz subscription; ``lead`` stays
well below the stream's QoS depth, so no unread sample is ever overwritten. Real time: publishes
desired(k+1) as soon as it sees measurement(k) (a sample computed far ahead would be stale).
"""
from __future__ import annotations

import json
import sys

from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import ros
from rps3_msgs_py.run import scenario_of, settings_of, trajectory_of


class TrajectoryNode(ros.GraphNode):
    def __init__(self):
        super().__init__(c.TRAJECTORY_NODE.node_name)
        self.settings = settings_of(self.options)
        self.scenario = scenario_of(self.options)
        self.episode: c.Episode | None = None
        self.next_k = 0
        self.pub = self.publisher(c.DESIRED, JointTrajectory)
        self.msg = ros.desired_message()
        self.declare_parameter("lead", 1000, ros.describe(
            "lockstep: samples published ahead of the loop (< the stream's QoS depth)", 1,
            c.LOCKSTEP.depth // 2, integer=True))
        self.lead = self.get_parameter("lead").value
        self.subscription(c.EPISODE, String, self.on_episode)
        if self.clock_mode == "lockstep":
            self.subscription(c.EPISODE_STATUS, String, self.on_status)
        else:
            self.subscription(c.JOINT_STATES, JointState, self.on_rods, raw=True)

    def on_episode(self, msg: String) -> None:
        episode = c.Episode.from_json(msg.data)
        if self.episode is not None and episode.index <= self.episode.index:
            return
        self.trajectory = trajectory_of(episode, self.scenario, self.settings)
        self.episode = episode
        self.next_k = 0
        self.publish_up_to(self.lead if self.clock_mode == "lockstep" else 0)

    def on_status(self, msg: String) -> None:
        status = json.loads(msg.data)
        if self.episode is not None and status["episode"] == self.episode.index:
            self.publish_up_to(status["k"] + self.lead)

    def on_rods(self, raw: bytes) -> None:
        if self.episode is None:
            return
        try:
            k = self.episode.index_of(cdr.stamp_ns(raw))
        except (ValueError, cdr.CdrError):
            return
        if k is not None:
            self.publish_up_to(k + 1)

    def publish_up_to(self, k: int) -> None:
        episode = self.episode
        k = min(k, episode.samples - 1)
        if self.clock_mode != "lockstep":
            self.next_k = max(self.next_k, k)      # real time: no backlog of stale samples
        while self.next_k <= k:
            j = self.next_k
            self.pub.publish(ros.fill_desired(self.msg, episode.stamp_ns(j), j,
                                              self.trajectory.reference(j)))
            self.next_k += 1


def main(args=None) -> int:
    return ros.run(TrajectoryNode, args)


if __name__ == "__main__":
    sys.exit(main())
