"""Process supervisor for the rps3 graph: every node its own process, clean shutdown, no orphans.

No rclpy here (the launcher only starts processes). Each node runs as the executable a Jazzy
``ros2 run <package> <executable>`` would run (``<prefix>/lib/<package>/<executable>`` found through
AMENT_PREFIX_PATH), in its own session / process group, with

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (unless the caller set it), its own ``ROS_LOG_DIR``,
* its parameters from one generated YAML file (``--ros-args --params-file``), the namespace of its
  platform (``-r __ns:=/p1``) and, for several lockstep platforms, its platform's own ``/clock``,
* stdout/stderr in ``<run>/logs/<namespace>/<node>.log``, written by the node itself (the
  launcher follows the file for the sequencer's and recorder's status lines),
* the launcher's pid in ``RPS3_SUPERVISOR_PID``: a node whose launcher is gone (SIGKILLed, say)
  stops itself as on SIGINT instead of running on as an orphan (rps3_graph.process.StopRequest),
* the nice value of its process from ``rps3/config/graph.yaml`` (parameter ``niceness``, applied
  by the node itself: rps3.scheduling),
* for the plant and the controller, ``<run>/state/<namespace>/command.key``, the key that seals
  every valve command (made per run, mode 0600; rps3.authentication);
* for the estimator, ``<run>/state/<namespace>/estimator_checkpoint.json``, the estimate a
  restarted estimator resumes from (rps3_controller.estimator_node; cleared when a run starts).

Shutdown (end of run, Ctrl-C, SIGTERM, or a node that died): SIGINT to every process group at
once, then SIGTERM, SIGABRT (a hung node's stacks go to its log) and SIGKILL, with a grace
period each. The recorder writes what is still
queued for it (the plant's samples stop within 0.1 s of the SIGINT) before it closes the bag
(index, metadata.yaml); at the end of a run it has reported that it holds the run's last command
before any of this starts.

Faults (issue 5): :meth:`GraphLauncher.kill` SIGKILLs one node's process group mid-run and
:meth:`GraphLauncher.restart` starts the same executable with the same arguments and environment
again (log ``<node>.restart<n>.log``), in place of the dead entry, so :meth:`GraphLauncher.shutdown`
stops it like any other. A restarted recorder finds its bag directory taken and records into the
next segment beside it (``<bag>.1``, ``<bag>.2``...; rps3_graph.recorder_node).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from rps3_msgs_py import contract as c
from rps3_graph.run import RunOptions, live_cueing, scenario_of

GRACE_SIGINT = 5.0
GRACE_SIGTERM = 3.0
# A node that outlived SIGINT and SIGTERM is stuck: SIGABRT makes its faulthandler (enabled by
# rps3_graph.process.run_nodes) write every thread's stack into its log before it dies, so the
# log says where it hung; SIGKILL follows for whatever still runs.
GRACE_SIGABRT = 1.0


class LaunchError(RuntimeError):
    """The graph could not be brought up or a node failed; the message names the node."""


def find_executable(spec: c.NodeSpec) -> list[str]:
    """``<prefix>/lib/<package>/<executable>`` as ros2 run finds it (AMENT_PREFIX_PATH), else the
    module run by this Python."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    for prefix in prefixes:
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", spec.package)
        exe = Path(prefix, "lib", spec.package, spec.executable)
        if marker.is_file() and exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", spec.module]


@dataclass
class Platform:
    namespace: str            # "" for the root namespace
    bag: Path


@dataclass
class ManagedProcess:
    name: str                 # the node's name, or the container's (its nodes joined by "+")
    namespace: str
    popen: subprocess.Popen
    log: Path
    nodes: tuple = ()         # the graph nodes this process runs
    follower: threading.Thread | None = None      # reads the log for status lines (_follow)
    args: list = field(default_factory=list)      # what was started, for a restart
    env: dict = field(default_factory=dict)
    restarts: int = 0
    started: float = field(default_factory=time.monotonic)
    up: bool = False          # it printed contract.Status.UP: every node it holds spins
    up_at: float | None = None
    connected: bool = False   # it printed contract.Status.CONNECTED: its nodes hear their inputs
    connected_at: float | None = None
    took: dict = field(default_factory=dict)      # node -> the newest episode it printed TOOK for
    connect_attempt: int = 1  # its starts so far without connecting (graph.yaml connect_attempts)
    _read: int = 0            # bytes of the log already looked at for those lines

    @property
    def label(self) -> str:
        return f"{self.namespace}/{self.name}" if self.namespace else self.name

    def read_status(self) -> None:
        """Take in the UP, CONNECTED and TOOK lines the process wrote since the last look."""
        try:
            with open(self.log, "rb") as log:
                log.seek(self._read)
                text = log.read()
        except OSError:
            return
        text = text[:text.rfind(b"\n") + 1]          # complete lines only
        self._read += len(text)
        for line in text.decode(errors="replace").splitlines():
            word = line.split(" ", 1)[0]
            if word == c.Status.UP and not self.up:
                self.up, self.up_at = True, time.monotonic()
            elif word == c.Status.CONNECTED and not self.connected:
                self.connected, self.connected_at = True, time.monotonic()
            elif word == c.Status.TOOK:
                words = line.split()
                if len(words) == 3 and words[2].lstrip("-").isdigit():
                    self.took[words[1]] = max(int(words[2]), self.took.get(words[1], -1))

    def check_up(self) -> bool:
        self.read_status()
        return self.up


def node_environment(log_dir: Path, extra_env: dict | None = None) -> dict:
    """The environment of a process of the graph: discovery on this host unless the caller said
    otherwise, the graph's transport (contract.use_graph_transport), its own ROS_LOG_DIR, unbuffered
    output, this installation on AMENT_PREFIX_PATH."""
    env = c.use_graph_transport(dict(os.environ))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"
    prefix = sys.prefix
    paths = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if prefix not in paths:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([prefix] + paths)
    env.update(extra_env or {})
    return env


class GraphLauncher:
    """Bring up one graph per platform, run the sequencer's protocol, shut everything down."""

    def __init__(self, options: RunOptions, controllers, run_dir: Path, platforms: list[Platform],
                 node_parameters: dict | None = None, progress=None, extra_env: dict | None = None,
                 graph_config=None):
        from .config.graph import load_graph_config
        self.options, self.controllers = options, list(controllers)
        self.graph_config = graph_config or load_graph_config()
        self.run_dir, self.platforms = Path(run_dir), platforms
        self.node_parameters = node_parameters or {}
        self.progress = progress or (lambda text: print(text, file=sys.stderr, flush=True))
        self.extra_env = extra_env or {}
        self.processes: list[ManagedProcess] = []
        self.done: set[str] = set()
        self.recorded: set[str] = set()
        # (namespace, episode, k, {label: (main thread, other threads) CPU s}) at each progress line
        self.cpu_marks: list[tuple[str, int, int, dict[str, tuple[float, float]]]] = []
        # (namespace, node, why) the sequencer named for a restart: LAGGING, DEAF
        self.lagging: list[tuple[str, str, str]] = []
        self.stalled: list[tuple[str, int, int, float]] = []    # (namespace, episode, k, s) it named
        self.announced: dict[str, tuple[int, float]] = {}       # namespace -> (episode, when announced)
        self._takeup_named: set[tuple[str, str, int, int]] = set()
        self._stop = threading.Event()

    # ---- start -------------------------------------------------------------------------------
    def parameters_file(self) -> Path:
        common = self.options.ros_parameters()
        sim = self.options.clock_mode == "lockstep"
        doc = {"/**": {"ros__parameters": dict(common)}}
        per_node = {
            c.PLANT_NODE.node_name: {"expected_subscribers": len(c.joint_states_subscribers(self.options.clock_mode))},
            c.SEQUENCER_NODE.node_name: {"controllers": self.controllers,
                                         "takeup_timeout": self.graph_config.takeup_timeout,
                                         "stall_timeout": self.graph_config.stall_timeout,
                                         "deaf_timeout": self.graph_config.deaf_timeout},
            c.RECORDER_NODE.node_name: {"middleware_niceness": self.graph_config.recorder_middleware_niceness},
        }
        process_niceness = {name: self.graph_config.niceness_of(members)
                            for members in self.graph_config.processes() for name in members}
        for spec in c.GRAPH_NODES:
            params = {"niceness": process_niceness[spec.node_name], **per_node.get(spec.node_name, {})}
            params.update(self.node_parameters.get(spec.node_name, {}))
            if sim and spec is not c.PLANT_NODE:
                params["use_sim_time"] = True
            if params:
                doc[f"/**/{spec.node_name}"] = {"ros__parameters": params}
        path = self.run_dir / "params.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return path

    def environment(self, log_dir: Path) -> dict:
        return node_environment(log_dir, self.extra_env)

    def start(self) -> None:
        from .bag import BagError
        for platform in self.platforms:
            # a recorder that finds its bag taken continues into the next segment (a restart after
            # a crash); at the start of a run a taken bag is a mistake: refuse it before any node runs
            if Path(platform.bag).exists():
                raise BagError(f"bag {platform.bag}: already exists (choose another name)")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(self.run_dir / "state", ignore_errors=True)    # an earlier run's estimates
        params = self.parameters_file()
        several = len(self.platforms) > 1
        for platform in self.platforms:
            log_dir = self.run_dir / "logs" / (platform.namespace or "root")
            log_dir.mkdir(parents=True, exist_ok=True)
            env = self.environment(log_dir)
            from .authentication import CommandKey
            key = CommandKey.create(self.command_key_file(platform)).path
            for members in self.graph_config.processes():
                name, args = process_command(members, live_cueing(scenario_of(self.options)))
                args += ["--ros-args", "--params-file", str(params)]
                if platform.namespace:
                    args += ["-r", f"__ns:=/{platform.namespace}"]
                if several or platform.namespace:
                    args += c.clock_remap(platform.namespace)
                if c.RECORDER_NODE.node_name in members:
                    args += ["-p", f"bag_path:={platform.bag}"]
                if c.ESTIMATOR_NODE.node_name in members:
                    args += ["-p", f"checkpoint_file:={self.checkpoint_file(platform)}"]
                if c.PLANT_NODE.node_name in members or c.CONTROLLER_NODE.node_name in members:
                    args += ["-p", f"command_key_file:={key}"]
                log = log_dir / f"{name}.log"
                self.processes.append(self._spawn(name, platform.namespace, args, env, log, members))
        self._write_processes()

    def command_key_file(self, platform: Platform) -> Path:
        """The key that seals the platform's valve commands (rps3.authentication), made when the
        run starts (mode 0600) and read by its plant and controller, a restarted one too."""
        return self.run_dir / "state" / (platform.namespace or "root") / "command.key"

    def checkpoint_file(self, platform: Platform) -> Path:
        """Where the platform's estimator keeps the estimate a restart resumes from (a file per run:
        the directory is cleared when the run starts)."""
        return self.run_dir / "state" / (platform.namespace or "root") / "estimator_checkpoint.json"

    def _write_processes(self) -> None:
        (self.run_dir / "processes.json").write_text(json.dumps(
            {p.label: p.popen.pid for p in self.processes}, indent=1))

    def _spawn(self, name, namespace, args, env, log: Path, nodes) -> ManagedProcess:
        # The node writes its log file itself, not a pipe to us: if this launcher dies, the node's
        # output still has somewhere to go while it notices and stops (contract.SUPERVISOR_PID_ENV).
        with open(log, "w") as handle:
            popen = subprocess.Popen(args, env={**env, c.SUPERVISOR_PID_ENV: str(os.getpid())},
                                     stdout=handle, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        proc = ManagedProcess(name, namespace, popen, log, tuple(nodes), args=list(args), env=dict(env))
        if {c.SEQUENCER_NODE.node_name, c.RECORDER_NODE.node_name} & set(nodes):
            proc.follower = threading.Thread(target=self._follow, args=(proc,), daemon=True)
            proc.follower.start()
        return proc

    # ---- faults ------------------------------------------------------------------------------
    def process(self, node_name: str, namespace: str = "") -> ManagedProcess:
        """The process that runs one node (its latest incarnation: the node's own, or the container
        that holds it); LaunchError names an unknown one."""
        for proc in self.processes:
            if node_name in proc.nodes and proc.namespace == namespace:
                return proc
        known = ", ".join(p.label for p in self.processes) or "none started"
        raise LaunchError(f"node {namespace + '/' if namespace else ''}{node_name}: not started "
                          f"by this launcher (known: {known})")

    def kill(self, node_name: str, namespace: str = "", timeout: float = 10.0) -> int:
        """SIGKILL the node's process group (no clean-up runs in it; a container dies with every
        node it holds), wait for it and return its exit code (-9; a node that had already exited
        keeps its own code)."""
        proc = self.process(node_name, namespace)
        _signal_group(proc, signal.SIGKILL)
        try:
            return proc.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise LaunchError(f"node {proc.label} (pid {proc.popen.pid}) still running "
                              f"{timeout:g} s after SIGKILL") from None

    def restart(self, node_name: str, namespace: str = "") -> ManagedProcess:
        """Start a dead node again: same executable, arguments and environment, a new log file
        (``<node>.restart<n>.log``). Replaces the entry in :attr:`processes` (shutdown stops the new
        process) and returns it. A node still running is refused (kill it first)."""
        old = self.process(node_name, namespace)
        if old.popen.poll() is None:
            raise LaunchError(f"node {old.label} (pid {old.popen.pid}) is still running: kill it "
                              f"before restarting it")
        restarts = old.restarts + 1
        log = old.log.with_name(f"{old.name}.restart{restarts}.log")
        new = self._spawn(old.name, old.namespace, old.args, old.env, log, old.nodes)
        new.restarts = restarts
        self.processes[self.processes.index(old)] = new
        self._write_processes()
        return new

    def _follow(self, proc: ManagedProcess) -> None:
        """Follow a node's log as it grows; act on the sequencer's and recorder's status lines."""
        for line in _follow_lines(proc.log, proc.popen):
            words = line.split()
            word = words[0] if words else ""
            if c.SEQUENCER_NODE.node_name in proc.nodes and word in c.Status.SEQUENCER:
                self._sequencer_line(proc, words)
            elif c.RECORDER_NODE.node_name in proc.nodes and word == c.Status.RECORDED:
                self.recorded.add(proc.namespace)

    def _sequencer_line(self, proc: ManagedProcess, words: list[str]) -> None:
        where = f"[{proc.namespace}] " if proc.namespace else ""
        if words[0] == c.Status.PROGRESS:
            episode, k, n = int(words[1]), int(words[2]), int(words[3])
            self.cpu_marks.append((proc.namespace, episode, k, self.thread_cpu_seconds()))
            self.progress(f"{where}episode {episode}: {100.0 * (k + 1) / n:5.1f} % ({(k + 1) / 1000:.1f} s simulated)")
        elif words[0] == c.Status.EPISODE:
            self.announced[proc.namespace] = (int(words[1]), time.monotonic())
            self.progress(f"{where}episode {words[1]}: {words[2]} with {words[3]} ({int(words[4]) / 1000:.1f} s)")
        elif words[0] == c.Status.IDENTIFIED:
            self.progress(f"{where}identification solved; switching to the tracking episode")
        elif words[0] == c.Status.DONE:
            self.done.add(proc.namespace)
        elif words[0] == c.Status.LAGGING:                                    # supervise() acts on it
            self.lagging.append((proc.namespace, words[1],
                                 f"{words[1]} did not take up episode {words[2]} within takeup_timeout"))
        elif words[0] == c.Status.DEAF:
            self.lagging.append((proc.namespace, words[1],
                                 f"{words[2]} stopped receiving {words[3]} (the lockstep loop stood still)"))
        elif words[0] == c.Status.STALLED:
            self.stalled.append((proc.namespace, int(words[1]), int(words[2]), float(words[3])))

    # ---- supervise ---------------------------------------------------------------------------
    def supervise(self) -> None:
        """One look at every process's start-up and at the sequencer's word on the nodes:
        :meth:`check_started`, :meth:`check_connected`, :meth:`check_lagging`, and a lockstep loop
        the sequencer named as stalled (contract.Status.STALLED) ends the run with every process's
        last lines. :meth:`wait` does it all along; a caller that drives the run itself calls it
        while it waits."""
        self.check_started()
        self.check_connected()
        self.check_taken_up()
        self.check_lagging()
        if self.stalled:
            namespace, episode, k, seconds = self.stalled[0]
            where = f"platform {namespace}" if namespace else "the platform"
            tails = "".join(f"\n {proc.label} ({proc.log}):{_tail(proc.log, 4)}" for proc in self.processes)
            raise LaunchError(f"the lockstep loop of {where} stood at sample {k} of episode {episode} for "
                              f"{seconds:g} s (graph.yaml stall_timeout){tails}")

    def check_connected(self) -> None:
        """A running process that came up but has not said it is connected (contract.Status.CONNECTED:
        every input of each of its nodes has a publisher) within graph.yaml's ``connect_timeout``
        is stopped and started again; after ``connect_attempts`` starts, LaunchError names it and
        the topics it still had no publisher on. The sequencer starts a run only once every node
        of its platform is connected, so such a restart comes before the run (or replaces a node
        restarted after a fault, which rejoins the loop as any restarted node does)."""
        limit, attempts = self.graph_config.connect_timeout, self.graph_config.connect_attempts
        for proc in list(self.processes):
            if proc.popen.poll() is not None or not proc.check_up() or proc.connected:
                continue
            waited = time.monotonic() - proc.up_at
            if waited <= limit:
                continue
            lacking = _waiting_for(proc.log)
            if proc.connect_attempt >= attempts:
                raise LaunchError(f"node {proc.label} (pid {proc.popen.pid}) not connected {limit:g} s after "
                                  f"it came up, in {attempts} starts (connect_timeout, connect_attempts): "
                                  f"{lacking} (log: {proc.log}){_tail(proc.log)}")
            self._start_again(proc, f"{proc.label}: not connected {waited:.0f} s after it came up ({lacking})")

    def check_taken_up(self) -> None:
        """A connected process holding a follower of episodes (contract.EPISODE_FOLLOWERS) that
        has not printed contract.Status.TOOK for its platform's current episode ``takeup_timeout``
        after the announcement, or after it connected if later, is named for a restart as the
        sequencer names one (LAGGING): from its own stdout, so a node whose middleware went mute
        after a restart (the sequencer then hears nothing from it) is restarted too."""
        limit = self.graph_config.takeup_timeout
        followers = {s.node_name for s in c.EPISODE_FOLLOWERS}
        now = time.monotonic()
        for proc in self.processes:
            announced = self.announced.get(proc.namespace)
            if announced is None or proc.popen.poll() is not None or not proc.connected:
                continue
            index, at = announced
            proc.read_status()
            for node in followers & set(proc.nodes):
                named = (proc.namespace, node, index, proc.popen.pid)
                if proc.took.get(node, -1) >= index or now - max(at, proc.connected_at) <= limit \
                        or named in self._takeup_named:
                    continue
                self._takeup_named.add(named)
                self.lagging.append((proc.namespace, node, f"{node} printed no {c.Status.TOOK} for episode "
                                                           f"{index} within takeup_timeout"))

    def check_lagging(self) -> None:
        """A node the sequencer named for a restart - not taking up an announced episode
        (takeup_timeout, contract.Status.LAGGING), or, in a lockstep loop that stood still, a
        reader that stopped receiving a stream, or its writer (contract.Status.DEAF) - is restarted
        as one that does not connect (the same budget, ``connect_attempts``); a restarted node
        takes the episode up from the latched announcement and rejoins the loop. One that shares
        the sequencer's process cannot be restarted without restarting the protocol: LaunchError
        names it."""
        attempts = self.graph_config.connect_attempts
        while self.lagging:
            namespace, node, why = self.lagging.pop(0)
            proc = self.process(node, namespace)
            if proc.popen.poll() is not None:
                continue                      # dead: wait() judges it (or a test restarts it)
            what = f"{proc.label}: {why}"
            if c.SEQUENCER_NODE.node_name in proc.nodes or proc.connect_attempt >= attempts:
                why = ("it shares the sequencer's process" if c.SEQUENCER_NODE.node_name in proc.nodes
                       else f"{attempts} starts (connect_attempts)")
                raise LaunchError(f"{what}; not restarted: {why} (log: {proc.log}){_tail(proc.log)}")
            self._start_again(proc, what)

    def _start_again(self, proc: ManagedProcess, reason: str) -> None:
        """Stop a running process and start it again, one more of its connect_attempts."""
        self.progress(f"{reason}: restarting it (start {proc.connect_attempt + 1} of at most "
                      f"{self.graph_config.connect_attempts})")
        _stop_all([proc])
        self.restart(proc.nodes[0], proc.namespace).connect_attempt = proc.connect_attempt + 1

    def check_started(self) -> None:
        """LaunchError naming a running process that has not said it is up (contract.Status.UP)
        within graph.yaml's ``startup_timeout`` of its start or restart: a node that hangs while
        it starts (a middleware participant that never comes up) ends the run with its name."""
        limit = self.graph_config.startup_timeout
        for proc in self.processes:
            if proc.popen.poll() is None and not proc.check_up() and time.monotonic() - proc.started > limit:
                raise LaunchError(f"node {proc.label} (pid {proc.popen.pid}) not up within {limit:g} s of "
                                  f"its start (startup_timeout; log: {proc.log}){_tail(proc.log)}")

    def wait(self, timeout: float | None = None) -> None:
        """Until every platform's sequencer is done; raises LaunchError when a node dies first or
        does not come up or connect in time (:meth:`supervise`)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        wanted = {p.namespace for p in self.platforms}
        while True:
            self.supervise()
            for proc in self.processes:
                code = proc.popen.poll()
                if code is None:
                    continue
                if proc.follower is not None:
                    proc.follower.join(timeout=5.0)   # its last status lines (DONE) read first
                if proc.nodes == (c.SEQUENCER_NODE.node_name,) and proc.namespace in self.done and code == 0:
                    continue
                raise LaunchError(f"node {proc.label} exited with code {code} before the run ended "
                                  f"(log: {proc.log}){_tail(proc.log)}")
            if self.done >= wanted:
                return
            if deadline is not None and time.monotonic() > deadline:
                # A stalled lockstep loop shows in which node stopped logging first.
                tails = "".join(f"\n {proc.label} ({proc.log}):{_tail(proc.log, 4)}"
                                for proc in self.processes)
                raise LaunchError(f"the run did not finish within {timeout:g} s "
                                  f"(done: {sorted(self.done)}){tails}")
            time.sleep(0.05)

    def wait_recorded(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        wanted = {p.namespace for p in self.platforms}
        while not self.recorded >= wanted and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)      # the last samples of the other streams were sent before the last command

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system) each node has used so far (Linux /proc; {} elsewhere)."""
        out = {}
        for proc in self.processes:
            used = _stat_cpu_seconds(Path(f"/proc/{proc.popen.pid}/stat"))
            if used is not None:
                out[proc.label] = used
        return out

    def thread_cpu_seconds(self) -> dict[str, tuple[float, float]]:
        """{label: (CPU s of the node's main thread, which runs its Python and rclpy calls; CPU s
        of all its other threads, the middleware's, ended ones included)} (Linux /proc)."""
        out = {}
        for proc in self.processes:
            pid = proc.popen.pid
            total = _stat_cpu_seconds(Path(f"/proc/{pid}/stat"))
            main = _stat_cpu_seconds(Path(f"/proc/{pid}/task/{pid}/stat"))
            if total is not None and main is not None:
                out[proc.label] = (main, max(total - main, 0.0))
        return out

    # ---- stop --------------------------------------------------------------------------------
    def shutdown(self) -> dict[str, int]:
        """Stop every process at once; returns {label: exit code}. Nothing recorded is lost: the
        plant stops publishing within a tenth of a second, and the recorder writes what is still
        queued for it until its 1 kHz streams fall idle before it closes its bag
        (rps3_graph.recorder_node)."""
        return _stop_all(self.processes)


def process_command(members: tuple[str, ...], live_cueing: bool = False) -> tuple[str, list[str]]:
    """(process name, command) of a process running ``members``: a lone node's own executable, or
    the container executable with its node list (the container is named by its nodes, or
    "container" when it holds the whole graph). ``live_cueing``: the trajectory node's place is the
    cueing node's (live telemetry)."""
    if len(members) == 1:
        spec = c.node_spec(members[0])
        if live_cueing and spec is c.TRAJECTORY_NODE:
            spec = c.CUEING_NODE
        return spec.node_name, find_executable(spec)
    if live_cueing and c.TRAJECTORY_NODE.node_name in members:
        raise LaunchError("live telemetry (cueing udp:PORT) runs the cueing node in the trajectory "
                          "node's place, in a process of its own: --layout separate")
    whole = set(members) == {spec.node_name for spec in c.GRAPH_NODES}
    name = "container" if whole else "+".join(members)
    return name, find_executable(c.CONTAINER) + ["--nodes", ",".join(members)]


def _stat_cpu_seconds(stat: Path) -> float | None:
    """user + system CPU s from a /proc stat file (None once the process or thread is gone)."""
    try:
        fields = stat.read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _signal_group(proc: ManagedProcess, sig) -> None:
    try:
        os.killpg(proc.popen.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _stop_all(procs: list[ManagedProcess]) -> dict[str, int]:
    alive = [p for p in procs if p.popen.poll() is None]
    for sig, grace in ((signal.SIGINT, GRACE_SIGINT), (signal.SIGTERM, GRACE_SIGTERM),
                       (signal.SIGABRT, GRACE_SIGABRT), (signal.SIGKILL, 2.0)):
        for p in alive:
            if sig == signal.SIGABRT:
                print(f"rps3 launch: {p.label} did not stop on SIGINT and SIGTERM; its stacks go to "
                      f"{p.log}", file=sys.stderr, flush=True)
            _signal_group(p, sig)
        deadline = time.monotonic() + grace
        while alive and time.monotonic() < deadline:
            alive = [p for p in alive if p.popen.poll() is None]
            time.sleep(0.02)
        if not alive:
            break
    for p in procs:
        _signal_group(p, signal.SIGKILL)   # whatever a node left behind in its group
    return {p.label: p.popen.wait() for p in procs}


def _follow_lines(path: Path, popen: subprocess.Popen, poll: float = 0.05):
    """The complete lines of a file another process is writing, as they come, until that process
    has exited and everything it wrote has been read."""
    pending = ""
    with open(path, errors="replace") as log:
        while True:
            exited = popen.poll() is not None          # before the read: nothing written after it
            chunk = log.read()
            if chunk:
                pending += chunk
                *lines, pending = pending.split("\n")
                yield from lines
            elif exited:
                if pending:
                    yield pending
                return
            else:
                time.sleep(poll)


def _waiting_for(log: Path) -> str:
    """What a process that is not connected last said it lacks, from its log."""
    try:
        lines = [line for line in log.read_text(errors="replace").splitlines() if c.WAITING_FOR_PUBLISHERS in line]
    except OSError:
        lines = []
    return ("no publisher on " + lines[-1].split(c.WAITING_FOR_PUBLISHERS, 1)[1]) if lines else "it did not say on what"


def _tail(path: Path, lines: int = 12) -> str:
    try:
        text = path.read_text().splitlines()[-lines:]
    except OSError:
        return ""
    return "\n  " + "\n  ".join(text) if text else ""


def run_graph(options: RunOptions, controllers, run_dir: Path, platforms: list[Platform],
              timeout: float | None = None, node_parameters: dict | None = None, progress=None,
              graph_config=None, extra_env: dict | None = None) -> dict:
    """Start, supervise and stop the graph; Ctrl-C and SIGTERM end it cleanly. Returns exit codes."""
    from rps3_graph.recorder_node import MIN_FREE_MB

    from .bag_repair import check_writable
    for platform in platforms:     # a full disk or an unwritable directory: say so before any node starts
        check_writable(platform.bag, int(MIN_FREE_MB * 1e6))
    launcher = GraphLauncher(options, controllers, run_dir, platforms, node_parameters, progress,
                             extra_env=extra_env, graph_config=graph_config)
    previous = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    failure = None
    cpu = {}
    started = time.monotonic()
    try:
        launcher.start()
        launcher.wait(timeout)
        launcher.wait_recorded()
        cpu = launcher.cpu_seconds()
    except KeyboardInterrupt:
        failure = KeyboardInterrupt()
    except LaunchError as exc:
        failure = exc
    finally:
        codes = launcher.shutdown()
        signal.signal(signal.SIGTERM, previous)
    if failure is not None:
        raise failure
    bad = {k: v for k, v in codes.items() if v not in (0, -signal.SIGINT)}
    return {"codes": codes, "failed": bad, "cpu_seconds": cpu, "cpu_marks": launcher.cpu_marks,
            "wall_seconds": time.monotonic() - started}
