"""Controller node: valve_voltages(k) from measurement(k), desired(k) and estimates(k-1).

PID, SMC, ARC or ARCPI, as the episode says. Lockstep: waits until every input of step k has
arrived (matched by stamp), then publishes u(k) stamped t_k. Real time: computes on each
measurement with the newest desired/estimate it holds (a late sample is not waited for).

The controller also builds the episode's trajectory plan from the scenario, because the
model-based controllers precompute their feedforward model along the whole trajectory
(rps3.control.nominal.ReferenceDynamics); a desired(k) on the wire that differs from the plan is
refused (it means the trajectory node and the controller were configured differently).

Issue 5: a :class:`rps3.supervisor.ControllerGuard` watches the inputs (state, estimate,
trajectory, in sample time). When one is older than its ``watchdog.*_timeout`` (safety.yaml) the
controller publishes the null voltage instead of acting on old data; when all are fresh again it
re-initialises (velocity observer and controller state, as at k = 0) under a new epoch, sent in
``valve_voltages.header.frame_id`` (contract: ``epoch:<n>``), which is what lets the plant's
ValveGuard resume. Epochs start at the process start time in ns, so a restarted controller's
exceed its predecessor's. Lockstep: every input of step k is present by construction, the guard
acts from k = 0 and the run's numbers are those of the in-process runner.
Every measurement also goes through a :class:`rps3.supervisor.MeasurementMonitor` (malformed ->
rejected and counted; saturated or frozen sensor, supply below its minimum, a chamber outside the
pressure envelope, a rod beyond the tracking-error limit of its reference in a tracking episode ->
the guard holds null with that reason until the fault clears, the tracking error until reset).
The plant/driver's ``valve_gate`` (rps3.supervisor.GateStatus) closes the loop the other way: while
it holds null on this controller's current epoch for an e-stop, the controller holds too (its
integrators must not wind up against closed valves, and the tracking error is not judged); when it
holds for its watchdog (a stall of the plant process, or commands lost, that this controller may
never have seen) or awaits a new epoch (after an e-stop reset), the controller re-initialises at
once, as after a hold of its own: new epoch, rejoin from where the rods stand. Holding on a watchdog
report instead would deadlock when the report that follows it ("awaiting a new epoch", one latched
sample) is missed: both sides would wait for the other. A healthy lockstep run never holds at the
plant, so its numbers do not change.

Lockstep, joining the loop (every episode's start, and a restart mid-episode): the transient-local
histories replay up to contract.LOCKSTEP.depth old samples to a (re)started controller, whose
predecessor answered them all but the newest. The plant publishes sample k+1 only after it stepped
on a command for k, so every sample older than the newest one published (on joint_states, pressures
or, as estimate(k) needs measurement(k), estimates) has been answered: dropped, neither computed
nor judged (the predecessor's own valve_voltages history died with its process, so it cannot
tell). The newest one (not older than the plant's latched episode_status) is where the plant
may wait; the controller answers it re-initialised (new epoch; after sample 0, rejoin from where
the rods stand) and takes nothing further until the plant's valve_gate reports that epoch accepted.
A replay burst can pause just after a sample (no marker ends it), so that answer may have gone to a
replayed sample, which the plant ignores: then the sample after next arrives without the
acknowledgement (the plant cannot have stepped twice on one command), or the next one and nothing
more for ``join_ack_timeout``, and the controller joins again at the newest sample under a new
epoch. It answers only once it has heard the plant's latched ``valve_gate``: a restarted process
matches its readers one by one, and an acknowledgement on a reader matched later than the timeout
would look like a replay, so it would join again at every sample until it matched. At sample 0
of a fresh run the same rule answers sample 0 at once: its numbers are those of the in-process
runner.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import convert, ros
from rps3_graph.node import declare_command_key, describe, steady_clock
from rps3_graph.process import run_node
from rps3_graph.run import live_cueing

from rps3.loop import ControllerStep, Estimate, Identified, SupervisedControllerStep
from rps3.velocity import RodHistory, rod_motion_along
from rps3.supervisor import LATCHING
from .nodes_common import EpisodeNode


# Real time: desired samples taken per control step, at most (they arrive at one per step on average)
DESIRED_PER_STEP = 5


class ControllerNode(EpisodeNode):
    def __init__(self):
        super().__init__(c.CONTROLLER_NODE.node_name, callback_priority=40, receive_priority=45)
        self.desired: dict[int, dict] = {}
        self.estimates: dict[int, tuple] = {}
        self.core: ControllerStep | None = None
        self.k = 0
        self.last_estimate = None
        self.too_old = 0                          # real time: samples that came too late to answer

        # from the first sample on: a restart's replay can come before its episode is configured
        self.rod_history = RodHistory(max(round(self.safety.resume.motion_window / self.dt), 3),
                                      c.CONTROL_PERIOD_NS)
        self.next_epoch = time.time_ns()          # a restarted process counts on from above
        self.guard = None
        self.monitor = None
        self.newest_desired = None
        self.newest_estimate = None
        self.references_held = 0                  # live telemetry: commands on an older reference
        self.pub_u = self.publisher(c.VALVE_VOLTAGES, JointState)
        self.key = declare_command_key(self)          # every command sealed with it
        self.u_encoder = ros.state_encoder(c.VALVE_NAMES)
        # Real time: only the measurement wakes the controller; desired (published ahead) and
        # the estimates are taken when it acts, the newest of each held (one wake-up per sample).
        # desired comes in bursts (the trajectory node tops up 100 samples at a time, and a
        # stalled controller finds its backlog): taken all at once, a burst held the step for
        # 5-15 ms, long enough for the plant's watchdog; a few per step drain it long before
        # the samples are due (they are published hundreds of ms ahead)
        self.polled = []
        if self.clock_mode == "lockstep":
            self.subscription(c.DESIRED, JointTrajectory, self.on_desired, raw=True)
            self.subscription(c.ESTIMATES, JointState, self.on_estimates, raw=True)
        else:
            self.polled = [(self.batch_subscription(c.DESIRED, JointTrajectory), self.on_desired,
                            DESIRED_PER_STEP),
                           (self.batch_subscription(c.ESTIMATES, JointState), self.on_estimates, None)]
        self.plant_gate = None                    # the plant/driver's latest GateStatus
        self.subscription(c.VALVE_GATE, String, self.on_valve_gate)
        self.joined = False                       # lockstep: the plant took this episode's first answer
        self.join_stamp = None                    # lockstep: the sample answered to join, not yet acknowledged
        self.join_epoch = None
        self.join_sent = 0.0                      # monotonic s of that answer
        self.join_overdue = False                 # its acknowledgement overdue, as the join timer judged
        self.newest_seen = None                   # lockstep, joining: the newest sample the plant published
        self.plant_status: dict | None = None     # the plant's latest episode_status
        # The acknowledgement comes within a few ms (the log says how long), but a loaded host
        # stalls a process for hundreds of ms: a wait shorter than such a stall joins again at a
        # sample the plant took (one needless epoch change and re-initialisation). Simulated time
        # stands still meanwhile, so a long wait costs only wall time at a restart.
        self.declare_parameter("join_ack_timeout", 5.0, describe(
            "lockstep join: wall s to wait for the plant's valve_gate to acknowledge the first "
            "answer once the next sample is there; then that answer went to a replayed sample "
            "and the controller joins again at the newest one", 0.05, 60.0))
        self.join_ack_timeout = self.get_parameter("join_ack_timeout").value
        if self.clock_mode == "lockstep":
            self.subscription(c.EPISODE_STATUS, String, self.on_status)
            self.join_timer = self.create_timer(min(0.1, self.join_ack_timeout / 2), self.on_join_timer,
                                                clock=steady_clock())

    def configure(self, episode: c.Episode) -> None:
        self.core = ControllerStep(episode.controller, self.settings, self.trajectory,
                                   Identified.from_parameters(self.identified))
        # live telemetry: desired(k) is the reference, checked against the strokes only (no plan)
        self.live = episode.phase == "tracking" and live_cueing(self.scenario)
        self.last_want = None
        self.start_over()
        self.newest_desired = None
        self.k = 0
        self.joined = False
        self.newest_seen = None
        for buffer in (self.desired, self.estimates):
            self.prune(buffer, episode.stamp_ns(-1))
        self.get_logger().info(f"episode {episode.index}: {episode.controller} on "
                               f"{episode.phase} ({episode.samples} samples)")

    @property
    def safety(self):
        return self.configuration["safety"]

    def start_over(self) -> None:
        """Guard, monitor and rejoin as at an episode's start: the next step re-initialises the
        controller under a new epoch."""
        self.supervised = SupervisedControllerStep(self.core, self.safety, initial_epoch=self.next_epoch)
        self.guard, self.monitor = self.supervised.guard, self.supervised.monitor
        self.holds_logged = self.latches_logged = 0
        self.last_estimate = None
        self.join_stamp = None

    def on_desired(self, raw: bytes) -> None:
        stamp = self.store(raw, cdr.JointTrajectoryView, convert.desired, self.desired)
        if stamp is not None:
            rods, limit = self.desired[stamp]["position"], self.rod_reading_limit
            if not (-limit <= rods[0] <= limit and -limit <= rods[1] <= limit and -limit <= rods[2] <= limit):
                del self.desired[stamp]
                self.reject(ValueError(f"desired.points[0].positions = {np.round(rods, 3).tolist()} m: "
                                       f"beyond the strokes (|l| <= {self.rod_reading_limit:g} m)"))
                return
            self.newest_desired = max(stamp, self.newest_desired or stamp)
            self.changed()

    def on_estimates(self, raw: bytes) -> None:
        from rps3.supervisor import outside_bounds
        stamp = self.store(raw, cdr.JointStateView, convert.estimates, self.estimates)
        if stamp is not None:
            why = outside_bounds(*self.estimates[stamp], self.settings.estimation)
            if why:                        # finite but absurd (1e12): never acted on
                del self.estimates[stamp]
                self.reject(ValueError(why))
                return
            self.newest_estimate = max(stamp, self.newest_estimate or stamp)
            self.changed()

    def on_valve_gate(self, msg: String) -> None:
        from rps3.safety import InputRejected
        from rps3.supervisor import GATE_ESTOP, GateStatus
        try:
            status = GateStatus.from_json(msg.data, self.key)
        except InputRejected as exc:
            self.reject(exc)
            return
        self.plant_gate = status
        guard = self.guard
        if guard is not None and status.holds(guard.epoch):
            self.log_throttled("warning", f"plant holds epoch {status.epoch} at null ({status.reason}): "
                                      f"{status.message}", 1.0)
            if status.reason != GATE_ESTOP and guard.acting:
                guard.request_reinitialisation(f"plant/driver holds null ({status.reason}: {status.message})")
        if self.clock_mode == "lockstep" and not self.joined:
            self.advance()                        # heard last, or acknowledging after the next sample

    def on_status(self, msg: String) -> None:
        try:
            status = json.loads(msg.data)
            status = {key: int(status[key]) for key in ("episode", "k")}
        except (TypeError, ValueError, KeyError) as exc:
            self.reject(ValueError(f"episode_status: {exc}"))
            return
        self.plant_status = status
        if not self.joined:
            self.advance()

    def on_join_timer(self) -> None:
        """The acknowledgement's timeout is judged here only: a timer's event is queued behind every
        message that arrived before it, so one judged while a replay backlog is still being taken
        would miss an acknowledgement that sits in the queue."""
        if self.join_stamp is not None:
            self.join_overdue = time.monotonic() - self.join_sent >= self.join_ack_timeout
            self.advance()

    def plant_hold_reason(self) -> str:
        """Why the plant/driver holds this controller's commands at null (an e-stop), else ''."""
        from rps3.supervisor import GATE_ESTOP
        status = self.plant_gate
        if status is None or self.guard is None or not status.holds(self.guard.epoch) \
                or status.reason != GATE_ESTOP:
            return ""
        return f"plant/driver holds null ({status.reason}): {status.message}"

    def advance(self) -> None:
        episode, core = self.episode, self.core
        if core is None:
            return
        lockstep = self.clock_mode == "lockstep"
        if not lockstep and self.rods.keys().isdisjoint(self.pressures):
            return          # real time: no complete measurement (the other half is on its way)
        if self.polled and not self.deferring:
            self.deferring = True
            try:
                for reader, handler, limit in self.polled:
                    for raw, _ in reader.take(limit):
                        handler(raw)
            finally:
                self.deferring = False
        if lockstep and not self.joined and not self.join(episode):
            return
        while self.k < episode.samples:
            stamp = episode.stamp_ns(self.k)
            if not lockstep:
                sample = self.newest_sample(episode)
                if sample is None:
                    return
                self.k, stamp = sample
                if self.too_old_to_answer(stamp):
                    return
            if stamp not in self.rods or stamp not in self.pressures:
                return
            want = self.desired.get(stamp)
            if want is None and lockstep:
                return
            if self.live and want is None:
                want = self.newest_want(stamp)
                if want is None:
                    return
                self.references_held += 1
            estimate = self.estimates.get(stamp - c.CONTROL_PERIOD_NS) if core.adaptive else None
            if core.adaptive:
                if estimate is None and not lockstep:        # real time: the newest estimate held
                    older = [s for s in self.estimates if s < stamp]
                    estimate = self.estimates[max(older)] if older else self.last_estimate
                if estimate is None:
                    return
            if self.control(stamp, want, estimate) is None:
                return
            self.k += 1
            if not lockstep:
                for buffer in (self.rods, self.pressures, self.desired):
                    self.prune(buffer, stamp)
                self.prune(self.estimates, stamp - c.CONTROL_PERIOD_NS)

    def control(self, stamp: int, want, estimate, judge: bool = True):
        """Step ``self.k`` (sample ``stamp``, its inputs at hand): the guard's decision, with the
        command (or null) published; None when desired(k) differs from the plan (refused).
        ``judge``: check the rods against the reference (the tracking-error limit)."""
        if estimate is not None:
            self.last_estimate = estimate
        if want is not None and not self.live and not self.matches_plan(want):
            self.desired.pop(stamp)
            return None
        measurement = self.measurement(stamp, self.k)
        start = self.episode.start_ns

        def sample_time(s: int) -> float:       # on measurement.time's clock (0 at sample 0)
            return (s - start) * 1e-9
        desired_now = stamp in self.desired if self.live else want is not None
        newest_desired, newest_estimate = self.newest_desired, self.newest_estimate
        skipped = ([s for s in self.rods if s < stamp and s in self.pressures]
                   if self.clock_mode == "real_time" else ())
        command = self.supervised.update(
            self.k, measurement, None if estimate is None else Estimate(*estimate),
            received_before=sample_time(max(skipped)) if skipped else None,
            reference=self.live_reference(want) if self.live else None,
            judge=judge and self.episode.phase == "tracking", hold=self.plant_hold_reason(),
            trajectory_time=measurement.time if desired_now
            else None if newest_desired is None else sample_time(newest_desired),
            estimate_time=None if newest_estimate is None
            else sample_time(min(newest_estimate, stamp - c.CONTROL_PERIOD_NS)),
            rod_motion=lambda: rod_motion_along(self.rod_history, stamp, self.episode.index_of,
                                                self.trajectory))
        latches = sum(self.monitor.trips[cause] for cause in LATCHING)
        if latches != self.latches_logged:      # latched until an operator's reset: always said
            self.latches_logged = latches
            self.get_logger().error(f"latched at sample {self.k}: {self.monitor.reason_text()}")
        decision = command.decision
        if not decision.act and self.guard.holds != self.holds_logged:     # it began holding null
            self.holds_logged = self.guard.holds
            self.log_throttled("warning", f"holding null from sample {self.k}: {self.guard.reason}", 1.0)
        self.next_epoch = decision.epoch + 1
        self.pub_u.publish(ros.encode_valve_voltages(self.u_encoder, stamp, command.voltages,
                                                     decision.epoch, self.key))
        self.last_want = want if self.live else None
        self.desired.pop(stamp, None)
        self.estimates.pop(stamp - c.CONTROL_PERIOD_NS, None)
        return decision

    def newest_want(self, stamp: int):
        """Live telemetry, desired(k) not in yet: the newest reference received before it, held."""
        older = [s for s in self.desired if s < stamp]
        return self.desired[max(older)] if older else self.last_want

    def live_reference(self, want: dict):
        """desired(k) of live telemetry as the controller's reference (off any plan: the model is
        evaluated for it, as for a rejoin blend)."""
        from rps3.trajectory import JointReference
        return JointReference(self.k, self.k * self.dt, want["posture"], want["posture_dot"],
                              want["posture_ddot"], want["position"], want["velocity"],
                              want["acceleration"], want["jerk"])

    def join(self, episode: c.Episode) -> bool:
        """Lockstep: True once the plant has accepted this controller's first answer of the episode
        (the loop then runs on from ``self.k``); until then, answer the sample the plant waits for
        (module docstring, "joining the loop"), dropping every older one uncomputed."""
        newest = self.newest_published(episode)
        period = c.CONTROL_PERIOD_NS
        if self.join_stamp is not None:
            gate = self.plant_gate
            if gate is not None and gate.epoch == self.join_epoch:
                self.joined = True
                self.join_stamp = None
                if self.k > 1:
                    self.get_logger().info(f"joined the loop at sample {self.k - 1} (epoch {self.join_epoch}; "
                                           f"acknowledged {time.monotonic() - self.join_sent:.3f} s after the answer)")
                return True
            if newest == self.join_stamp or (newest == self.join_stamp + period and not self.join_overdue):
                return False
            self.get_logger().warning(
                f"sample {episode.index_of(self.join_stamp)} was a replay (the plant did not take its "
                f"answer, epoch {self.join_epoch}): joining again at sample {episode.index_of(newest)}")
            self.start_over()
        status = self.plant_status
        if (newest is None or status is None or status["episode"] != episode.index
                or episode.stamp_ns(status["k"]) > newest):
            return False                          # the newest sample, or the plant's progress, still to come
        if self.plant_gate is None:
            return False                          # the gate (latched) acknowledges the answer: heard first
        if newest not in self.rods or newest not in self.pressures or newest not in self.desired:
            return False
        estimate = self.estimates.get(newest - period) if self.core.adaptive else None
        if self.core.adaptive and estimate is None:
            return False
        self.prune(self.desired, newest)
        self.k = episode.index_of(newest)
        decision = self.control(newest, self.desired[newest], estimate, judge=False)
        if decision is None:
            return False
        self.join_stamp, self.join_epoch, self.join_sent = newest, decision.epoch, time.monotonic()
        self.join_overdue = False
        self.k += 1
        return False

    def newest_published(self, episode: c.Episode) -> int | None:
        """Lockstep, joining: the newest sample the plant is known to have published (None: none
        yet), every older one dropped from the buffers (a predecessor answered it: the plant
        stepped past it)."""
        inside = episode.index_of
        stamps = [s for buffer in (self.rods, self.pressures, self.estimates) for s in buffer
                  if inside(s) is not None]
        if self.newest_seen is not None:
            stamps.append(self.newest_seen)
        if not stamps:
            return None
        newest = self.newest_seen = max(stamps)
        for buffer in (self.rods, self.pressures):
            self.prune(buffer, newest)
        self.prune(self.estimates, newest - c.CONTROL_PERIOD_NS)
        return newest

    def too_old_to_answer(self, stamp: int) -> bool:
        """Real time: the plant refuses a command for a sample older than its ``command_timeout``,
        so such a sample is dropped unanswered. A controller that was busy (setting up an episode
        takes about a second, a host stall tens of ms) then acts on the next fresh sample, and a
        rejoin starts from where the rods are, not from where they were."""
        age, limit = time.time_ns() - stamp, self.safety.watchdog.command_timeout * 1e9
        if age <= limit:
            return False
        self.too_old += 1
        self.log_throttled("warning", f"sample {self.k} came {age * 1e-6:.0f} ms after its stamp (limit "
                                      f"{limit * 1e-6:.0f} ms, command_timeout): not answered; "
                                      f"{self.too_old} so far", 1.0)
        for buffer in (self.rods, self.pressures):
            self.prune(buffer, stamp + 1)
        return True

    def diagnostic_values(self) -> dict:
        out = {"sample": self.k}
        if self.clock_mode == "lockstep":
            out["joined"] = ("yes" if self.joined else "no" if self.join_stamp is None
                             else f"awaiting the plant's acknowledgement of sample {self.k - 1}")
        else:
            out["samples_too_old"] = self.too_old
            out["live_references_held"] = self.references_held
        if self.guard is not None:
            out.update({f"guard.{k}": v for k, v in self.guard.health(self.k * self.dt).items()})
            out.update({f"monitor.{k}": v for k, v in self.monitor.health().items()})
        return out

    def matches_plan(self, want: dict) -> bool:
        """desired(k) as the trajectory node sent it is this controller's plan at sample k."""
        k = want["time_from_start_ns"] // c.CONTROL_PERIOD_NS
        if k == self.k:
            position, velocity = want["position"], want["velocity"]
            plan_position, plan_velocity = self.trajectory.position[k], self.trajectory.velocity[k]
            if (position.shape == plan_position.shape and velocity.shape == plan_velocity.shape
                    and (position == plan_position).all() and (velocity == plan_velocity).all()):
                return True
        self.reject(ValueError(f"desired at sample {self.k} differs from the controller's plan"))
        return False


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
