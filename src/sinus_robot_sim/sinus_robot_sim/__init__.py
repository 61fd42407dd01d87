"""Simulated slave plant of the continuum sinus robot.

Dynamics, kinematics, the plant and bridge nodes, and the graph's shared contract.
"""
