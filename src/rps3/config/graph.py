"""Configuration of the graph's processes (``graph.yaml``): SCHED_FIFO priority per node."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import load_config, quantity

DEFAULT_GRAPH_YAML = Path(__file__).with_name("graph.yaml")


def _priority(doc: str):
    return quantity(unit="1", lo=0, hi=98, doc=doc)


@dataclass(frozen=True)
class PriorityConfig:
    """SCHED_FIFO priority (1-98) of each node process; 0 = default time-sharing (rps3.scheduling)."""
    plant: int = _priority("samples and applies valve commands (the driver seam)")
    controller: int = _priority("closes the loop")
    estimator: int = _priority("online RLS, one sample behind the controller")
    trajectory: int = _priority("desired samples, ahead of the loop")
    recorder: int = _priority("keeps up with every stream, on no deadline")
    identification: int = _priority("collects and solves once")
    sequencer: int = _priority("paces episodes at ~10 Hz")

    def of(self, node_name: str) -> int:
        return int(getattr(self, node_name, 0))


@dataclass(frozen=True)
class GraphConfig:
    realtime_priority: PriorityConfig


def load_graph_config(path: str | Path | None = None, overrides: dict | None = None) -> GraphConfig:
    """Read and validate ``graph.yaml`` (the packaged default when ``path`` is None)."""
    return load_config(GraphConfig, DEFAULT_GRAPH_YAML, path, overrides)
