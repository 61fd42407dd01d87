"""Fault detection, estimation and identification for the sinus slave.

The paper's sections 2.2, 3.1 and 3.2: identification, observers, diagnosis.
"""
