from glob import glob

from setuptools import find_packages, setup

package_name = "sinus_fdi_observer"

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
    description=(
        "Identification (ARX, ARX-Laguerre, fuzzy ARX-Laguerre), fault observers, "
        "residuals, thresholds, detection and identification, and the diagnosis node."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "diagnosis_node = sinus_fdi_observer.diagnosis_node:main",
            "identify = sinus_fdi_observer.identify:main",
        ],
    },
)
