"""A control loop of one's own: dsmp's Eq. 9-10 step driving a UR5 simulated with Pinocchio.

    python examples/custom_loop.py MODEL.h5

The target is the tool pose of a chosen UR5 posture; the arm starts from another posture (a
start never demonstrated).  The loop runs at 500 Hz: read the joints, ask dsmp for the joint
velocity, integrate with Pinocchio, until the tool is within 2 mm and 1 degree of the target.
"""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin

import dsmp
from dsmp.robots import load_robot

DT = 0.002  # s
Q_TARGET = np.array([0.3, -1.2, 1.5, -1.8, -1.5, 0.3])  # rad
Q_START = np.array([-0.2, -1.6, 1.9, -1.2, -1.9, 0.9])


def tool_pose(model: pin.Model, data: pin.Data, frame: int, q: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Tool position and quaternion [w, x, y, z] from Pinocchio."""
    pin.framesForwardKinematics(model, data, q)
    placement = data.oMf[frame]
    x, y, z, w = pin.Quaternion(placement.rotation).coeffs()
    return placement.translation.copy(), np.array([w, x, y, z])


def main(model_file: str) -> int:
    urdf = load_robot("ur5").urdf  # the UR5 of example-robot-data; any URDF works
    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    frame = model.getFrameId("tool0")
    target_p, target_q = tool_pose(model, data, frame, Q_TARGET)
    policy = dsmp.load_policy(model_file, target_p, target_q)
    controller = dsmp.Controller(policy, robot=urdf, ee_frame="tool0", dt=DT)
    q = Q_START.copy()
    for step in range(int(40.0 / DT)):
        v = controller.step(q)  # joint velocities, within the limits over one step
        q = pin.integrate(model, q, v * DT)
        p, quat = tool_pose(model, data, frame, q)
        error_mm = 1000 * float(np.linalg.norm(p - target_p))
        error_deg = np.degrees(2 * np.arccos(min(1.0, abs(float(quat @ target_q)))))
        if error_mm <= 2.0 and error_deg <= 1.0:
            print(f"reached the target in {step * DT:.2f} s: {error_mm:.2f} mm, "
                  f"{error_deg:.2f} deg")
            return 0
    print(f"not reached in 40 s: {error_mm:.1f} mm, {error_deg:.1f} deg")
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
