"""Inverse kinematics of the arm and wrist: damped least squares on a scratch MjData."""

from __future__ import annotations

import mujoco
import numpy as np

from graff.baselines.expert.config import ARM_JOINTS, PALM_BODY, ExpertConfig


class _ArmIK:
    """Damped least-squares inverse kinematics of a palm point on a scratch MjData."""

    def __init__(self, model: mujoco.MjModel, config: ExpertConfig) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        ids = np.array([model.joint(name).id for name in ARM_JOINTS])
        self.qpos_adr = model.jnt_qposadr[ids]
        self.dof_adr = model.jnt_dofadr[ids]
        # Stay clear of the joints' limit margins, where limit constraints push back.
        margin = 2.0 * model.jnt_margin[ids]
        self.low, self.high = model.jnt_range[ids].T + np.stack([margin, -margin])
        self.body = model.body(PALM_BODY).id
        self.damping = config.ik_damping
        self.weights = np.diag(config.rotation_weights)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def forward(self, qpos: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Palm position and rotation for arm joints ``q`` (other joints from ``qpos``)."""
        data = self.data
        data.qpos[:] = qpos
        data.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)
        return data.xpos[self.body].copy(), data.xmat[self.body].reshape(3, 3).copy()

    def solve(
        self,
        qpos: np.ndarray,
        q: np.ndarray,
        point: np.ndarray,
        target: np.ndarray,
        rotation: np.ndarray,
        iterations: int,
    ) -> np.ndarray:
        """Arm joints that put palm-frame ``point`` at ``target`` with palm ``rotation``.

        Starts from ``q`` and clips to the joint ranges at every iteration.
        """
        q = np.asarray(q, dtype=float).copy()
        quat, error_rot = np.zeros(4), np.zeros(3)
        for _ in range(iterations):
            position, current = self.forward(qpos, q)
            world_point = position + current @ point
            mujoco.mj_jac(self.model, self.data, self._jacp, self._jacr, world_point, self.body)
            mujoco.mju_mat2Quat(quat, (rotation @ current.T).ravel())
            mujoco.mju_quat2Vel(error_rot, quat, 1.0)
            # Orientation error and Jacobian in the palm frame, weighted per palm axis.
            to_palm = self.weights @ current.T
            jac = np.vstack([self._jacp[:, self.dof_adr], to_palm @ self._jacr[:, self.dof_adr]])
            error = np.concatenate([target - world_point, to_palm @ error_rot])
            gram = jac @ jac.T + self.damping**2 * np.eye(6)
            q = np.clip(q + jac.T @ np.linalg.solve(gram, error), self.low, self.high)
        return q
