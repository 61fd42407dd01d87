"""Example plug-ins for the sinus workspace (see README "Write your own observer")."""
