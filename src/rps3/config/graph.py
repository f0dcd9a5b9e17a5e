"""Configuration of the graph's processes (``graph.yaml``): which nodes share a process, and the
nice value of each process."""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

from .schema import load_config, quantity

DEFAULT_GRAPH_YAML = Path(__file__).with_name("graph.yaml")


def _niceness(doc: str):
    return quantity(unit="1", lo=-20, hi=19, doc=doc)


@dataclass(frozen=True)
class NicenessConfig:
    """Nice value (-20 first .. 19 last; 0 = default) of each node process (rps3.scheduling).

    Attributes
    ----------
    plant : int
        samples and applies valve commands (the driver seam) ([-20, 19]).
    controller : int
        closes the loop ([-20, 19]).
    estimator : int
        online RLS, one sample behind the controller ([-20, 19]).
    trajectory : int
        desired samples, ahead of the loop ([-20, 19]).
    recorder : int
        keeps up with every stream, on no deadline ([-20, 19]).
    identification : int
        collects and solves once ([-20, 19]).
    sequencer : int
        paces episodes at ~10 Hz ([-20, 19]).
    """
    plant: int = _niceness("samples and applies valve commands (the driver seam)")
    controller: int = _niceness("closes the loop")
    estimator: int = _niceness("online RLS, one sample behind the controller")
    trajectory: int = _niceness("desired samples, ahead of the loop")
    recorder: int = _niceness("keeps up with every stream, on no deadline")
    identification: int = _niceness("collects and solves once")
    sequencer: int = _niceness("paces episodes at ~10 Hz")

    def of(self, node_name: str) -> int:
        """The nice value of one node.

        Parameters
        ----------
        node_name : str
            A graph node's name (``plant``, ``controller``, ...).

        Returns
        -------
        int
            Its nice value; 0 for a name not in the table.
        """
        return int(getattr(self, node_name, 0))


NODE_NAMES = tuple(f.name for f in fields(NicenessConfig))     # every node of the graph


@dataclass(frozen=True)
class GraphConfig:
    """How the launcher runs the node processes of one platform (graph.yaml).

    Attributes
    ----------
    niceness : NicenessConfig
        graph.yaml ``niceness``: each node's nice value.
    containers : tuple of tuple of str
        Node names per container process; a node not listed runs in a process of its own.
    recorder_middleware_niceness : int
        nice value of the recorder's receive threads ([-20, 19]).
    startup_timeout : float
        start of a node process -> all its nodes spinning (s; [1, 3600]).
    connect_timeout : float
        node process up -> every input of its nodes has a publisher (s; [1, 3600]).
    connect_attempts : int
        starts of a process that does not connect, the first included ([1, 10]).
    takeup_timeout : float
        episode announced -> every follower has taken it up (s; [1, 3600]).
    stall_timeout : float
        lockstep episode standing at one sample -> the run ends (s; [1, 3600]).
    deaf_timeout : float
        lockstep episode standing at one sample -> a deaf reader is restarted (s; [1, 3600]).
    """
    niceness: NicenessConfig
    # Nodes that share one process (a container, rps3_graph.container), per platform; every
    # node not listed runs in a process of its own. Default: none shared.
    containers: tuple[tuple[str, ...], ...] = ()
    # Nice value of the recorder's middleware (receive) threads; its Python thread has
    # niceness.recorder (graph.yaml says why and what it was measured with).
    recorder_middleware_niceness: int = quantity(-10, unit="1", lo=-20, hi=19,
                                                 doc="nice value of the recorder's receive threads")
    # How long a node process may take from its start (or restart) to spinning every node it
    # holds; the launcher ends the run naming a process that is not up by then.
    startup_timeout: float = quantity(60.0, unit="s", lo=1.0, hi=3600.0,
                                      doc="start of a node process -> all its nodes spinning")
    # How long a process that is up may take until every node in it has the publishers of all its
    # inputs (contract.Status.CONNECTED); the launcher restarts one that has not, at most
    # connect_attempts - 1 times, then ends the run naming it and what it lacks.
    connect_timeout: float = quantity(30.0, unit="s", lo=1.0, hi=3600.0,
                                      doc="node process up -> every input of its nodes has a publisher")
    connect_attempts: int = quantity(3, unit="1", lo=1, hi=10,
                                     doc="starts of a process that does not connect, the first included")
    # How long after an episode's announcement every node that follows episodes may take to take
    # it up (the sequencer's parameter; a node that has not is restarted, within connect_attempts).
    takeup_timeout: float = quantity(30.0, unit="s", lo=1.0, hi=3600.0,
                                     doc="episode announced -> every follower has taken it up")
    # Lockstep: how long a running episode may stand at one sample before the sequencer names the
    # stall and the launcher ends the run (the sequencer's parameter).
    stall_timeout: float = quantity(120.0, unit="s", lo=1.0, hi=3600.0,
                                    doc="lockstep episode standing at one sample -> the run ends")
    # Lockstep: how long a running episode may stand at one sample before the sequencer looks for
    # a node that stopped receiving a stream its writer sent (DEAF: the launcher restarts it).
    deaf_timeout: float = quantity(20.0, unit="s", lo=1.0, hi=3600.0,
                                   doc="lockstep episode standing at one sample -> a deaf reader is restarted")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ValueError
            For an empty container, an unknown node name or a node in two containers.
        """
        seen: set[str] = set()
        for i, members in enumerate(self.containers):
            if not members:
                raise ValueError(f"{where}.containers[{i}]: empty (name the nodes it holds)")
            for name in members:
                if name not in NODE_NAMES:
                    raise ValueError(f"{where}.containers[{i}]: {name!r} is not a node of the graph "
                                     f"(known: {', '.join(NODE_NAMES)})")
                if name in seen:
                    raise ValueError(f"{where}.containers[{i}]: {name!r} is in two containers")
                seen.add(name)

    def processes(self) -> list[tuple[str, ...]]:
        """The node names of each process, in the graph's order (a lone node is a process of one)."""
        grouped = [tuple(sorted(m, key=NODE_NAMES.index)) for m in self.containers]
        alone = [(name,) for name in NODE_NAMES if not any(name in m for m in grouped)]
        return sorted(grouped + alone, key=lambda m: NODE_NAMES.index(m[0]))

    def niceness_of(self, members: tuple[str, ...]) -> int:
        """A process's nice value: its most urgent node's (the lowest value).

        Parameters
        ----------
        members : tuple of str
            The node names of one process.

        Returns
        -------
        int
            The lowest nice value among them.
        """
        return min(self.niceness.of(name) for name in members)

    def composed(self) -> "GraphConfig":
        """The same configuration with every node of a platform in one container."""
        return replace(self, containers=(NODE_NAMES,))

    def with_layout(self, layout: str) -> "GraphConfig":
        """The same nice values with the processes of a named layout (:data:`LAYOUTS`).

        Parameters
        ----------
        layout : str
            ``separate``, ``composed`` or ``plant-apart``.

        Returns
        -------
        GraphConfig
            The changed copy.

        Raises
        ------
        ValueError
            For an unknown layout.
        """
        if layout not in LAYOUTS:
            raise ValueError(f"layout {layout!r}: must be one of {', '.join(LAYOUTS)}")
        return replace(self, containers=LAYOUTS[layout])


# Named process layouts (``rps3 launch --layout``, ``rps3 bench graph --layouts``):
LAYOUTS = {
    # every node its own process: the contract; a crash takes one node
    "separate": (),
    # every node in one container: the fastest lockstep simulation
    "composed": (NODE_NAMES,),
    # the plant (or hardware driver) alone, the rest in one container: the driver's 1 kHz loop
    # keeps its process's interpreter to itself, and its watchdog outlives a crash of the rest
    "plant-apart": (tuple(name for name in NODE_NAMES if name != "plant"),),
}


def load_graph_config(path: str | Path | None = None, overrides: dict | None = None) -> GraphConfig:
    """Read and validate ``graph.yaml`` (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A YAML file in the same format.
    overrides : dict, optional
        A nested mapping merged over the file.

    Returns
    -------
    GraphConfig
        The validated configuration.
    """
    return load_config(GraphConfig, DEFAULT_GRAPH_YAML, path, overrides)
