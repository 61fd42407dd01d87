"""Control laws of the slave (FLC, eq. 33) and the controller node."""
