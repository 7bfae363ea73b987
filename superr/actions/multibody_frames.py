"""Frame positions and Jacobians of a multibody trajectory, computed once per linearisation.

A cost or constraint on a frame (:mod:`superr.robots.costs`, :mod:`superr.constraints.frames`)
registers its frames with the model's :class:`FrameKinematics`. When the model's batch
derivative runs over a trajectory it already has each knot's kinematics (ABA derivatives
compute the placements and joint Jacobians), so it stores the registered frames' world
positions and ``LOCAL_WORLD_ALIGNED`` translation Jacobians for those states; a cost or
constraint asking for the same states (the same rows, compared by value) then reads them
instead of running forward kinematics again. Any other states are computed directly.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["FrameKinematics"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class FrameKinematics:
    """Registered frames of one Pinocchio model and the last trajectory's values.

    Parameters
    ----------
    pin_model : the model (kinematics only: inertias are irrelevant).
    """

    def __init__(self, pin_model: pin.Model):
        self.pin_model, self.pin_data = pin_model, pin_model.createData()
        self.fids: list[int] = []
        self._xs = self._P = self._J = None

    def register(self, fids) -> np.ndarray:
        """Indices of frame ids ``fids`` among the registered ones (added if new)."""
        for f in fids:
            if f not in self.fids:
                self.fids.append(int(f))
                self._xs = None
        return np.array([self.fids.index(f) for f in fids], dtype=int)

    def begin(self, n):
        """Buffers (n, F, 3) and (n, F, 3, nv) for a trajectory of ``n`` knots."""
        F, nv = len(self.fids), self.pin_model.nv
        if self._P is None or self._P.shape[0] != n or self._P.shape[1] != F:
            self._P, self._J = np.empty((n, F, 3)), np.empty((n, F, 3, nv))
        self._xs = None
        return self._P, self._J

    def fill(self, pm, pd, k) -> None:
        """Knot ``k``'s registered frames from ``pd``, whose joint placements and Jacobians
        (``data.oMi``, ``data.J``) hold that knot's (e.g. after ABA derivatives)."""
        P, J = self._P, self._J
        for i, f in enumerate(self.fids):
            P[k, i] = pin.updateFramePlacement(pm, pd, f).translation
            J[k, i] = pin.getFrameJacobian(pm, pd, f, _LWA)[:3]

    def store(self, xs) -> None:
        """The states the filled buffers belong to (copied)."""
        self._xs = np.array(xs[:, :self.pin_model.nq], dtype=float)

    def get(self, xs, idx):
        """Positions (K, len(idx), 3) [m] and Jacobians (K, len(idx), 3, nv) of the
        registered frames ``idx`` at states ``xs`` (K, nx)."""
        q = xs[:, :self.pin_model.nq]
        c = self._xs
        if c is not None and len(q) <= len(c):
            for r in (0, 1, len(c) - len(q)):  # the whole trajectory, knots 1.., its tail
                if r + len(q) <= len(c) and np.array_equal(c[r:r + len(q)], q):
                    return self._P[r:r + len(q), idx], self._J[r:r + len(q), idx]
        return self.compute(xs, [self.fids[i] for i in idx])

    def compute(self, xs, fids):
        """Forward kinematics at each row of ``xs``: positions and Jacobians of ``fids``."""
        pm, pd, nq = self.pin_model, self.pin_data, self.pin_model.nq
        K = len(xs)
        P, J = np.empty((K, len(fids), 3)), np.empty((K, len(fids), 3, pm.nv))
        for k in range(K):
            pin.computeJointJacobians(pm, pd, xs[k, :nq])
            for i, f in enumerate(fids):
                P[k, i] = pin.updateFramePlacement(pm, pd, f).translation
                J[k, i] = pin.getFrameJacobian(pm, pd, f, _LWA)[:3]
        return P, J
