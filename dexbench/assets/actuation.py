"""Joint configurations → actuator controls that hold them, for any position-servo actuator.

Every DexBench actuator is a position servo with an affine bias (MuJoCo ``position`` or
``general`` with ``biastype="affine"``): force = g·ctrl + b0 + b1·L + b2·L̇, where L is the
actuator length (a joint angle, or a fixed tendon's length such as Shadow's coupled J1+J2 or the
Robotiq linkage). The control that holds length L with velocity L̇ is
ctrl = −(b0 + b1·L + b2·L̇)/g; for joint actuators the joint damping is fed forward too
(shared/README: u = q_ref + damping/kp · q̇_ref). Lengths are linear in the joint positions for
joint and fixed-tendon transmissions, so the map L = A·q + c is measured once per model.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dexbench.errors import AssetError


class ActuatorMap:
    """Maps robot joint positions (index.robot_qpos order) to actuator controls (action order)."""

    def __init__(self, model: mujoco.MjModel, qpos_adr: np.ndarray, dof_adr: np.ndarray,
                 actuators: np.ndarray) -> None:
        m = model
        self.actuators = actuators
        data = mujoco.MjData(m)
        nq = len(qpos_adr)

        def lengths(q: np.ndarray) -> np.ndarray:
            data.qpos[:] = m.qpos0
            data.qpos[qpos_adr] = q
            mujoco.mj_kinematics(m, data)
            mujoco.mj_comPos(m, data)
            mujoco.mj_tendon(m, data)
            mujoco.mj_transmission(m, data)
            return data.actuator_length[actuators].copy()

        self.offset = lengths(np.zeros(nq))
        self.A = np.stack([lengths(np.eye(nq)[i]) - self.offset for i in range(nq)], axis=1)
        probe = np.linspace(0.1, 0.3, nq)
        if not np.allclose(lengths(probe), self.A @ probe + self.offset, atol=1e-9):
            raise AssetError("an actuator transmission is not linear in the joints (only joint and "
                             "fixed-tendon transmissions are supported): use position servos")
        g = m.actuator_gainprm[actuators, 0]
        b = m.actuator_biasprm[actuators, :3]
        if (m.actuator_biastype[actuators] != mujoco.mjtBias.mjBIAS_AFFINE).any() or (g == 0).any():
            raise AssetError("every hand actuator must be a position servo (affine bias, gain != 0)")
        self.scale = -b[:, 1] / g  # exactly 1.0 for unit position servos
        self.bias = -b[:, 0] / g
        self.vel = -b[:, 2] / g
        # Joint damping feed-forward for joint actuators: damping / g per unit joint velocity.
        self.damp = np.zeros(len(actuators))
        self._damp_col = np.zeros(len(actuators), dtype=int)
        dof_of_col = {int(a): i for i, a in enumerate(dof_adr)}
        for r, a in enumerate(actuators):
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                col = dof_of_col.get(int(m.jnt_dofadr[m.actuator_trnid[a, 0]]))
                if col is not None:
                    self.damp[r] = m.dof_damping[m.jnt_dofadr[m.actuator_trnid[a, 0]]] / g[r]
                    self._damp_col[r] = col
        self.lo = m.actuator_ctrlrange[actuators, 0]
        self.hi = m.actuator_ctrlrange[actuators, 1]
        #: centre and half width of each control range: normalised actions map onto them
        self.mid, self.half = (self.hi + self.lo) / 2.0, (self.hi - self.lo) / 2.0

    def _lengths(self, q: np.ndarray) -> np.ndarray:
        # Exact for joint servos: A's rows are unit vectors and the offset is 0.
        return q @ self.A.T + self.offset

    def static(self, q: np.ndarray) -> np.ndarray:
        """Controls (..., nu) that hold joint positions ``q`` (..., nq) at rest, clipped."""
        return np.clip(self.scale * self._lengths(q) + self.bias, self.lo, self.hi)

    def targets(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Controls (N, nu) that track ``q`` (N, nq) moving at ``qdot`` (N, nq), clipped."""
        ldot = qdot @ self.A.T
        u = self.scale * self._lengths(q) + self.bias + self.vel * ldot
        u = u + self.damp * qdot[:, self._damp_col]
        return np.clip(u, self.lo, self.hi)

    def tracking(self, q: np.ndarray, dt: float, hold: np.ndarray) -> np.ndarray:
        """Controls (N, nu) that track the joint trajectory ``q`` (N, nq), one frame every ``dt``
        s: `targets` with the velocity by central differences (`numpy.gradient`), zero on the
        ``hold`` frames ((N,) bool: those that hold the last pose)."""
        qdot = np.gradient(q, axis=0) / dt if len(q) > 1 else np.zeros_like(q)
        qdot[hold] = 0.0
        return self.targets(q, qdot)

    def actions(self, controls: np.ndarray) -> np.ndarray:
        """The normalised float32 actions (-1 and 1 at the ends of each control range) that
        command ``controls``."""
        return ((controls - self.mid) / self.half).astype(np.float32)

    def controls(self, actions: np.ndarray) -> np.ndarray:
        """The controls that normalised ``actions`` command (float64, not clipped)."""
        return self.mid + actions.astype(np.float64) * self.half
