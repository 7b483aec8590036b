"""Symbolic (CasADi SX) forward kinematics of the hand, built from the Pinocchio model.

The PyPI ``pin`` wheel has no ``pinocchio.casadi``, so this module walks the Pinocchio
model itself (``model.parents``, ``model.jointPlacements``, joint types and axes, frame
placements) and writes the same kinematics as CasADi expressions. Pinocchio stays the
source of truth: the tests compare this against ``pinocchio.framesForwardKinematics``.

Parametrisation
---------------
The decision variable is a tangent increment ``dq`` (nv = 26) around a reference
configuration ``q0`` (nq = 27): ``q = pin.integrate(q0, dq)``. For the free-flyer root
that is ``M = M0 · exp6(dq[:6])`` (linear part first, both in the wrist's local frame);
for the revolute joints ``θ = θ0 + dq``. No quaternion constraint ever enters a solve.

Output layout
-------------
For each requested frame ``k`` the pose is stored as 12 numbers ``(t, R[:, 0], R[:, 1],
R[:, 2])``, so ``poses.reshape(K, 4, 3)`` gives ``T[k, 0] = t`` and ``T[k, 1 + b] =
R[:, b]``, and a point ``x`` fixed on frame ``k`` is at ``T[k, 0] + Σ_b x_b T[k, 1 + b]``.
The Jacobian with respect to ``dq`` has the same layout with a trailing ``nv`` axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from fitting.errors import FitError

# Below this squared angle [rad²] the exp-map coefficients use their Taylor series.
_SMALL_ANGLE_SQ = 1e-8


def _skew(w: ca.SX) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def _exp_coefficients(theta_sq: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """sin θ/θ, (1 − cos θ)/θ², (θ − sin θ)/θ³, smooth through θ = 0."""
    small = theta_sq < _SMALL_ANGLE_SQ
    # The exact branch sees a safe angle so that neither it nor its derivative is 0/0.
    th_sq = ca.if_else(small, 1.0, theta_sq)
    th = ca.sqrt(th_sq)
    a = ca.if_else(small, 1 - theta_sq / 6 + theta_sq**2 / 120, ca.sin(th) / th)
    b = ca.if_else(small, 0.5 - theta_sq / 24 + theta_sq**2 / 720, (1 - ca.cos(th)) / th_sq)
    c = ca.if_else(
        small, 1.0 / 6 - theta_sq / 120 + theta_sq**2 / 5040, (th - ca.sin(th)) / (th_sq * th)
    )
    return a, b, c


def _exp3(w: ca.SX) -> ca.SX:
    """Rotation matrix exp([w]×) (Rodrigues)."""
    a, b, _ = _exp_coefficients(ca.dot(w, w))
    W = _skew(w)
    return ca.SX.eye(3) + a * W + b * (W @ W)


def _exp6(v: ca.SX, w: ca.SX) -> tuple[ca.SX, ca.SX]:
    """SE(3) exponential of the twist (v, w): rotation and translation (Pinocchio's exp6)."""
    a, b, c = _exp_coefficients(ca.dot(w, w))
    W = _skew(w)
    W2 = W @ W
    R = ca.SX.eye(3) + a * W + b * W2
    V = ca.SX.eye(3) + b * W + c * W2
    return R, V @ v


def _quat_to_matrix(qx: ca.SX, qy: ca.SX, qz: ca.SX, qw: ca.SX) -> ca.SX:
    """Rotation matrix of a unit quaternion in Pinocchio's (x, y, z, w) order."""
    return ca.vertcat(
        ca.horzcat(1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)),
        ca.horzcat(2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)),
        ca.horzcat(2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)),
    )


def _revolute_axis(joint: pin.JointModel) -> np.ndarray:
    kind = joint.shortname()
    unit = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0)}
    unit["JointModelRZ"] = (0.0, 0.0, 1.0)
    if kind in unit:
        return np.array(unit[kind])
    if kind == "JointModelRevoluteUnaligned":
        axis = np.array(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    raise FitError(
        f"joint type {kind} is not supported by the symbolic kinematics; supported: "
        "JointModelFreeFlyer (root), JointModelRX/RY/RZ, JointModelRevoluteUnaligned"
    )


@dataclass(frozen=True)
class Linearisation:
    """Frame poses and their Jacobian at one configuration.

    Attributes
    ----------
    T : (K, 4, 3) float64
        ``T[k, 0]`` frame origin in the world frame [m], ``T[k, 1:]`` the rotation's columns.
    J : (K, 4, 3, nv) float64
        Derivative of ``T`` with respect to the tangent increment ``dq`` at ``dq = 0``
        ([m] per [m] or [rad]).
    """

    T: np.ndarray
    J: np.ndarray


class SymbolicKinematics:
    """CasADi forward kinematics of selected frames of a Pinocchio model.

    Parameters
    ----------
    model : pinocchio.Model
        Root joint a free-flyer, every other joint revolute (RX/RY/RZ or unaligned).
    frames : tuple of str
        Frames whose poses are computed (links and fixed frames alike).

    Attributes
    ----------
    fk : casadi.Function
        ``(q0 (nq,), dq (nv,)) -> poses (12K,)`` at ``q = integrate(q0, dq)``.
    fk_jac : casadi.Function
        ``q0 (nq,) -> (poses (12K,), d poses / d dq (12K, nv))`` at ``dq = 0``.
    """

    def __init__(self, model: pin.Model, frames: tuple[str, ...]) -> None:
        if model.njoints < 2 or model.joints[1].shortname() != "JointModelFreeFlyer":
            raise FitError("the symbolic kinematics expects a free-flyer root joint (joint 1)")
        for name in frames:
            if not model.existFrame(name):
                raise FitError(f"frame {name!r} is not in the model")
        self.frames = tuple(frames)
        self.nq, self.nv = int(model.nq), int(model.nv)
        q0 = ca.SX.sym("q0", self.nq)
        dq = ca.SX.sym("dq", self.nv)
        poses = self._poses(model, q0, dq)
        self.fk = ca.Function("hand_fk", [q0, dq], [poses], ["q0", "dq"], ["poses"])
        jac = ca.substitute(ca.jacobian(poses, dq), dq, ca.SX.zeros(self.nv))
        at0 = ca.substitute(poses, dq, ca.SX.zeros(self.nv))
        self.fk_jac = ca.Function(
            "hand_fk_jac", [q0], [at0, ca.densify(jac)], ["q0"], ["poses", "jac"]
        )
        # Converting CasADi's DM outputs to numpy costs ~250 µs a call; the buffer API
        # writes straight into numpy arrays (~25 µs for the whole linearisation).
        self._buffer, self._trigger = self.fk_jac.buffer()
        self._q_in = np.zeros(self.nq)
        self._T_out = np.zeros(12 * len(self.frames))
        self._J_out = np.zeros(12 * len(self.frames) * self.nv)  # column-major
        self._buffer.set_arg(0, memoryview(self._q_in))
        self._buffer.set_res(0, memoryview(self._T_out))
        self._buffer.set_res(1, memoryview(self._J_out))

    def _poses(self, model: pin.Model, q0: ca.SX, dq: ca.SX) -> ca.SX:
        # Root: M = M0 · exp6(dq[:6]).
        R0 = _quat_to_matrix(q0[3], q0[4], q0[5], q0[6])
        dR, dp = _exp6(dq[0:3], dq[3:6])
        R_world = [ca.SX.eye(3), R0 @ dR]
        p_world = [ca.SX.zeros(3), q0[0:3] + R0 @ dp]
        for i in range(2, model.njoints):
            joint = model.joints[i]
            angle = q0[joint.idx_q] + dq[joint.idx_v]
            axis = _revolute_axis(joint)
            placement = model.jointPlacements[i]
            parent = model.parents[i]
            Rp, pp = R_world[parent], p_world[parent]
            R_joint = _exp3(ca.SX(axis) * angle)
            R_world.append(Rp @ ca.SX(placement.rotation) @ R_joint)
            p_world.append(pp + Rp @ ca.SX(placement.translation))
        out = []
        for name in self.frames:
            frame = model.frames[model.getFrameId(name)]
            j = frame.parentJoint
            R = R_world[j] @ ca.SX(frame.placement.rotation)
            p = p_world[j] + R_world[j] @ ca.SX(frame.placement.translation)
            out.extend([p, R[:, 0], R[:, 1], R[:, 2]])
        return ca.vertcat(*out)

    def poses(self, q0: np.ndarray, dq: np.ndarray | None = None) -> np.ndarray:
        """Frame poses ``(K, 4, 3)`` at ``integrate(q0, dq)`` (layout in the module docstring)."""
        dq = np.zeros(self.nv) if dq is None else np.asarray(dq, dtype=float)
        return np.asarray(self.fk(q0, dq)).reshape(len(self.frames), 4, 3)

    def linearise(self, q0: np.ndarray) -> Linearisation:
        """Frame poses at ``q0`` and their Jacobian with respect to ``dq`` at ``dq = 0``.

        Not thread-safe: one evaluation buffer per instance.
        """
        self._q_in[:] = q0
        self._trigger()
        K = len(self.frames)
        J = self._J_out.reshape(self.nv, 12 * K).T.reshape(K, 4, 3, self.nv)
        return Linearisation(T=self._T_out.reshape(K, 4, 3).copy(), J=J.copy())


def points_world(T: np.ndarray, link: np.ndarray, p_link_m: np.ndarray) -> np.ndarray:
    """World positions (N, 3) [m] of points ``p_link_m`` (N, 3) fixed on frames ``link`` (N,)."""
    Tl = T[link]
    return Tl[:, 0] + np.einsum("nb,nba->na", p_link_m, Tl[:, 1:])


def points_jacobian(J: np.ndarray, link: np.ndarray, p_link_m: np.ndarray) -> np.ndarray:
    """Jacobian (N, 3, nv) of :func:`points_world` with respect to ``dq`` at ``dq = 0``."""
    Jl = J[link]
    return Jl[:, 0] + np.einsum("nb,nbav->nav", p_link_m, Jl[:, 1:])
