"""ament_python package rps3_controller (pip-installable; `pip install --no-deps --no-build-isolation .`).

The ament index marker, package.xml and the lib/rps3_controller/<exe> launchers are data_files, so a
non-editable install puts them where a Jazzy `ros2 run rps3_controller <exe>` looks (AMENT_PREFIX_PATH).
"""
from setuptools import setup

package_name = "rps3_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
        ("lib/" + package_name, ["bin/trajectory", "bin/estimator", "bin/controller", "bin/sequencer",
                                  "bin/cueing"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rps3",
    maintainer_email="rps3@example.invalid",
    description="Trajectory, online estimator, controller (PID/SMC/ARC/ARCPI) and experiment sequencer nodes",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rps3-trajectory = rps3_controller.trajectory_node:main",
            "rps3-estimator = rps3_controller.estimator_node:main",
            "rps3-controller = rps3_controller.controller_node:main",
            "rps3-sequencer = rps3_controller.sequencer_node:main",
            "rps3-cueing = rps3_controller.cueing_node:main",
        ],
    },
)
