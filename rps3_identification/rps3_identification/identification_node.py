"""Identification node: the paper's one-shot identification (Sec. 3.2, Eqs. 22-33, 50-51) as a service.

During an identification episode it collects every measurement(k) (rod positions and chamber
pressures, matched by stamp). The ``identify`` service (std_srvs/Trigger) answers at once ("solving")
and hands the least-squares solve to a worker thread, so the node keeps collecting and answering
while it runs; the worker waits until the episode's collection is over, solves on the samples that came (short runs
of lost samples bridged, rows near longer gaps left out: rps3.identification.IdentificationSamples;
too little or too poorly exciting data fails in one line with the counts and the longest gap), and
publishes ``initial_parameters`` (theta_0 and the rigid-body model; latched, so a late joiner gets
it) and ``identification_report`` (JSON). A second request while a solve runs is refused.

The 1 kHz readers (``joint_states``, ``pressures``) are taken in batches every ``take_period``
(rps3_graph.node.GraphNode.batch_subscription) and exist only while the node may need them, since
each costs this process and every publisher a reception per sample:

* from start-up until the first episode announced is not an identification one: the plant starts
  a run that begins with identification only when its expected joint_states readers
  (rps3_msgs_py.contract.joint_states_subscribers, this node among them) have matched, and a run
  that begins with tracking without this node's;
* from an identification episode's announcement (created then if absent: the EventsExecutor picks
  up entities created after the node was added) until its collection is over: both streams' last
  sample k = N-1 is in, or a later episode is announced.

In lockstep the streams are reliable, transient local with a deep history, so a reader created at
the announcement still receives the episode from k = 0, and a reliable reader delivers in order:
once a stream's last sample is in, an earlier one still missing (matched too late, or lagged beyond
the writer's history) will never come, and the solve goes on without it instead of waiting.
Real time: best effort; lost samples are normal, and the solve uses what it received.
``keep_listening`` keeps the readers for the whole run.

/diagnostics (beside the base report): ``state`` idle | collecting | solving | done | failed,
samples collected against the episode's, the latest episode announced (``announced``, any phase),
whether the stream readers exist (``listening``), the condition number of the last solve (against
estimation.yaml's refusal limit), its residual and identified mass, and the last error;
``identification.level`` ERROR after a failed solve.
"""
from __future__ import annotations

import json
import math
import sys
import threading
from time import monotonic

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import convert, ros
from rps3_graph.node import GraphNode, describe, steady_clock
from rps3_graph.process import run_node
from rps3_graph.run import scenario_of, settings_of, trajectory_of


IDLE, COLLECTING, SOLVING, DONE, FAILED = "idle", "collecting", "solving", "done", "failed"
STREAMS = (c.JOINT_STATES.name, c.PRESSURES.name)


class IdentificationNode(GraphNode):
    def __init__(self):
        super().__init__(c.IDENTIFICATION_NODE.node_name)
        self.declare_parameter("solve_timeout", 120.0, describe(
            "longest wait (wall s) for the end of the episode's collection before a solve gives up",
            1.0, 3600.0))
        self.solve_timeout = self.get_parameter("solve_timeout").value
        self.declare_parameter("keep_listening", False, describe(
            "keep the 1 kHz subscriptions for the whole run (by default they exist only until the "
            "first episode is announced and during an identification episode: each costs a "
            "reception per sample here and in the publisher)"))
        self.keep_listening = self.get_parameter("keep_listening").value
        self.settings = settings_of(self.options, self.configuration)
        self.scenario = scenario_of(self.options)
        from rps3.supervisor import rod_limit
        limit = rod_limit(self.configuration["safety"], self.settings.platform)
        self.envelope = {c.JOINT_STATES.name: (-limit, limit),            # what a sensor can read
                         c.PRESSURES.name: (0.0, self.settings.platform.sensors.pressure_range)}
        self.announced: c.Episode | None = None     # the latest episode of any phase
        self.episode: c.Episode | None = None       # the latest identification episode
        self.lock = threading.Lock()
        self.complete = threading.Condition(self.lock)
        self.rods: dict[int, np.ndarray] = {}
        self.pressures: dict[int, tuple] = {}
        self.last_in: set[str] = set()              # streams whose sample k = N-1 is in
        self.collection_over = False                # nothing more of the episode will be collected
        self.worker: threading.Thread | None = None
        self.rejected = 0
        self.state = IDLE
        self.last_error = ""
        self.condition_number = math.nan
        self.residual_rms = math.nan
        self.identified_mass = math.nan
        self.solve_seconds = math.nan
        self.pub_params = self.publisher(c.INITIAL_PARAMETERS, JointState)
        self.pub_report = self.publisher(c.IDENTIFICATION_REPORT, String)
        self.msg_params = ros.named_state(c.INITIAL_PARAMETER_NAMES)
        self.subscription(c.EPISODE, String, self.on_episode)
        self.sample_subscriptions: list = []      # (BatchSubscription, collect)
        self.listen()                 # a run that begins with identification waits for this reader
        self.declare_parameter("take_period", 0.01, describe(
            "seconds (steady clock) between two takes of the queued samples", 0.001, 0.2))
        self.create_timer(self.get_parameter("take_period").value, self.take, clock=steady_clock())
        self.create_service(Trigger, c.IDENTIFY_SERVICE, self.on_identify)

    # ---- the stream readers (created and destroyed from executor callbacks only) -------------
    def listen(self) -> None:
        if not self.sample_subscriptions:
            self.sample_subscriptions = [
                (self.batch_subscription(c.JOINT_STATES, JointState), self.on_rods),
                (self.batch_subscription(c.PRESSURES, JointState), self.on_pressures)]

    def take(self) -> None:
        """The samples queued since the last take (batched readers: no wake-up per sample)."""
        for reader, collect in list(self.sample_subscriptions):
            for raw, _ in reader.take():
                collect(raw)
                if not self.sample_subscriptions:
                    return                # stopped listening on this sample

    def stop_listening(self) -> None:
        if self.keep_listening or not self.sample_subscriptions:
            return
        for reader, _ in self.sample_subscriptions:
            self.destroy_batch_subscription(reader)
        self.sample_subscriptions = []
        with self.lock:
            self.close_collection()

    def close_collection(self) -> None:
        """Nothing more of the identification episode will come (the caller holds the lock)."""
        self.collection_over = True
        self.complete.notify_all()

    # ---- episodes and samples ----------------------------------------------------------------
    def on_episode(self, msg: String) -> None:
        episode = c.Episode.from_json(msg.data)
        if self.announced is not None and episode.index <= self.announced.index:
            return
        trajectory = (trajectory_of(episode, self.scenario, self.settings)   # refused first: a plan
                      if episode.phase == "identification" else None)       # this node cannot follow
        self.announced = episode
        if episode.phase != "identification":
            with self.lock:
                self.close_collection()
            self.stop_listening()
            self.took_episode(episode.index)
            return
        with self.lock:
            self.episode = episode
            self.trajectory = trajectory
            self.rods = {}
            self.pressures = {}
            self.last_in = set()
            self.collection_over = False
            self.state = COLLECTING
        self.listen()
        self.took_episode(episode.index)

    def on_rods(self, msg: JointState) -> None:
        self._collect(msg, c.JOINT_STATES.name, self.rods, convert.rod_positions)

    def on_pressures(self, msg: JointState) -> None:
        self._collect(msg, c.PRESSURES.name, self.pressures, convert.pressures)

    def _collect(self, raw, stream: str, buffer, read) -> None:
        """Outside its identification episode the node only reads a sample's stamp."""
        announced, episode = self.announced, self.episode
        try:
            stamp = cdr.stamp_ns(raw)
            if announced is None or announced.phase != "identification":
                return                    # before the first episode: not ours to collect
            k = episode.index_of(stamp)
            if k is None:
                return                    # another episode's (a transient-local replay)
            msg = cdr.JointStateView(raw)
            value = read(msg)
            values = np.concatenate([np.ravel(v) for v in (value if isinstance(value, tuple) else (value,))])
            low, high = self.envelope[stream]
            if not np.all((values >= low) & (values <= high)):
                raise ValueError(f"{stream}: {np.round(values, 4).tolist()} beyond what its sensors read "
                                 f"({low:g} to {high:g}, SI)")
        except (convert.MessageLayoutError, cdr.CdrError, ValueError) as exc:
            self.rejected += 1
            self.log_throttled("warning", f"message refused: {exc}", 1.0)
            return
        with self.lock:
            if self.episode is not episode:
                return                    # announced meanwhile (not on this thread: defensive)
            buffer[stamp] = value
            if k == episode.samples - 1:
                self.last_in.add(stream)
            over = self.last_in == set(STREAMS)
            if over:
                self.close_collection()
        if over:
            self.stop_listening()

    # ---- the service -------------------------------------------------------------------------
    def on_identify(self, request, response):
        if self.episode is None:
            response.success, response.message = False, "no identification episode has run"
        elif self.worker is not None and self.worker.is_alive():
            response.success, response.message = False, "a solve is already running"
        else:
            with self.lock:
                self.state = SOLVING
            self.worker = threading.Thread(target=self.solve_or_report, args=(self.episode,), daemon=True)
            self.worker.start()
            response.success = True
            response.message = (f"solving episode {self.episode.index}; the result is published "
                                f"latched on {c.INITIAL_PARAMETERS.name}")
        return response

    def solve_or_report(self, episode: c.Episode) -> None:
        """The worker thread: :meth:`solve`, and any error it did not expect is reported as a
        failed solve (the sequencer then ends the run) instead of dying with the thread unseen."""
        try:
            self.solve(episode)
        except Exception as exc:
            import traceback
            self.get_logger().error(traceback.format_exc())
            with self.lock:
                self.report({"episode": episode.index, "error": f"{type(exc).__name__}: {exc}"})

    def solve(self, episode: c.Episode) -> None:
        from rps3.experiment import geometry_of
        from rps3.identification import IdentificationSamples, identify
        started = monotonic()
        with self.lock:
            over = self.complete.wait_for(lambda: self.collection_over, timeout=self.solve_timeout)
            n = episode.samples
            rods, p_a, p_b = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full((n, 3), np.nan)
            received = np.zeros(n, bool)
            counts = (len(self.rods), len(self.pressures))
            for k in range(n):
                stamp = episode.stamp_ns(k)
                if stamp in self.rods and stamp in self.pressures:
                    rods[k], (p_a[k], p_b[k], _) = self.rods[stamp], self.pressures[stamp]
                    received[k] = True
        time = self.trajectory.time
        keep = time >= self.scenario.identification.settle_time
        try:
            samples = IdentificationSamples(time=time[keep], rod_position=rods[keep],
                                            pressure_a=p_a[keep], pressure_b=p_b[keep],
                                            received=received[keep])
            result = identify(samples, geometry_of(self.settings.platform), self.settings.platform,
                              self.settings.estimation)
        except ValueError as exc:
            lost, gaps, longest = IdentificationSamples(time, np.zeros((n, 3)), np.zeros((n, 3)),
                                                        np.zeros((n, 3)), received).gaps()
            ending = "" if over else f" (no end of the collection within solve_timeout = {self.solve_timeout:g} s)"
            self.report({"episode": episode.index, "error": (
                f"identification refused: {exc}; received {counts[0]} joint_states and "
                f"{counts[1]} pressures of {n} samples, {lost} lost in {gaps} gaps, the longest "
                f"{longest} ms{ending}")})
            return
        with self.lock:
            self.state = DONE
            self.last_error = ""
            self.condition_number = result.condition_number
            self.residual_rms = result.residual_rms
            self.identified_mass = result.mass
            self.solve_seconds = monotonic() - started
        values = np.concatenate([result.theta0.ravel(), [result.mass], result.first_moment,
                                 result.inertia, [result.condition_number]])
        self.pub_report.publish(String(data=json.dumps({
            "episode": episode.index,
            "estimated": {"mass": result.mass, "first_moment": result.first_moment.tolist(),
                          "inertia": result.inertia.tolist(), "viscous": result.viscous.tolist(),
                          "coulomb": result.coulomb.tolist(), "theta0": result.theta0.tolist(),
                          "equivalent_mass": result.equivalent_mass.tolist(),
                          "condition_number": result.condition_number,
                          "residual_rms": result.residual_rms, "n_rows": result.n_rows}},
            sort_keys=True)))
        self.pub_params.publish(ros.fill_vector(self.msg_params, episode.end_ns, values))
        self.get_logger().info(f"identified: mass {result.mass:.2f} kg, condition number "
                               f"{result.condition_number:.1f}")

    def report(self, content: dict) -> None:
        """A failed solve: logged, published, and kept for /diagnostics (the caller may hold the lock)."""
        self.state = FAILED
        self.last_error = str(content.get("error"))
        self.get_logger().error(f"identification failed: {content.get('error')}")
        self.pub_report.publish(String(data=json.dumps(content, sort_keys=True)))

    def diagnostic_values(self) -> dict:
        with self.lock:
            episode = self.episode
            out = {"state": self.state, "episode": -1 if episode is None else episode.index,
                   "announced": -1 if self.announced is None else self.announced.index,
                   "samples_expected": 0 if episode is None else episode.samples,
                   "samples_rods": len(self.rods), "samples_pressures": len(self.pressures),
                   "listening": bool(self.sample_subscriptions),
                   "condition_number": f"{self.condition_number:.2f}",
                   "condition_limit": f"{self.settings.estimation.identification.max_condition_number:g}",
                   "residual_rms": f"{self.residual_rms:.4g} N",
                   "identified_mass": f"{self.identified_mass:.3f} kg",
                   "solve_time": f"{self.solve_seconds:.2f} s", "last_error": self.last_error}
            state = self.state
        if state == FAILED:
            out["identification.level"], out["identification.message"] = "ERROR", self.last_error
        else:
            out["identification.level"] = "OK"
            out["identification.message"] = {IDLE: "no identification episode yet",
                                              COLLECTING: "collecting samples",
                                              SOLVING: "solving", DONE: "identified"}[state]
        return out

    def close(self) -> None:
        if self.worker is not None:
            self.worker.join(timeout=1.0)


def main(args=None) -> int:
    return run_node(IdentificationNode, args)


if __name__ == "__main__":
    sys.exit(main())
