"""Arm control service (paper §IV): tool behaviours Eq. 22-32, QP IK (ref. [23]),
retract Eq. 33 and fusion Eq. 2. ``python -m services.arm_control`` starts it; docs/arm.md."""
