"""Recorder node: every topic of the contract into a rosbag2 MCAP bag directory (rps3.bag).

Reads raw (CDR bytes, no deserialisation on the 1 kHz path), in batches every ``take_period``
(rps3_graph.node.GraphNode.batch_subscription: one wake-up per batch, not per message) from
reader histories deeper than the graph's own, writes each message with its receive time, embeds the run's
configuration (the latched ``run_config``) in metadata.yaml's custom_data, and closes the bag
(index, summary, metadata.yaml) when the node stops (SIGINT/SIGTERM or the end of the run). Asked
to stop, it first drains what is still queued for it (:meth:`RecorderNode.ready_to_stop`).

Issue 5, recording that survives: the bag directory is checked (writable, ``min_free_mb`` free)
before anything is recorded, and the chunk in progress is written out every ``flush_period``
seconds (steady clock) whatever its size, so a SIGKILLed recorder loses at most about that much;
``rps3 faults repair`` (rps3.bag_repair.repair_bag) rebuilds the index and metadata.yaml.

A recorder restarted after it died (the launcher's ``restart``, or a supervisor's) is started with
the same ``bag_path``, which its predecessor already holds. It neither refuses (that would stop
the recording for good) nor writes into the dead writer's files (they are the evidence the repair
works from): it records into the next segment beside it, ``<bag>.1``, then ``<bag>.2``...
(rps3.bag.next_segment), logs which, and marks it in custom_data (``rps3_segment``: its index and
the first segment's path). The run configuration and the segment mark are written into the MCAP
file as soon as they are known (not only at close), so a repaired bag still has them. Each segment is a bag of its own with the run configuration (latched,
so the restarted recorder receives it again); ``rps3 faults repair <bag>`` repairs every segment
whose writer died, rps3.bag.read_recording reads them in order as one recording. The launcher
refuses a bag path that already exists when a run starts, so only a restart continues a recording.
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

from rps3_msgs_py import contract as c
from .run import RunOptions
from rps3_msgs_py import cdr, ros
from rps3_graph.node import GraphNode, describe, steady_clock
from .process import run_node


MIN_FREE_MB = 50.0          # a 60 s run of one platform records ~20 MB
DRAIN_IDLE = 0.3            # s without a 1 kHz stream message: the backlog is written, it may stop
DRAIN_LIMIT = 3.0           # s: at most this long after a stop request (the launcher's SIGINT grace is 5 s)


def message_class(type_name: str):
    package, _, name = type_name.partition("/msg/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class RecorderNode(GraphNode):
    def __init__(self):
        super().__init__(c.RECORDER_NODE.node_name)
        self.declare_parameter("bag_path", "", describe(
            "bag directory to create (taken: a restart, recorded into the next segment <bag>.<n>)"))
        self.declare_parameter("chunk_size", 1 << 20, describe(
            "MCAP chunk size in bytes (a killed writer loses at most one chunk)", 4096, 1 << 26, integer=True))
        self.declare_parameter("min_free_mb", MIN_FREE_MB, describe(
            "free space the bag's disk must have at start (MB)", 0.0, 1e6))
        self.declare_parameter("flush_period", 0.5, describe(
            "seconds (steady clock) between forced chunk flushes: what a SIGKILL may lose", 0.05, 10.0))
        path = self.get_parameter("bag_path").value
        if not path:
            raise ValueError("parameter bag_path: required (the bag directory to create)")
        from rps3.bag import next_segment
        from rps3.bag_repair import check_writable
        first = Path(path)
        target, segment = next_segment(first)
        check_writable(target, int(self.get_parameter("min_free_mb").value * 1e6))
        self.writer = BagWriter(target, chunk_size=self.get_parameter("chunk_size").value)
        if segment:
            self.writer.custom_data["rps3_segment"] = {"index": segment, "first": str(first)}
            self.writer.record_custom_data()
            self.get_logger().warning(f"bag {first} exists (a recorder before this one died?): "
                                      f"recording into segment {segment}, {target}")
        self.flushes = 0
        self.flush_timer = self.create_timer(self.get_parameter("flush_period").value, self.flush,
                                             clock=steady_clock())
        self.final_stamp = None
        self.last_write = time.monotonic()
        self.stop_seen = None           # when a stop was first asked (rps3_graph.process.StopRequest)
        self.rods_topic = self.resolve_topic_name(c.JOINT_STATES.name)
        self.declare_parameter("take_period", 0.01, describe(
            "seconds (steady clock) between two takes of what every reader holds: one wake-up per "
            "take instead of one per message; its reader histories hold 2 s (real time) or 10 s "
            "(lockstep) of each stream", 0.001, 0.5))
        self.readers = []
        for topic in c.TOPICS:
            spec = c.qos_for(topic, self.clock_mode, recorder=False)
            reader = self.batch_subscription(topic, message_class(topic.type),
                                             ros.topic_qos(topic, self.clock_mode, recorder=True))
            self.writer.add_topic(reader.topic_name, topic.type,
                                  [qos_profile_dict(spec.reliability, spec.durability, spec.depth)])
            self.readers.append((topic, reader))
        self.take_timer = self.create_timer(self.get_parameter("take_period").value, self.take,
                                            clock=steady_clock())
        self.get_logger().info(f"recording {len(c.TOPICS)} topics to {target}")

    def take(self) -> None:
        """Write what every reader holds, each message with the middleware's receive time."""
        writer = self.writer
        for topic, reader in self.readers:
            batch = reader.take()
            if not batch:
                continue
            for raw, received_ns in batch:
                writer.write(reader.topic_name, received_ns, raw)
            if topic.kind == "stream":
                self.last_write = time.monotonic()
            if topic is c.RUN_CONFIG:
                for raw, _ in batch:           # every one recorded; only a valid one configures
                    try:
                        self.run_configuration(raw)
                    except (ValueError, TypeError, KeyError, AttributeError) as exc:
                        self.rejected += 1
                        self.log_throttled("warning", f"run_config refused: {type(exc).__name__}: {exc}")
            elif topic is c.VALVE_VOLTAGES and self.final_stamp is not None:
                if any(cdr.stamp_ns(raw) == self.final_stamp for raw, _ in batch):
                    print(c.Status.RECORDED, flush=True)      # the launcher waits for this line

    def run_configuration(self, raw: bytes) -> None:
        """The latched run_config: into the bag's custom_data now (a SIGKILL must not lose it)."""
        config = json.loads(deserialize_message(raw, String).data)
        if not (isinstance(config, dict) and isinstance(config.get("options"), dict)
                and isinstance(config.get("episodes"), list) and config["episodes"]):
            raise ValueError("expected a JSON object with options (an object) and episodes (a non-empty list)")
        RunOptions.from_parameters(config["options"])
        episodes = [c.Episode.from_json(json.dumps(e)) for e in config["episodes"]]
        if config == self.writer.custom_data.get("rps3_run"):
            return                             # a resend of the one in force
        self.writer.custom_data["rps3_run"] = config
        self.writer.record_custom_data()
        self.get_logger().info("run configuration received (in the bag's custom_data)")
        self.final_stamp = episodes[-1].end_ns

    def ready_to_stop(self) -> bool:
        """Asked to stop, the recorder first writes what is still queued for it: it stops once the
        plant's writers are gone (they wait for every reader's acknowledgement before they go:
        rps3_graph.process._close) and no 1 kHz stream message has come for DRAIN_IDLE s since
        (/diagnostics at about 1 Hz per node would never fall idle), or DRAIN_LIMIT s after the
        request whatever comes (a plant that goes on, or was killed)."""
        now = time.monotonic()
        if self.stop_seen is None:
            self.stop_seen = now
        if now - self.stop_seen >= DRAIN_LIMIT:
            return True
        return now - self.last_write >= DRAIN_IDLE and self.count_publishers(self.rods_topic) == 0

    def flush(self) -> None:
        """Write the chunk in progress to disk (BagWriter has no flush of its own: its MCAP writer's)."""
        self.writer._writer.flush()
        self.flushes += 1

    def diagnostic_values(self) -> dict:
        return {"messages": sum(self.writer.counts.values()), "flushes": self.flushes,
                "flush_period": f"{self.flush_timer.timer_period_ns * 1e-9:.2f} s"}

    def close(self) -> None:
        path = self.writer.close()
        counts = self.writer.counts
        print(f"recorder: {sum(counts.values())} messages in {path}", file=sys.stderr, flush=True)


def main(args=None) -> int:
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
