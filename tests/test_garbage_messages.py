"""No node dies from a message: a latched or status message that does not parse (malformed JSON,
a wrong schema or types, a well-formed episode of another configuration) is refused, counted on
/diagnostics (``rejected_messages``), and the node goes on with the episode in force. In process:
each node's own subscription callbacks are fed what a hostile or buggy process could publish."""
import json

import pytest

rclpy = pytest.importorskip("rclpy")
from std_msgs.msg import String  # noqa: E402

from rps3_msgs_py import contract as c  # noqa: E402
from rps3_graph.run import RunOptions, episodes, scenario_of, settings_of  # noqa: E402

SECONDS = 1.0
NODES = {
    "controller": ("rps3_controller.controller_node", "ControllerNode"),
    "estimator": ("rps3_controller.estimator_node", "EstimatorNode"),
    "trajectory": ("rps3_controller.trajectory_node", "TrajectoryNode"),
    "identification": ("rps3_identification.identification_node", "IdentificationNode"),
    "plant": ("rps3_plant.plant_node", "PlantNode"),
}


def _garbage(episode: c.Episode, name: str) -> list[str]:
    good = json.loads(episode.to_json())
    foreign = dict(good, index=good["index"] + 5, samples=good["samples"] + 777)   # another plan
    if name == "identification":                   # it follows the plan of identification episodes
        foreign["phase"] = "identification"
    out = ["{not json", "[1, 2, 3]", json.dumps({"index": "zero"}), json.dumps(dict(good, phase="dance")), ""]
    if name == "plant":      # the load is the plant's to know; the plan is not (authentication is)
        out.append(json.dumps(dict(good, load="an elephant", index=good["index"] + 3)))
    else:
        out.append(json.dumps(foreign))
    return out


@pytest.mark.parametrize("name", list(NODES))
def test_garbage_on_the_episode_topic_is_refused_and_the_node_keeps_its_episode(name):
    import importlib
    rclpy.init(args=["--ros-args", "-p", f"duration:={SECONDS}", "-p", "bag_path:=/nonexistent"])
    try:
        module, cls = NODES[name]
        node = getattr(importlib.import_module(module), cls)()
        options = RunOptions(duration=SECONDS)
        episode = episodes(scenario_of(options), settings_of(options), ["PID"])[0]
        deliver = next(s for s in node.subscriptions
                       if s.topic_name == node.resolve_topic_name(c.EPISODE.name)).callback
        deliver(String(data=episode.to_json()))
        before = node.rejected
        for text in _garbage(episode, name):
            deliver(String(data=text))              # must not raise
        assert node.rejected - before >= 5, (name, node.rejected - before)
        in_force = node.announced if name == "identification" else node.episode
        assert in_force == episode, "the episode in force changed"
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
