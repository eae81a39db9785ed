"""Kinematic analyses of stored runs, as pluggy plugins (built-ins use the same hooks)."""
