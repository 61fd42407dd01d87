from glob import glob

from setuptools import find_packages, setup

package_name = "sinus_robot_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/config/scenarios", glob("config/scenarios/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Sinus teleoperation maintainers",
    maintainer_email="maintainers@sinus-teleop.org",
    description="Simulated slave plant of the continuum sinus robot: dynamics (eq. 3), D-H kinematics (Table 2), the plant node, the fault-injecting sensor bridge and the fault scenario catalogue.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant_node = sinus_robot_sim.plant_node:main",
            "bridge_node = sinus_robot_sim.bridge_node:main",
        ],
    },
)
