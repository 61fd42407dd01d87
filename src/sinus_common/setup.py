from setuptools import find_packages, setup

package_name = "sinus_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Sinus teleoperation maintainers",
    maintainer_email="maintainers@sinus-teleop.org",
    description="What every node and tool of the sinus workspace shares: the topic contract, QoS, joints, conversions, input gates, watchdogs and intruder guards, parameter structs, the node base, isolated domains and the test fixtures.",
    license="Apache-2.0",
)
