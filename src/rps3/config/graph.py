"""Configuration of the graph's processes (``graph.yaml``): the nice value of each node's process."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import load_config, quantity

DEFAULT_GRAPH_YAML = Path(__file__).with_name("graph.yaml")


def _niceness(doc: str):
    return quantity(unit="1", lo=-20, hi=19, doc=doc)


@dataclass(frozen=True)
class NicenessConfig:
    """Nice value (-20 first .. 19 last; 0 = default) of each node process (rps3.scheduling)."""
    plant: int = _niceness("samples and applies valve commands (the driver seam)")
    controller: int = _niceness("closes the loop")
    estimator: int = _niceness("online RLS, one sample behind the controller")
    trajectory: int = _niceness("desired samples, ahead of the loop")
    recorder: int = _niceness("keeps up with every stream, on no deadline")
    identification: int = _niceness("collects and solves once")
    sequencer: int = _niceness("paces episodes at ~10 Hz")

    def of(self, node_name: str) -> int:
        return int(getattr(self, node_name, 0))


@dataclass(frozen=True)
class GraphConfig:
    niceness: NicenessConfig


def load_graph_config(path: str | Path | None = None, overrides: dict | None = None) -> GraphConfig:
    """Read and validate ``graph.yaml`` (the packaged default when ``path`` is None)."""
    return load_config(GraphConfig, DEFAULT_GRAPH_YAML, path, overrides)
