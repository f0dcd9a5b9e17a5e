"""Sequencer node: runs the paper's protocol on the graph, episode by episode.

0. waits until every node of its platform says on ``node_status`` that it is connected (each of
   its inputs has a publisher), and is connected itself: a node that did not discover the others
   must not miss the start of the run (the launcher restarts a node not connected in time);
1. announces the identification episode (PID on the excitation, carrying the told load);
2. when the command for its last sample has been sent, calls the ``identify`` service (which
   answers at once and solves in a worker thread) and waits for the latched ``initial_parameters``
   (a refused request, or a failed solve in ``identification_report``, ends the run: exit code 3);
3. announces one tracking episode per controller (ARCPI starts from the identified model);
4. finishes (exit code 0) after the last command of the last episode.

Each follower of episodes (contract.EPISODE_FOLLOWERS) says on node_status which episode it has
taken up; one still behind the current episode ``takeup_timeout`` s after the announcement (or
after a restarted one first spoke) is named once on stdout (``LAGGING <node> <index>``: the
launcher restarts its process), in the log and in the diagnostics (``not_taken_up_by``).
In lockstep, a running episode whose sample has not moved for ``stall_timeout`` s (the plant's
``episode_status``) is named once: ``STALLED <index> <k> <s>`` on stdout (the launcher ends the run
with every node's last words rather than wait for its timeout), an error in the log and
``protocol.level`` ERROR on /diagnostics. Before that, once it has stood for ``deaf_timeout`` s, the
nodes' /diagnostics (contract.NEWEST_IN / NEWEST_OUT: the newest stamp of each 1 kHz stream each
node received and sent) show a data path lost after the start: a reader that, in a report taken
after the loop stopped, still lacks what its writer's report, taken then too, says it sent, and
has received nothing new over DEAF_CONFIRM s of its reports. It is named
once per sample (``DEAF <restart> <reader> <topic>``, ``deaf`` on /diagnostics) and the launcher
restarts ``<restart>``: the reader, or the writer when the reader is the plant (a new writer is a
new path, and the plant keeps the platform's state).

Progress goes to stdout as ``PROGRESS <episode> <k> <samples>`` lines (the launcher shows them).
The schedule itself (:func:`rps3_graph.run.episodes`) is the same one the in-process runner follows.
/diagnostics (beside the base report): the current episode (index, phase, controller), its progress
and what the sequencer waits for (``waiting_for``: graph, start, episode_status, identify_service,
initial_parameters, nothing once done); ``protocol.level`` WARN while the identify service is not
there, ERROR when the identification was refused.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace

from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from rps3_msgs_py import contract as c
from rps3_msgs_py import ros
from rps3_graph.node import GraphNode, describe, steady_clock
from rps3_graph.process import run_node
from rps3_graph.run import episodes, scenario_of, settings_of

# Real time: an episode starts this long after its announcement (system clock), time for every
# node to configure itself from it (the controller's reference model, warm kernels: ~0.5 s here).
REAL_TIME_LEAD_NS = 1_500_000_000

CONTROLLERS = ("PID", "SMC", "ARC", "ARCPI")
# s between the first and the last of the reports that show a reader's gap unchanged before it is
# named deaf: two reports at the nodes' default diagnostics_period (1 s); a node restarted a
# moment ago is still taking in its replay (seen: named for streams it had half received)
DEAF_CONFIRM = 2.0


class SequencerNode(GraphNode):
    def __init__(self):
        super().__init__(c.SEQUENCER_NODE.node_name)
        self.declare_parameter("controllers", ["ARCPI"], describe(
            "tracking episodes, in order (PID SMC ARC ARCPI); ARCPI adds the identification first"))
        self.declare_parameter("progress_every", 0.05, describe(
            "progress line every this fraction of an episode", 0.001, 1.0))
        controllers = list(self.get_parameter("controllers").value)
        for name in controllers:
            if name not in CONTROLLERS:
                raise ValueError(f"parameter controllers: {name!r} unknown (known: {', '.join(CONTROLLERS)})")
        self.progress_every = self.get_parameter("progress_every").value
        self.declare_parameter("expected_nodes", [s.node_name for s in c.GRAPH_NODES if s is not c.SEQUENCER_NODE],
                               describe("nodes of this platform that must say they are connected "
                                            "(node_status) before the first episode ([] = none)"))
        self.expected_nodes = [str(n) for n in self.get_parameter("expected_nodes").value if str(n)]
        self.declare_parameter("takeup_timeout", 30.0, describe(
            "s (steady clock) after an episode's announcement by which each follower must have taken "
            "it up (else: LAGGING on stdout)", 1.0, 3600.0))
        self.takeup_timeout = self.get_parameter("takeup_timeout").value
        self.declare_parameter("stall_timeout", 120.0, describe(
            "lockstep: s (steady clock) a running episode may stand at one sample before the "
            "sequencer names the stall (STALLED on stdout)", 1.0, 3600.0))
        self.stall_timeout = self.get_parameter("stall_timeout").value
        self.declare_parameter("deaf_timeout", 10.0, describe(
            "lockstep: s (steady clock) a running episode may stand at one sample before the "
            "sequencer looks for a node that stopped receiving (DEAF on stdout)", 1.0, 3600.0))
        self.deaf_timeout = self.get_parameter("deaf_timeout").value
        # node -> (steady time of its newest /diagnostics report, {topic: newest stamp received},
        # {topic: newest stamp sent}), for the nodes of this platform
        self.stream_reports: dict[str, tuple[float, dict[str, int], dict[str, int]]] = {}
        self.deaf_named: set[tuple[str, int, int]] = set()       # (reader, episode, sample)
        self.deaf_since: dict[tuple[str, str], tuple[int, float]] = {}  # first report of a gap
        self.deaf: list[str] = []
        from diagnostic_msgs.msg import DiagnosticArray
        self.create_subscription(DiagnosticArray, c.DIAGNOSTICS_TOPIC.name, self.on_diagnostics,
                                 ros.qos_profile(c.DIAGNOSTICS))
        self.moved_at = time.monotonic()          # when the current episode's sample last moved
        self.stall_named: tuple[int, int] | None = None
        self.node_connected: dict[str, bool] = {}
        self.node_episode: dict[str, int] = {}
        self.followers = [s.node_name for s in c.EPISODE_FOLLOWERS if s.node_name in self.expected_nodes]
        # steady time since which each follower has been behind the current episode: since the
        # announcement, or since a restarted one first spoke (it gets takeup_timeout from then)
        self.behind_since: dict[str, float] = {}
        self.lagging_named: set[tuple[str, int]] = set()
        settings, scenario = settings_of(self.options), scenario_of(self.options)
        self.schedule = episodes(scenario, settings, controllers)
        self.current = -1
        self.waiting_identification = False
        self.identified_seen = False
        self.last_progress = -1
        self.pub_episode = self.publisher(c.EPISODE, String)
        self.pub_config = self.publisher(c.RUN_CONFIG, String)
        self.subscription(c.EPISODE_STATUS, String, self.on_status)
        self.subscription(c.INITIAL_PARAMETERS, JointState, self.on_initial_parameters)
        self.subscription(c.IDENTIFICATION_REPORT, String, self.on_identification_report)
        status = self.subscription(c.NODE_STATUS, String, self.on_node_status)
        self.expect_publishers(status.topic_name, len(self.expected_nodes) + 1, reader=status)   # + its own
        self.client = self.create_client(Trigger, c.IDENTIFY_SERVICE)
        self.identify_due = False
        self.progress = (0, 0)                # (k, samples) of the current episode, from the plant
        self.identified_at: int | None = None  # episode the identification result came after
        self.failure = ""
        self.finished = False
        # (on the steady clock: under lockstep, sim time stands still until the first episode runs)
        self.tick = self.create_timer(0.05, self.on_tick, clock=steady_clock())
        self.config = {"options": self.options.ros_parameters(), "controllers": controllers,
                       "episodes": [json.loads(e.to_json()) for e in self.schedule],
                       "namespace": self.get_namespace()}

    def on_tick(self) -> None:
        if self.done.done():
            return                  # finished: maybe destroyed already (rps3_graph.process.run_nodes)
        if self.current < 0:
            if not self.graph_connected():
                return
            self.pub_config.publish(String(data=json.dumps(self.config, sort_keys=True)))
            self.announce(0)
            return
        if self.identify_due:
            self.call_identify()
        if self.stalled_for() > self.stall_timeout and self.stall_named != (self.current, self.progress[0]):
            self.stall_named = (self.current, self.progress[0])
            self.get_logger().error(f"the lockstep loop has stood at sample {self.progress[0]} of episode "
                                    f"{self.current} for {self.stalled_for():.0f} s")
            print(f"{c.Status.STALLED} {self.current} {self.progress[0]} {self.stalled_for():.0f}", flush=True)
        if self.stalled_for() > self.deaf_timeout:
            self.name_deaf_readers()
        if not self.finished:
            for node in self.lagging(self.takeup_timeout):
                if (node, self.current) not in self.lagging_named:
                    self.lagging_named.add((node, self.current))
                    self.get_logger().warning(f"{node} has not taken up episode {self.current} "
                                              f"{self.takeup_timeout:g} s after it was announced")
                    print(f"{c.Status.LAGGING} {node} {self.current}", flush=True)

    def on_diagnostics(self, msg) -> None:
        if self.done.done():       # closing: its handle may be gone (seen: InvalidHandle in a container)
            return
        namespace = self.get_namespace().rstrip("/")
        for status in msg.status:
            where, _, node = status.name.rpartition("/")
            if where != namespace or node == self.get_name():
                continue
            ins, outs = {}, {}
            for kv in status.values:
                for prefix, into in ((c.NEWEST_IN, ins), (c.NEWEST_OUT, outs)):
                    if kv.key.startswith(prefix):
                        try:
                            into[kv.key[len(prefix):]] = int(kv.value)
                        except ValueError:
                            self.rejected += 1
                            self.log_throttled("warning", f"refused: /diagnostics {status.name} {kv.key} = "
                                                      f"{kv.value!r} is not a stamp in ns", 10.0)
            self.stream_reports[node] = (time.monotonic(), ins, outs)

    def deaf_readers(self) -> list[tuple[str, str, str, int, float]]:
        """(node to restart, reader, topic, stamp received, report time) for each reader that lacks
        what its writer had sent, both in reports taken after the loop stopped (and a margin for
        what was in flight then): a stopped loop sends nothing new, so no later sample can be on
        its way."""
        settled = self.moved_at + 1.0
        found = []
        for reader, (read_at, ins, _) in self.stream_reports.items():
            for topic, received in ins.items():
                for writer, (sent_at, _, outs) in self.stream_reports.items():
                    if (writer != reader and outs.get(topic, -1) > received
                            and read_at >= settled and sent_at >= settled):
                        restart = writer if reader == c.PLANT_NODE.node_name else reader
                        found.append((restart, reader, topic, received, read_at))
        return found

    def name_deaf_readers(self) -> None:
        """Name a deaf reader once per sample the loop stands at, when reports DEAF_CONFIRM s apart
        show it received nothing new: a node just (re)started is still taking its replay in."""
        self.deaf = []
        for restart, reader, topic, received, read_at in self.deaf_readers():
            self.deaf.append(f"{reader} on {topic}")
            first = self.deaf_since.get((reader, topic))
            if first is None or first[0] != received:
                self.deaf_since[(reader, topic)] = (received, read_at)
                continue
            key = (reader, self.current, self.progress[0])
            if read_at - first[1] < DEAF_CONFIRM or key in self.deaf_named:
                continue
            self.deaf_named.add(key)
            self.get_logger().error(f"{reader} has stopped receiving {topic} (the lockstep loop has stood "
                                    f"at sample {self.progress[0]} for {self.stalled_for():.0f} s): "
                                    f"restart {restart}")
            print(f"{c.Status.DEAF} {restart} {reader} {topic}", flush=True)

    def stalled_for(self) -> float:
        """Lockstep, an episode running (not the identification's solve, not the end): s since its
        sample last moved; 0 otherwise."""
        if self.clock_mode != "lockstep" or self.current < 0 or self.finished or self.failure \
                or self.waiting_identification or self.identify_due:
            return 0.0
        return time.monotonic() - self.moved_at

    def lagging(self, longer_than: float = 0.0) -> list[str]:
        """The followers that have not taken up the current episode, for longer than ``longer_than`` s."""
        now = time.monotonic()
        return [n for n in self.followers if n in self.behind_since and now - self.behind_since[n] >= longer_than]

    def on_node_status(self, msg: String) -> None:
        try:
            status = c.NodeStatus.from_json(msg.data)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"refused: {exc}")
            return
        node = status.node
        self.node_connected[node] = status.connected
        previous = self.node_episode.get(node)
        self.node_episode[node] = status.episode
        if node not in self.followers or self.current < 0:
            return
        if status.episode >= self.current:
            self.behind_since.pop(node, None)
        elif status.episode == -1 and (previous not in (None, -1) or (node, self.current) in self.lagging_named):
            # a new incarnation (restarted after a kill, or after it was named): its time runs from now
            self.behind_since[node] = time.monotonic()
            self.lagging_named.discard((node, self.current))
        else:
            self.behind_since.setdefault(node, time.monotonic())

    def nodes_not_connected(self) -> list[str]:
        return [n for n in self.expected_nodes if not self.node_connected.get(n, False)]

    def graph_connected(self) -> bool:
        return self.connected.done() and not self.nodes_not_connected()

    def announce(self, index: int) -> None:
        self.current = index
        self.behind_since = dict.fromkeys(self.followers, time.monotonic())
        self.moved_at = time.monotonic()
        self.last_progress = -1
        if self.clock_mode != "lockstep":
            self.schedule_on_the_wall_clock(index)
        episode = self.schedule[index]
        self.progress = (0, episode.samples)
        self.pub_episode.publish(String(data=episode.to_json()))
        print(f"{c.Status.EPISODE} {episode.index} {episode.phase} {episode.controller} {episode.samples}", flush=True)

    def schedule_on_the_wall_clock(self, index: int) -> None:
        """Real time: the episode starts REAL_TIME_LEAD_NS from now on the system clock (on the
        1 ms grid), so that every sample's header.stamp is its ROS time, as a hardware driver
        stamps it; the run configuration (latched) is sent again with the start."""
        planned = self.schedule[index]
        start = -(-(time.time_ns() + REAL_TIME_LEAD_NS) // c.CONTROL_PERIOD_NS) * c.CONTROL_PERIOD_NS
        self.schedule[index] = replace(planned, start_ns=max(start, planned.start_ns))
        self.config["episodes"][index] = json.loads(self.schedule[index].to_json())
        self.pub_config.publish(String(data=json.dumps(self.config, sort_keys=True)))

    def on_status(self, msg: String) -> None:
        if self.current < 0 or self.waiting_identification:
            return
        status = json.loads(msg.data)
        episode = self.schedule[self.current]
        if status["episode"] != episode.index:
            return
        k = status["k"]
        if k != self.progress[0]:
            self.moved_at = time.monotonic()
        self.progress = (k, episode.samples)
        step = max(1, int(self.progress_every * episode.samples))
        if k // step > self.last_progress:
            self.last_progress = k // step
            print(f"{c.Status.PROGRESS} {episode.index} {k} {episode.samples}", flush=True)
        if not status["done"]:
            return
        if episode.phase == "identification":
            self.waiting_identification = True
            self.call_identify()
        elif episode.final:
            print(f"{c.Status.DONE} {episode.index}", flush=True)
            self.finished = True
            self.finish(0)
        else:
            self.announce(self.current + 1)

    def call_identify(self) -> None:
        if not self.client.service_is_ready():
            self.identify_due = True          # on_tick retries
            self.log_throttled("info", "waiting for the identify service", 2.0)
            return
        self.identify_due = False
        future = self.client.call_async(Trigger.Request())
        future.add_done_callback(self.on_identify_response)

    def on_identify_response(self, future) -> None:
        response = future.result()
        if not response.success:
            self.failure = f"identification refused: {response.message}"
            self.get_logger().error(self.failure)
            self.publish_diagnostics()
            self.finish(3)

    def on_identification_report(self, msg: String) -> None:
        """A solve that failed after the service accepted the request (too few or missing
        samples, an ill-conditioned regressor) ends the run: no initial_parameters will come."""
        report = json.loads(msg.data)
        if not self.waiting_identification or "error" not in report \
                or report.get("episode") != self.current:
            return
        self.waiting_identification = False
        self.failure = f"identification failed: {report['error']}"
        self.get_logger().error(self.failure)
        self.publish_diagnostics()
        self.finish(3)

    def on_initial_parameters(self, msg: JointState) -> None:
        if not self.waiting_identification:
            return
        self.waiting_identification = False
        self.identified_at = self.current
        print(c.Status.IDENTIFIED, flush=True)
        self.announce(self.current + 1)

    def waiting_for(self) -> str:
        if self.finished or self.failure:
            return "nothing"
        if self.current < 0:
            return "start" if self.graph_connected() else "graph"
        if self.identify_due:
            return "identify_service"
        if self.waiting_identification:
            return c.INITIAL_PARAMETERS.name
        return c.EPISODE_STATUS.name

    def diagnostic_values(self) -> dict:
        waiting = self.waiting_for()
        if self.failure:
            level, message = "ERROR", self.failure
        elif self.stall_named is not None and self.stalled_for() > self.stall_timeout:
            level, message = "ERROR", (f"the lockstep loop has stood at sample {self.progress[0]} for "
                                       f"{self.stalled_for():.0f} s")
        elif waiting == "graph":
            waiting_on = self.nodes_not_connected() + ([] if self.connected.done() else [self.get_name()])
            level, message = "OK", f"waiting for the graph: not connected yet: {', '.join(waiting_on)}"
        elif waiting == "identify_service":
            level, message = "WARN", "the identify service is not available"
        elif self.finished:
            level, message = "OK", "protocol complete"
        else:
            level, message = "OK", f"waiting for {waiting}"
        out = {"episodes": len(self.schedule), "episode": self.current, "waiting_for": waiting,
               "protocol.level": level, "protocol.message": message}
        if 0 <= self.current < len(self.schedule):
            episode = self.schedule[self.current]
            k, samples = self.progress
            out.update({"phase": episode.phase, "controller": episode.controller,
                        "progress": f"{k}/{samples}",
                        "progress_fraction": f"{k / max(1, episode.samples - 1):.3f}"})
        out["identified_after_episode"] = "-" if self.identified_at is None else self.identified_at
        out["not_taken_up_by"] = (", ".join(self.lagging()) or "-") if self.current >= 0 else "-"
        out["deaf"] = ", ".join(self.deaf) if self.stalled_for() > self.deaf_timeout and self.deaf else "-"
        return out


def main(args=None) -> int:
    return run_node(SequencerNode, args)


if __name__ == "__main__":
    sys.exit(main())
