"""ament_python package rps3_plant (pip-installable; `pip install --no-deps --no-build-isolation .`).

The ament index marker, package.xml and the lib/rps3_plant/<exe> launchers are data_files, so a
non-editable install puts them where a Jazzy `ros2 run rps3_plant <exe>` looks (AMENT_PREFIX_PATH).
"""
from setuptools import setup

package_name = "rps3_plant"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
        ("lib/" + package_name, ["bin/plant", "bin/estop"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="rps3",
    maintainer_email="rps3@example.invalid",
    description="Simulated pneumatic 3-RPS platform node (lockstep and real-time clocks); the hardware-driver seam",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rps3-plant = rps3_plant.plant_node:main",
            "rps3-estop = rps3_plant.estop:main",
        ],
    },
)
