from glob import glob

from setuptools import find_packages, setup

package_name = "sinus_ftc_controller"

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
    description="Control laws of the slave manipulator (FLC, eq. 33) and the controller node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller_node = sinus_ftc_controller.controller_node:main",
        ],
    },
)
