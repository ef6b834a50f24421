"""Hand-written numpy oracles for the robot-model tests (no Pinocchio)."""

from __future__ import annotations

import numpy as np

from controller.robot.dh import DHRobot, dh_transform


def siciliano_rr(
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    *,
    m_l2: float = 50.0,
    i_l2: float = 10.0,
    g: float = 9.81,
) -> tuple[np.ndarray, np.ndarray]:
    """Siciliano et al. eq. 7.82 two-link arm (example 7.2 values): (tau, B(q))."""
    a1 = 1.0
    l1 = l2 = 0.5
    m_l1, i_l1 = 50.0, 10.0
    m_m2 = 5.0
    i_m1 = i_m2 = 0.01
    k_r1 = k_r2 = 1.0
    c1, c2 = np.cos(q[0]), np.cos(q[1])
    s2 = np.sin(q[1])
    c12 = np.cos(q[0] + q[1])
    b11 = i_l1 + m_l1 * l1**2 + k_r1**2 * i_m1 + i_l2 + m_l2 * (a1**2 + l2**2 + 2 * a1 * l2 * c2) + i_m2 + m_m2 * a1**2
    b12 = i_l2 + m_l2 * (l2**2 + a1 * l2 * c2) + k_r2 * i_m2
    b22 = i_l2 + m_l2 * l2**2 + k_r2**2 * i_m2
    h = -m_l2 * a1 * l2 * s2
    g1 = (m_l1 * l1 + m_m2 * a1 + m_l2 * a1) * g * c1 + m_l2 * l2 * g * c12
    g2 = m_l2 * l2 * g * c12
    bmat = np.array([[b11, b12], [b12, b22]])
    tau = bmat @ qdd + np.array([2 * h * qd[0] * qd[1] + h * qd[1] ** 2 + g1, -h * qd[0] ** 2 + g2])
    return tau, bmat


def dh_fk(robot: DHRobot, q: np.ndarray) -> list[np.ndarray]:
    """Base-to-DH-frame-i transforms, i = 0..n (4x4 each)."""
    frames = [np.eye(4)]
    for qi, link in zip(q, robot.links, strict=True):
        frames.append(frames[-1] @ dh_transform(qi + link.theta_offset, link.d, link.a, link.alpha))
    return frames


def newton_euler(robot: DHRobot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Recursive Newton-Euler in base-frame coordinates, plus armature Jm*G^2*qdd."""
    n = robot.nq
    frames = dh_fk(robot, q)
    w = np.zeros(3)
    dw = np.zeros(3)
    a_prev = -robot.gravity.copy()  # acceleration of origin o_{i-1}, gravity trick
    data = []
    for i, link in enumerate(robot.links):
        z = frames[i][:3, 2]
        o_prev = frames[i][:3, 3]
        o_i = frames[i + 1][:3, 3]
        r_i = frames[i + 1][:3, :3]
        p_c = frames[i + 1][:3, :3] @ link.com + o_i
        w_new = w + qd[i] * z
        dw = dw + qdd[i] * z + np.cross(w, qd[i] * z)
        w = w_new
        a_c = a_prev + np.cross(dw, p_c - o_prev) + np.cross(w, np.cross(w, p_c - o_prev))
        a_o = a_prev + np.cross(dw, o_i - o_prev) + np.cross(w, np.cross(w, o_i - o_prev))
        inertia = r_i @ link.inertia @ r_i.T
        data.append((z, o_prev, o_i, p_c, w.copy(), dw.copy(), a_c, inertia))
        a_prev = a_o
    tau = np.zeros(n)
    f_next = np.zeros(3)
    n_next = np.zeros(3)  # moment about o_i
    for i in reversed(range(n)):
        z, o_prev, o_i, p_c, wi, dwi, a_c, inertia = data[i]
        m = robot.links[i].mass
        f = f_next + m * a_c
        nn = (
            n_next
            + np.cross(o_i - o_prev, f_next)
            + np.cross(p_c - o_prev, m * a_c)
            + inertia @ dwi
            + np.cross(wi, inertia @ wi)
        )
        tau[i] = nn @ z + robot.links[i].armature * qdd[i]
        f_next, n_next = f, nn
    return tau
