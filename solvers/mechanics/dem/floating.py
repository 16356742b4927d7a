"""Quasi-static relaxation of bodies that no longer touch a support: inertia relief (numba).

A cluster of free spheres joined by load-carrying pairs (intact bonds, contacts carrying force) but
by no chain of such pairs to a fixed or prescribed sphere has no static equilibrium under a net
external force or moment (the pore network's fluid forces on its spheres do not sum to zero): the
fictitious dynamics of a quasi-static relaxation accelerates it for ever and the unbalanced force
never falls (the §4 bar, once the cooled ends had broken off, floated with a net fluid force of
0.65 N on 360 spheres; the relaxation stalled at a ratio 2.8e-3). A quasi-static model has no inertia
to give such a body its rigid motion, so, as static finite-element codes treat an unsupported body
("inertia relief"), the cluster's resultant is taken by d'Alembert forces of its rigid-body
acceleration: each member gets ``-m_i (a + alpha x d_i)`` and ``-I_i alpha`` with

    a = F / M,   alpha = J^-1 M_c,   d_i = x_i - x_c,
    F = sum (f_i + e_i),   M_c = sum d_i x (f_i + e_i) + t_i,
    M = sum m_i,   J = sum I_i 1 + m_i (|d_i|^2 1 - d_i d_i^T),

so the relieved loads have zero resultant and moment and the cluster relaxes only its deformation.
Its rigid-body velocity (momentum and angular momentum) is removed the same way, so the body
stays where it is (as a single loose sphere is held: :func:`.kernels.hold_rattlers`). Members that
do not rotate (the rattlers, fewer than ``hold_below`` pairs) take no torque and add no ``I_i``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def cluster_labels(pi, pj, state, fn, shear, touches):
    """Connected components of the load-carrying pairs (intact bonds or pairs with force): root per particle;
    ``touches`` (int64, one per particle) is filled with each particle's count of such pairs."""
    n = touches.shape[0]
    parent = np.arange(n)
    touches[:] = 0
    for k in range(pi.shape[0]):
        if state[k] == 0 or fn[k] != 0.0 or shear[k, 0] != 0.0 or shear[k, 1] != 0.0 or shear[k, 2] != 0.0:
            touches[pi[k]] += 1
            touches[pj[k]] += 1
            a = _root(parent, pi[k])
            b = _root(parent, pj[k])
            if a != b:
                parent[a] = b
    for i in range(n):
        parent[i] = _root(parent, i)
    return parent


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def relieve_floating(pi, pj, state, fn, shear, dof, hold_below, x, v, w, mass, inertia, external, force, torque,
                     touches):
    """Apply inertia relief to every cluster of two or more free spheres with no support (module docstring).

    Returns the number of spheres in such clusters.
    """
    n = x.shape[0]
    root = cluster_labels(pi, pj, state, fn, shear, touches)
    size = np.zeros(n, dtype=np.int64)
    anchored = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        size[root[i]] += 1
        if dof[i] != 0:
            anchored[root[i]] = True
    m_sum = np.zeros(n)
    mx = np.zeros((n, 3))
    for i in range(n):
        c = root[i]
        if anchored[c] or size[c] < 2:
            continue
        m_sum[c] += mass[i]
        for k in range(3):
            mx[c, k] += mass[i] * x[i, k]
    floating = 0
    for c in range(n):
        if m_sum[c] == 0.0:
            continue
        xc = mx[c] / m_sum[c]
        f_tot = np.zeros(3)
        p_tot = np.zeros(3)
        moment = np.zeros(3)
        ang = np.zeros(3)
        inertia_tensor = np.zeros((3, 3))
        members = np.flatnonzero(root == c)
        floating += members.shape[0]
        for i in members:
            d = x[i] - xc
            f = force[i] + external[i]
            spins = touches[i] >= hold_below
            f_tot += f
            p_tot += mass[i] * v[i]
            moment += _cross(d, f)
            ang += mass[i] * _cross(d, v[i])
            if spins:
                moment += torque[i]
                ang += inertia[i] * w[i]
            d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            for a in range(3):
                inertia_tensor[a, a] += mass[i] * d2 + (inertia[i] if spins else 0.0)
                for b in range(3):
                    inertia_tensor[a, b] -= mass[i] * d[a] * d[b]
        acc = f_tot / m_sum[c]
        vel = p_tot / m_sum[c]
        j_inv = np.linalg.pinv(inertia_tensor)  # singular about the axis of a chain of non-rotating members,
        alpha = j_inv @ moment                  # about which their point forces have no moment
        omega = j_inv @ ang
        for i in members:
            d = x[i] - xc
            ai = acc + _cross(alpha, d)
            vi = vel + _cross(omega, d)
            for k in range(3):
                force[i, k] -= mass[i] * ai[k]
                v[i, k] -= vi[k]
            if touches[i] >= hold_below:
                for k in range(3):
                    torque[i, k] -= inertia[i] * alpha[k]
                    w[i, k] -= omega[k]
    return floating
