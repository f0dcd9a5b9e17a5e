"""ament_python package rps3_graph (pip-installable; `pip install --no-deps --no-build-isolation .`).

The ament index marker, package.xml and the lib/rps3_graph/<exe> launchers are data_files, so a
non-editable install puts them where a Jazzy `ros2 run rps3_graph <exe>` looks (AMENT_PREFIX_PATH).
"""
from setuptools import setup

package_name = "rps3_graph"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
        ("lib/" + package_name, ["bin/recorder", "bin/container"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rps3",
    maintainer_email="rps3@example.invalid",
    description="The rps3 graph's plumbing: the node base, the node process, the run configuration, "
                "the container and the MCAP bag recorder",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rps3-recorder = rps3_graph.recorder_node:main",
            "rps3-container = rps3_graph.container:main",
        ],
    },
)
