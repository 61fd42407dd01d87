from glob import glob

from setuptools import find_packages, setup

package_name = "sinus_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.xml")),
        ("share/" + package_name + "/config/foxglove", glob("config/foxglove/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Sinus teleoperation maintainers",
    maintainer_email="maintainers@sinus-teleop.org",
    description="Launch-free orchestration, MCAP recorder, run summaries and the demo of the sinus teleoperation workspace.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder = sinus_bringup.record.recorder:main",
            "scenario = sinus_bringup.scenario:main",
            "demo = sinus_bringup.demo:main",
            "reanalyze = sinus_bringup.reanalyze:main",
            "report = sinus_bringup.report:main",
            "play = sinus_bringup.play:main",
            "injector = sinus_bringup.run.injector:main",
        ],
    },
)
