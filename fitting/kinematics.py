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

Shape
-----
:class:`ShapeKinematics` makes some placement translations (joint origins in their parent
joint's frame, fixed frames in their joint's frame) symbolic too, linear in a parameter
vector ``θ``: ``t = G θ``. The subject calibration (:mod:`fitting.subject`) puts segment
lengths and joint centres there, so the same walk gives the derivatives of every link
pose with respect to the hand's shape.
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

    def _poses(
        self,
        model: pin.Model,
        q0: ca.SX,
        dq: ca.SX,
        translations: dict[int, ca.SX] | None = None,
        frame_translations: dict[int, ca.SX] | None = None,
    ) -> ca.SX:
        translations = translations or {}
        frame_translations = frame_translations or {}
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
            t = translations.get(i, ca.SX(placement.translation))
            p_world.append(pp + Rp @ t)
        out = []
        for name in self.frames:
            fid = model.getFrameId(name)
            frame = model.frames[fid]
            j = frame.parentJoint
            R = R_world[j] @ ca.SX(frame.placement.rotation)
            t = frame_translations.get(fid, ca.SX(frame.placement.translation))
            p = p_world[j] + R_world[j] @ t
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


class ShapeKinematics(SymbolicKinematics):
    """Forward kinematics in the configuration and in shape parameters ``θ``.

    Parameters
    ----------
    model : pinocchio.Model
        As for :class:`SymbolicKinematics`.
    frames : tuple of str
        Frames whose poses are computed.
    placements : dict of str to (3, P) array
        Joint or frame name → ``G`` with the placement's translation ``t = G θ`` [m];
        every other placement stays the model's constant. At ``θ`` equal to
        :attr:`theta_model` the kinematics are the model's.

    Attributes
    ----------
    fk_shape : casadi.Function
        ``(q0 (nq,), θ (P,)) -> (poses (12K,), d/d dq (12K, nv), d/d θ (12K, P))`` at
        ``dq = 0``.
    theta_model : (P,) float
        The parameters that reproduce the model's own placements (least squares).
    """

    def __init__(
        self, model: pin.Model, frames: tuple[str, ...], placements: dict[str, np.ndarray]
    ) -> None:
        super().__init__(model, frames)
        sizes = {np.shape(G)[1] for G in placements.values() if np.ndim(G) == 2}
        if len(sizes) != 1 or any(np.shape(G)[0] != 3 for G in placements.values()):
            raise FitError("placements must map names to (3, P) arrays with one P")
        self.n_params = P = sizes.pop()
        theta = ca.SX.sym("theta", P)
        joints: dict[int, ca.SX] = {}
        fixed: dict[int, ca.SX] = {}
        rows, target = [], []
        for name, G in placements.items():
            G = np.asarray(G, dtype=float)
            if model.existJointName(name) and name != model.names[1]:
                i = model.getJointId(name)
                joints[i] = ca.SX(G) @ theta
                target.append(model.jointPlacements[i].translation)
            elif model.existFrame(name):
                fid = model.getFrameId(name)
                fixed[fid] = ca.SX(G) @ theta
                target.append(model.frames[fid].placement.translation)
            else:
                raise FitError(f"placement {name!r} is neither a joint nor a frame of the model")
            rows.append(G)
        A, y = np.vstack(rows), np.concatenate(target)
        self.theta_model = np.linalg.lstsq(A, y, rcond=None)[0]
        if np.abs(A @ self.theta_model - y).max() > 1e-9:
            raise FitError("the model's placements are not of the form G θ given")
        q0 = ca.SX.sym("q0", self.nq)
        dq = ca.SX.sym("dq", self.nv)
        poses = self._poses(model, q0, dq, joints, fixed)
        zero = ca.SX.zeros(self.nv)
        jq = ca.substitute(ca.jacobian(poses, dq), dq, zero)
        jt = ca.substitute(ca.jacobian(poses, theta), dq, zero)
        at0 = ca.substitute(poses, dq, zero)
        self.fk_shape = ca.Function(
            "hand_fk_shape",
            [q0, theta],
            [at0, ca.densify(jq), ca.densify(jt)],
            ["q0", "theta"],
            ["poses", "jac_dq", "jac_theta"],
        )
        self._fk_shape_dq = ca.Function("hand_fk_shape_dq", [q0, dq, theta], [poses])
        # The buffer API again (DM → numpy of a mapped call costs ~3 ms a frame).
        n = 12 * len(self.frames)
        self._sbuf, self._strigger = self.fk_shape.buffer()
        self._sq, self._stheta = np.zeros(self.nq), np.zeros(P)
        self._sT, self._sJq, self._sJt = np.zeros(n), np.zeros(n * self.nv), np.zeros(n * P)
        for k, a in enumerate((self._sq, self._stheta)):
            self._sbuf.set_arg(k, memoryview(a))
        for k, a in enumerate((self._sT, self._sJq, self._sJt)):
            self._sbuf.set_res(k, memoryview(a))

    def shape_poses(self, q0: np.ndarray, theta: np.ndarray, dq: np.ndarray | None = None):
        """Frame poses ``(K, 4, 3)`` at ``integrate(q0, dq)`` for shape ``θ``."""
        dq = np.zeros(self.nv) if dq is None else np.asarray(dq, dtype=float)
        return np.asarray(self._fk_shape_dq(q0, dq, theta)).reshape(len(self.frames), 4, 3)

    def linearise_shape(self, Q: np.ndarray, theta: np.ndarray) -> tuple:
        """Poses and Jacobians of many configurations ``Q`` (F, nq) at one shape ``θ``.

        Returns
        -------
        T : (F, K, 4, 3)
            Frame poses (layout in the module docstring).
        J_dq : (F, K, 4, 3, nv)
            Derivatives with respect to each frame's tangent increment at ``dq = 0``.
        J_theta : (F, K, 4, 3, P)
            Derivatives with respect to ``θ`` [m/m].
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        F, K, P, nv = len(Q), len(self.frames), self.n_params, self.nv
        T = np.empty((F, 12 * K))
        Jq = np.empty((F, 12 * K, nv))
        Jt = np.empty((F, 12 * K, P))
        self._stheta[:] = theta
        for f in range(F):
            self._sq[:] = Q[f]
            self._strigger()
            T[f] = self._sT
            Jq[f] = self._sJq.reshape(nv, 12 * K).T  # column-major
            Jt[f] = self._sJt.reshape(P, 12 * K).T
        return (
            T.reshape(F, K, 4, 3),
            Jq.reshape(F, K, 4, 3, nv),
            Jt.reshape(F, K, 4, 3, P),
        )


def points_world(T: np.ndarray, link: np.ndarray, p_link_m: np.ndarray) -> np.ndarray:
    """World positions (N, 3) [m] of points ``p_link_m`` (N, 3) fixed on frames ``link`` (N,)."""
    Tl = T[link]
    return Tl[:, 0] + np.einsum("nb,nba->na", p_link_m, Tl[:, 1:])


def points_jacobian(J: np.ndarray, link: np.ndarray, p_link_m: np.ndarray) -> np.ndarray:
    """Jacobian (N, 3, nv) of :func:`points_world` with respect to ``dq`` at ``dq = 0``."""
    Jl = J[link]
    return Jl[:, 0] + np.einsum("nb,nbav->nav", p_link_m, Jl[:, 1:])
