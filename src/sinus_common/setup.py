"""The package's metadata, data files and executables are in setup.cfg."""

from setuptools import setup

setup()
