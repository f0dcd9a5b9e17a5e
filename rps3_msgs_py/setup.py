"""ament_python package rps3_msgs_py (pip-installable; `pip install --no-deps --no-build-isolation .`).

The ament index marker and package.xml are data_files, so a non-editable install puts them where
Jazzy's ament index looks (AMENT_PREFIX_PATH).
"""
from setuptools import setup

package_name = "rps3_msgs_py"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    package_data={package_name: ["loopback_transport.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="rps3",
    maintainer_email="rps3@example.invalid",
    description="The rps3 graph contract: topics, types, QoS, converters, the transport profile",
    license="Apache-2.0",
)
