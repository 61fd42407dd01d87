from glob import glob

from setuptools import find_packages, setup

package_name = "sinus_master_input"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Sinus teleoperation maintainers",
    maintainer_email="maintainers@sinus-teleop.org",
    description="Master console: scripted surgeon trajectories, sensor_msgs/Joy input and teleoperation processing (scaling, clutch, operator presence, tremor filter, limits).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "master_node = sinus_master_input.master_node:main",
        ],
    },
)
