"""The peer a Python user would pick for the arm's IK: pink (pin-pink, on Pinocchio) with DAQP.

Only for ``mobman bench`` (the optional ``bench`` extra); the controller never imports it. The
model is the LWR 4 of ``shared.kinematics`` rebuilt in Pinocchio (standard DH, a_i = 0: joint i+1
sits at Tz(d_i) Rx(alpha_i) of joint i and turns about its z; the tool centre point is
``TOOL_OFFSET`` beyond the flange), with its position and velocity limits. One step is pink's
differential IK toward a tool pose: a frame task, configuration and velocity limits, DAQP.
"""

from __future__ import annotations

import numpy as np

from shared import kinematics, robot


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def lwr_model():
    """(pinocchio.Model, tool frame name) of the arm, from the DH table."""
    import pinocchio as pin

    model = pin.Model()
    parent = 0
    for i in range(kinematics.N_JOINTS):
        placement = pin.SE3.Identity() if i == 0 else pin.SE3(_rot_x(kinematics.DH_ALPHA[i - 1]),
                                                               np.array([0.0, 0.0, kinematics.DH_D[i - 1]]))
        lim = kinematics.JOINT_LIMITS[i:i + 1]
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}", np.array([200.0]),
                                kinematics.VELOCITY_LIMITS[i:i + 1], -lim, lim)
        model.appendBodyToJoint(parent, pin.Inertia.FromSphere(2.0, 0.05), pin.SE3.Identity())
    tool = pin.SE3(_rot_x(kinematics.DH_ALPHA[-1]), np.array([0.0, 0.0, kinematics.DH_D[-1] + robot.TOOL_OFFSET]))
    model.addFrame(pin.Frame("tool", parent, tool, pin.FrameType.OP_FRAME))
    return model, "tool"


class PinkStep:
    """pink's IK step on the LWR: ``step(q, T_target, dt) -> qd`` (7,) [rad/s]."""

    def __init__(self):
        import pink
        import pinocchio as pin
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask

        self._pin, self._pink = pin, pink
        self.model, self.frame = lwr_model()
        self.data = self.model.createData()
        self.task = FrameTask(self.frame, position_cost=1.0, orientation_cost=0.5)
        self.limits = [ConfigurationLimit(self.model), VelocityLimit(self.model)]

    def tool_pose(self, q: np.ndarray) -> np.ndarray:
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.model.getFrameId(self.frame)].homogeneous

    def step(self, q: np.ndarray, T_target: np.ndarray, dt: float) -> np.ndarray:
        configuration = self._pink.Configuration(self.model, self.data, q)
        self.task.set_target(self._pin.SE3(T_target[:3, :3], T_target[:3, 3]))
        return self._pink.solve_ik(configuration, [self.task], dt, solver="daqp", limits=self.limits)
