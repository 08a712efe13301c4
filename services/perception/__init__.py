"""Perception: green-marker detection on the wrist camera and the 3-DOF image-based visual servo (paper §V-A)."""
