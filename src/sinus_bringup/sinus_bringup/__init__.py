"""Orchestration, recording and run summaries for the sinus teleoperation workspace."""
