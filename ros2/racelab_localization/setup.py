"""The ament_python package of the particle_filter node: launch files, params and the ``particle_filter`` entry point.

The node's code is not here: it is ``localization.ros`` of the racelab distribution, installed into ROS's Python
with pip (see README.md, "Deploy on the car"). This package makes it a ROS package: ``ros2 run`` and
``ros2 launch`` find it through the ament index.
"""

from glob import glob

from setuptools import setup

PACKAGE = "racelab_localization"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="racelab maintainers",
    maintainer_email="racelab@example.com",
    description="The particle_filter node (Monte Carlo Localization) as a ROS 2 package",
    license="MIT",
    entry_points={"console_scripts": ["particle_filter = localization.ros:main"]},
)
