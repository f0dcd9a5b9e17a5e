"""What the controller-side nodes share: episode bookkeeping and stamp-matched sample buffers."""
from __future__ import annotations

from std_msgs.msg import String
from sensor_msgs.msg import JointState

from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import convert, ros
from rps3_msgs_py.run import scenario_of, settings_of, trajectory_of


class EpisodeNode(ros.GraphNode):
    """Follows ``episode`` (and ``initial_parameters`` for ARCPI) and collects measurement(k) =
    joint_states(k) + pressures(k) by stamp. Subclasses implement :meth:`configure` and
    :meth:`advance` (called whenever new samples may complete a step)."""

    def __init__(self, name: str):
        super().__init__(name)
        self.settings = settings_of(self.options)
        self.scenario = scenario_of(self.options)
        self.dt = self.settings.platform.simulation.control_period
        self.episode: c.Episode | None = None
        self.pending: c.Episode | None = None
        self.identified: dict | None = None
        self.rods: dict[int, object] = {}
        self.pressures: dict[int, tuple] = {}
        self.rejected = 0
        self.subscription(c.EPISODE, String, self.on_episode)
        self.subscription(c.INITIAL_PARAMETERS, JointState, self.on_initial_parameters)
        # 1 kHz streams arrive raw and are read straight from the CDR buffer (rps3_msgs_py.cdr)
        self.subscription(c.JOINT_STATES, JointState, self.on_rods, raw=True)
        self.subscription(c.PRESSURES, JointState, self.on_pressures, raw=True)

    # ---- episodes ----------------------------------------------------------------------------
    def on_episode(self, msg: String) -> None:
        episode = c.Episode.from_json(msg.data)
        if self.episode is not None and episode.index <= self.episode.index:
            return
        self.pending = episode
        self.try_configure()

    def on_initial_parameters(self, msg: JointState) -> None:
        try:
            self.identified = convert.initial_parameters(msg)
        except convert.MessageLayoutError as exc:
            self.reject(exc)
            return
        self.try_configure()

    def try_configure(self) -> None:
        episode = self.pending
        if episode is None:
            return
        if episode.controller == "ARCPI" and self.identified is None:
            return                      # wait for the identification result (latched)
        self.pending = None
        self.episode = episode
        self.rods = {k: v for k, v in self.rods.items() if episode.index_of(k) is not None}
        self.pressures = {k: v for k, v in self.pressures.items() if episode.index_of(k) is not None}
        self.trajectory = trajectory_of(episode, self.scenario, self.settings)
        self.configure(episode)
        if self.clock_mode != "lockstep":
            self.warm_up()
        self.advance()

    def warm_up(self) -> None:
        """Real time: the episode's core (``self.core``, when it has ``warm_up``) loads its numba
        kernels before the first sample, not in the first control period (ControllerCore.warm_up)."""
        warm = getattr(getattr(self, "core", None), "warm_up", None)
        if warm is not None:
            warm()

    def configure(self, episode: c.Episode) -> None:
        raise NotImplementedError

    def advance(self) -> None:
        raise NotImplementedError

    # ---- samples -----------------------------------------------------------------------------
    def store(self, raw: bytes, view, decode, buffer: dict) -> int | None:
        """Decode one raw 1 kHz sample into ``buffer`` under its stamp and return the stamp; a
        malformed sample is refused (counted, logged) and gives None."""
        try:
            msg = view(raw)
            buffer[msg.stamp] = decode(msg)
        except (convert.MessageLayoutError, cdr.CdrError) as exc:
            self.reject(exc)
            return None
        return msg.stamp

    def on_rods(self, raw: bytes) -> None:
        if self.store(raw, cdr.JointStateView, convert.rod_positions, self.rods) is not None:
            self.advance()

    def on_pressures(self, raw: bytes) -> None:
        if self.store(raw, cdr.JointStateView, convert.pressures, self.pressures) is not None:
            self.advance()

    def lockstep_resume(self, episode: c.Episode) -> None:
        """Lockstep, (re)started mid-episode: the transient-local history holds only the writer's
        last samples (contract.LOCKSTEP depth), so sample 0 may be gone for good and waiting for it
        would stall the loop. The oldest sample delivered is where this node starts (``first``:
        it re-initialises there), as a real-time node starts at the newest. A node up from the
        start always has sample 0 first: the plant publishes nothing else before its command."""
        if not self.first or self.k != 0 or episode.stamp_ns(0) in self.rods:
            return
        ks = [k for k in (episode.index_of(s) for s in self.rods) if k is not None]
        if ks:
            self.k = min(ks)

    def newest_sample(self, episode: c.Episode):
        """Real time: (k, stamp) of the newest complete measurement in this episode, or None (a late
        sample is not waited for)."""
        newest = max((s for s in self.rods if s in self.pressures), default=None)
        if newest is None or episode.index_of(newest) is None:
            return None
        return episode.index_of(newest), newest

    def measurement(self, stamp: int, k: int):
        """measurement(k) once both halves arrived (None before), consumed from the buffers."""
        if stamp not in self.rods or stamp not in self.pressures:
            return None
        from .episode import measurement_of
        rods = self.rods.pop(stamp)
        p_a, p_b, p_s = self.pressures.pop(stamp)
        return measurement_of(k, self.dt, rods, p_a, p_b, p_s)

    def reject(self, exc: Exception) -> None:
        self.rejected += 1
        self.get_logger().warning(f"message refused: {exc}", throttle_duration_sec=1.0)

    @staticmethod
    def prune(buffer: dict, below: int) -> None:
        """Drop entries stamped before ``below`` (replays, or samples skipped in real time)."""
        for key in [k for k in buffer if k < below]:
            del buffer[key]
