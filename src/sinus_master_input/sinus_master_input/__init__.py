"""Master console: scripted surgeon trajectories, joystick input and teleoperation processing."""
