"""The report's closed forms (appendix: inertia2R, other_effects2R, gravity_effects2R, Jaco2R,
FK2R), written out independently of Pinocchio: the reference the tests compare against."""

import numpy as np

A1, A2, M1, M2 = 0.5, 0.4, 2.0, 1.0  # the dynamics arm [m], [kg]
G = 9.81  # [m/s^2]


def inertia(q, a1=A1, a2=A2, m1=M1, m2=M2):
    c2 = np.cos(q[1])
    m11 = a1**2 * m1 + a1**2 * m2 + a2**2 * m2 + 2 * a1 * a2 * m2 * c2
    m12 = a2 * m2 * (a2 + a1 * c2)
    return np.array([[m11, m12], [m12, a2**2 * m2]])


def coriolis(q, v, a1=A1, a2=A2, m2=M2):
    s2 = np.sin(q[1])
    return np.array(
        [-a1 * a2 * m2 * v[1] * s2 * (2 * v[0] + v[1]), a1 * a2 * m2 * v[0] ** 2 * s2]
    )


def gravity(q, g=G, a1=A1, a2=A2, m1=M1, m2=M2):
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    return g * np.array([(a1 * m1 + a1 * m2) * c1 + a2 * m2 * c12, a2 * m2 * c12])


def jacobian(q, a1=A1, a2=A2):
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-a1 * s1 - a2 * s12, -a2 * s12], [a1 * c1 + a2 * c12, a2 * c12]])


def fk(q, a1=A1, a2=A2):
    return np.array(
        [a1 * np.cos(q[0]) + a2 * np.cos(q[0] + q[1]), a1 * np.sin(q[0]) + a2 * np.sin(q[0] + q[1])]
    )
