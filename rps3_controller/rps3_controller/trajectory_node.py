"""Trajectory node: desired(k) (rods and posture with three derivatives) for the episode.

Publishes desired(0) when an episode starts and desired(k+1) as soon as it sees measurement(k)
on joint_states, so it is never on the lockstep loop's critical path.
"""
from __future__ import annotations

import sys

from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from rps3_msgs_py import contract as c
from rps3_msgs_py import convert, ros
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
        self.subscription(c.EPISODE, String, self.on_episode)
        self.subscription(c.JOINT_STATES, JointState, self.on_rods)

    def on_episode(self, msg: String) -> None:
        episode = c.Episode.from_json(msg.data)
        if self.episode is not None and episode.index <= self.episode.index:
            return
        self.trajectory = trajectory_of(episode, self.scenario, self.settings)
        self.episode = episode
        self.next_k = 0
        self.publish_up_to(0)

    def on_rods(self, msg: JointState) -> None:
        if self.episode is None:
            return
        k = self.episode.index_of(convert.stamp_ns(msg))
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
