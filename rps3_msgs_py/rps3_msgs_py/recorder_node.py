"""Recorder node: every topic of the contract into a rosbag2 MCAP bag directory (rps3.bag).

Subscribes raw (CDR bytes, no deserialisation on the 1 kHz path) with a deeper reader queue
than the graph's own subscriptions, writes each message with its receive time, embeds the run's
configuration (the latched ``run_config``) in metadata.yaml's custom_data, and closes the bag
(index, summary, metadata.yaml) when the node stops (SIGINT/SIGTERM or the end of the run).
"""
from __future__ import annotations

import importlib
import json
import sys
import time
from pathlib import Path

from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from rps3.bag import BagWriter, qos_profile_dict

from . import contract as c
from . import cdr, ros


def message_class(type_name: str):
    package, _, name = type_name.partition("/msg/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class RecorderNode(ros.GraphNode):
    def __init__(self):
        super().__init__(c.RECORDER_NODE.node_name)
        self.declare_parameter("bag_path", "", ros.describe("bag directory to create (must not exist)"))
        self.declare_parameter("chunk_size", 1 << 20, ros.describe(
            "MCAP chunk size in bytes (a killed writer loses at most one chunk)", 4096, 1 << 26, integer=True))
        path = self.get_parameter("bag_path").value
        if not path:
            raise ValueError("parameter bag_path: required (the bag directory to create)")
        self.writer = BagWriter(Path(path), chunk_size=self.get_parameter("chunk_size").value)
        self.final_stamp = None
        for topic in c.TOPICS:
            spec = c.qos_for(topic, self.clock_mode, recorder=False)
            wanted = ros.topic_qos(topic, self.clock_mode, recorder=True)
            sub = self.create_subscription(message_class(topic.type), topic.name,
                                           self._callback(topic), wanted, raw=True)
            self.writer.add_topic(self.resolve_topic_name(topic.name), topic.type,
                                  [qos_profile_dict(spec.reliability, spec.durability, spec.depth)])
            if topic is c.RUN_CONFIG:
                self.run_config_topic = sub.topic_name
        self.get_logger().info(f"recording {len(c.TOPICS)} topics to {path}")

    def _callback(self, topic: c.Topic):
        name = self.resolve_topic_name(topic.name)
        writer = self.writer

        def record(raw: bytes) -> None:
            writer.write(name, time.time_ns(), raw)
            if topic is c.RUN_CONFIG:
                config = json.loads(deserialize_message(raw, String).data)
                writer.custom_data["rps3_run"] = config
                self.final_stamp = c.Episode(**{**config["episodes"][-1], "initial_posture": ()}).end_ns
            elif topic is c.VALVE_VOLTAGES and self.final_stamp is not None:
                if cdr.stamp_ns(raw) == self.final_stamp:
                    print("RECORDED", flush=True)      # the launcher waits for this line
        return record

    def close(self) -> None:
        path = self.writer.close()
        counts = self.writer.counts
        print(f"recorder: {sum(counts.values())} messages in {path}", file=sys.stderr, flush=True)


def main(args=None) -> int:
    return ros.run(RecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
