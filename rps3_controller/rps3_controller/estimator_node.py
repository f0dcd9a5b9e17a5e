"""Estimator node: the online RLS (Eqs. 13-21) on its own process, one sample behind the loop.

For an adaptive episode (ARC, ARCPI) it publishes, stamped t_{-1}, its initial estimate (ARC:
theta_hat(0) = [100, 20, 10]; ARCPI: the identification's theta_0), then for each sample k the
estimate after folding in measurement(k) and u(k-1), stamped t_k, which the controller uses at
step k+1. It runs its own copy of the controller's velocity observer (same inputs, same numbers)
instead of putting a velocity stream on the wire. Real time: a u(k-1) that did not arrive is the
newest command while the plant would still hold it, then the null voltage its watchdog applies
(``command_timeout``, safety.yaml), so a dead controller's last command is not learnt from.

/diagnostics (issue 5): the estimator's health (rps3.supervisor.estimator_health: covariance,
excitation, active bounds, rejected updates), the loop timing of its steps and refused messages.

A restart resumes from the last estimate, not from theta_hat(0): every ``checkpoint_every``
samples the node writes the estimate in force to ``checkpoint_file`` (:class:`EstimateCheckpoint`,
replaced atomically; the launcher gives each platform's estimator one in the run directory and
clears it when a run starts), and a node whose first sample of an episode is not sample 0 (it
joins the episode under way: a restart) starts there from the checkpoint of that episode (the
covariance starts afresh, as from theta_hat(0)). A write costs about 0.25 ms here (2.4 us per
sample at the default of 100; the real-time controller then acts once on the estimate before the
one it delays). A file on disk, not a latched topic: transient-local data lives in its
writer's history and dies with the process it would have to outlive. A checkpoint that is
malformed, of another episode or run, or outside B_theta (Eq. 16) is ignored with a warning that
says why.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from sensor_msgs.msg import JointState

from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import convert, ros
from rps3_graph.node import describe
from rps3_graph.process import run_node
from rps3.loop import ADAPTIVE, EstimatorStep, Identified
from .nodes_common import EpisodeNode, command_reader


@dataclass(frozen=True)
class EstimateCheckpoint:
    """The estimate in force after sample ``k`` of one episode (``episode`` index, its
    ``start_ns``, its ``controller``): theta_hat rows [b, A_f, theta3] per axis (SI, as on
    ``estimates``), theta_b (bar/s) and the load deviation (kg, kg m; zeros when not adapted)."""
    episode: int
    start_ns: int
    controller: str
    k: int
    theta: tuple[tuple[float, float, float], ...]
    theta_b: tuple[float, float, float]
    load: tuple[float, float, float, float]

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "EstimateCheckpoint":
        """Parse and check one checkpoint; ValueError names the field that is wrong."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"not JSON ({exc.msg})") from None
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        for name, kind in (("episode", int), ("start_ns", int), ("controller", str), ("k", int)):
            if not isinstance(data.get(name), kind) or isinstance(data.get(name), bool):
                raise ValueError(f"{name}: {data.get(name)!r} is not a {kind.__name__}")
        theta = _finite_array(data, "theta", (3, 3))
        theta_b = _finite_array(data, "theta_b", (3,))
        load = _finite_array(data, "load", (len(c.LOAD_NAMES),))
        return cls(data["episode"], data["start_ns"], data["controller"], data["k"],
                   tuple(map(tuple, theta.tolist())), tuple(theta_b.tolist()), tuple(load.tolist()))

    def is_for(self, episode: c.Episode) -> bool:
        return (self.episode, self.start_ns, self.controller) == (episode.index, episode.start_ns,
                                                                  episode.controller)

    def write(self, path: Path) -> None:
        """Replace ``path`` at once: a reader (a restart) never sees half a file."""
        partial = path.with_name(path.name + ".partial")
        partial.write_text(self.to_json())
        os.replace(partial, path)


def _finite_array(data: dict, name: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        value = np.asarray(data.get(name), dtype=float)
    except (TypeError, ValueError):
        value = None
    if value is None or value.shape != shape or not np.all(np.isfinite(value)):
        raise ValueError(f"{name}: not {' x '.join(map(str, shape))} finite numbers")
    return value


class EstimatorNode(EpisodeNode):
    def __init__(self):
        super().__init__(c.ESTIMATOR_NODE.node_name, batched=True)
        self.commands: dict[int, np.ndarray] = {}
        self.core: EstimatorStep | None = None
        self.k = 0
        valve = self.settings.platform.valve
        self.voltage_range = (valve.voltage_min, valve.voltage_max)
        self.command_reader = command_reader(*self.voltage_range)
        self.null_voltage = np.full(3, valve.null_voltage)
        safety = self.configuration["safety"]
        self.command_timeout_ns = int(round(safety.watchdog.command_timeout * 1e9))
        self.declare_parameter("checkpoint_file", "", describe(
            "file the estimate in force is kept in, and a restart resumes from ('' = none)"))
        self.declare_parameter("checkpoint_every", 100, describe(
            "samples between two checkpoints", 1, 100000, integer=True))
        path = self.get_parameter("checkpoint_file").value
        self.checkpoint_file = Path(path) if path else None
        self.checkpoint_every = self.get_parameter("checkpoint_every").value
        if self.checkpoint_file is not None:
            try:
                self.checkpoint_file.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ValueError(f"checkpoint_file = {path!r}: its directory cannot be made "
                                 f"({exc.strerror})") from None
        self.newest_command: tuple[int, np.ndarray] | None = None
        from rps3.supervisor import LoopTiming
        self.loop_timing = LoopTiming(self.dt)
        self.pub = self.publisher(c.ESTIMATES, JointState)
        self.unpublished = None          # real time: the newest estimate of a batch, sent once it is in
        self.encoder = ros.state_encoder(c.ESTIMATE_NAMES)     # published as CDR bytes (1 kHz)
        if self.batches:
            self.batched_input(c.VALVE_VOLTAGES, JointState, self.on_command)
        else:
            self.subscription(c.VALVE_VOLTAGES, JointState, self.on_command, raw=True)

    def configure(self, episode: c.Episode) -> None:
        self.prune(self.commands, episode.stamp_ns(0))
        self.newest_command = None
        self.k = 0
        self.first = True
        self.folded = False         # a command folded in since the (re)start
        self.get_logger().info(f"episode {episode.index}: {episode.controller} on {episode.phase}"
                               + ("" if episode.controller in ADAPTIVE else " (nothing to estimate)"))
        if episode.controller not in ADAPTIVE:
            self.core = None
            return
        self.core = EstimatorStep(episode.controller, self.settings, self.trajectory,
                                  Identified.from_parameters(self.identified))
        initial = self.core.estimate
        self.pub.publish(ros.encode_estimates(self.encoder, episode.stamp_ns(-1), initial.theta,
                                              initial.theta_b, initial.load))

    def resume(self, episode: c.Episode) -> None:
        """Start from the checkpoint of this episode, if a predecessor left one."""
        if self.checkpoint_file is None or not self.checkpoint_file.exists():
            return
        try:
            checkpoint = EstimateCheckpoint.from_json(self.checkpoint_file.read_text())
            if not checkpoint.is_for(episode):
                return                           # a previous episode's or run's: not this estimate
            self.core.estimator.reset(np.array(checkpoint.theta), np.array(checkpoint.theta_b))
            if self.core.load is not None:
                self.core.load.reset(np.array(checkpoint.load))
        except (OSError, ValueError) as exc:
            self.get_logger().warning(f"checkpoint {self.checkpoint_file} ignored: {exc}")
            return
        self.get_logger().info(f"episode {episode.index}: resumed from the estimate after sample "
                               f"{checkpoint.k} ({self.checkpoint_file})")

    def keep_checkpoint(self, episode: c.Episode, estimate) -> None:
        load = np.zeros(len(c.LOAD_NAMES)) if estimate.load is None else estimate.load
        try:
            EstimateCheckpoint(episode.index, episode.start_ns, episode.controller, self.k,
                               tuple(map(tuple, np.asarray(estimate.theta).tolist())),
                               tuple(np.asarray(estimate.theta_b).tolist()),
                               tuple(load.tolist())).write(self.checkpoint_file)
        except OSError as exc:            # a full disk must not stop the estimates
            self.log_throttled("warning", f"checkpoint {self.checkpoint_file} not written: {exc}", 10.0)

    def on_command(self, raw: bytes) -> None:
        stamp = self.store(raw, cdr.JointStateView, self.decode_command, self.commands,
                           fast=self.command_reader, measured=True)
        if stamp is not None:
            if self.newest_command is None or stamp > self.newest_command[0]:
                self.newest_command = (stamp, self.commands[stamp])
            self.changed()

    def applied_command(self, stamp: int):
        """Real time, u(k-1) missing: what the valves got - the newest command, which the plant
        holds, until its watchdog (command_timeout) puts them at null. A dead controller's last
        command must not be folded in for as long as it stays dead."""
        older = [s for s in self.commands if s < stamp]
        if older:
            newest = max(older)
            u = self.commands[newest]
        elif self.newest_command is not None and self.newest_command[0] < stamp:
            newest, u = self.newest_command       # (a batch may hold commands after this sample)
        else:
            return None
        return u if stamp - newest <= self.command_timeout_ns else self.null_voltage

    def decode_command(self, msg) -> object:
        return convert.valve_voltages(msg, *self.voltage_range)

    def advance(self) -> None:
        episode, core = self.episode, self.core
        if episode is None:
            return
        if core is None:
            # not adaptive: drop this episode's samples (the buffers must not grow) but keep a
            # later episode's, which can arrive before its announcement is configured (an ARCPI
            # episode waits for the identification result): clearing them lost sample 0 and
            # stalled the lockstep loop at the start of the tracking episode
            for buffer in (self.rods, self.pressures, self.commands):
                self.prune(buffer, episode.end_ns + 1)
            return
        if self.clock_mode != "lockstep":
            self.advance_in_order(episode, core)
            return
        self.lockstep_resume(episode)
        while self.k < episode.samples:
            stamp = episode.stamp_ns(self.k)
            previous = stamp - c.CONTROL_PERIOD_NS
            u_previous = None
            if self.k > 0 and not self.first:      # the first sample re-initialises: no u(k-1) needed
                u_previous = self.commands.get(previous)
                if u_previous is None:
                    later = [s for s in self.commands if s > previous]
                    if not later:
                        return                                # still to come
                    # u(k-1) will never come: a restarted controller answers from the sample it
                    # joined at, and its predecessor's last command can die with it on the way
                    if not self.folded:                       # replaying from before the commands
                        self.k, self.first = episode.index_of(min(later)) + 1, True
                        continue
                    # mid-run: the valves held a command we never saw; fold in the last one known
            if not self.fold_in(episode, core, stamp, u_previous):
                return
            self.commands.pop(previous, None)

    def advance_in_order(self, episode: c.Episode, core) -> None:
        """Real time: every complete sample from ``self.k`` on, in order (a batch holds ~10; none
        is skipped), with u(k-1) or, lost, the command the plant then held (applied_command);
        what is older than the newest folded in is dropped once (a half lost on the way)."""
        first, period = episode.stamp_ns(self.k), c.CONTROL_PERIOD_NS
        ready = sorted(s for s in self.rods if first <= s <= episode.end_ns and s in self.pressures)
        for stamp in ready:
            self.k = episode.index_of(stamp)
            u_previous = None
            if self.k > 0 and not self.first:
                u_previous = self.commands.get(stamp - period)
                if u_previous is None:
                    u_previous = self.applied_command(stamp)
            self.fold_in(episode, core, stamp, u_previous)
        if ready:
            for buffer in (self.rods, self.pressures):
                self.prune(buffer, ready[-1] + 1)
            self.prune(self.commands, ready[-1])

    def fold_in(self, episode: c.Episode, core, stamp: int, u_previous) -> bool:
        """Sample ``self.k`` (at ``stamp``) into the estimate, sent (one per batch in real time)
        and checkpointed; False when its measurement is not complete."""
        self.folded = self.folded or u_previous is not None
        measurement = self.measurement(stamp, self.k)
        if measurement is None:
            return False
        if self.first and self.k > 0:
            self.resume(episode)          # joining an episode under way: a restart
        estimate = core.update(self.k, measurement, u_previous, first=self.first)
        self.first = False
        if self.deferring:
            self.unpublished = (stamp, estimate)
        else:
            self.pub.publish(ros.encode_estimates(self.encoder, stamp, estimate.theta,
                                                  estimate.theta_b, estimate.load))
        if self.checkpoint_file is not None and self.k % self.checkpoint_every == 0:
            self.keep_checkpoint(episode, estimate)
        self.loop_timing.tick(time.monotonic())
        self.k += 1
        return True


    def after_batch(self) -> None:
        """Real time: one estimate per batch, the newest (the controller acts on the newest it
        holds; the estimate moves slowly)."""
        if self.unpublished is not None:
            stamp, estimate = self.unpublished
            self.pub.publish(ros.encode_estimates(self.encoder, stamp, estimate.theta,
                                                  estimate.theta_b, estimate.load))
            self.unpublished = None

    def diagnostic_values(self) -> dict:
        from rps3.supervisor import estimator_health
        out = {"sample": self.k}
        out.update({f"loop.{k}": v for k, v in self.loop_timing.health().items()})
        if self.core is not None:
            out.update({f"estimator.{k}": v for k, v in estimator_health(self.core.estimator.health()).items()})
            if self.core.load is not None:
                out.update({f"estimator.{k}": v for k, v in self.core.load.health().items()})
        return out


def main(args=None) -> int:
    return run_node(EstimatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
