"""Numba kernels of the bonded DEM: pair forces (bonds and contacts), Cundall damping, leapfrog.

Data layout (struct of arrays, float64 unless said):

* particles (P): ``x, v, w`` (P, 3) position [m], velocity [m/s], angular velocity [rad/s];
  ``q`` (P, 4) orientation quaternion (w, x, y, z), body to world; ``r`` radius [m]; ``young`` E_c
  [Pa]; ``mass`` [kg]; ``inertia`` [kg m^2]; ``external`` (P, 3) gravity + fluid force [N];
  ``dof`` int8: 0 free, 1 fixed, 2 prescribed velocity ``v_prescribed`` (P, 3) [m/s].
* pairs (N): ``pi, pj`` int64 with the force on ``pj`` along ``n = (xj - xi)/|xj - xi|``;
  ``state`` int8: 0 intact bond, 1 bond broken in tension, 2 bond broken in shear, 3 never bonded;
  ``u0`` reference overlap [m]; ``props`` (N, 4): ks/kn, tan(friction angle), cohesion C [Pa],
  tensile strength T [Pa] (columns ``STIFFNESS_RATIO, FRICTION, COHESION, TENSILE_STRENGTH`` of
  :mod:`.contact_law`); ``shear`` (N, 3) shear force on ``pj`` [N] (incremental, history);
  ``fn`` normal force [N] (output, compression positive); ``break_time`` [s].

The shear force is incremental (YADE's ScGeom): each step the previous shear force is carried to
the new tangent plane (normal component removed, magnitude kept, spun with the pair's mean spin
about the normal) and incremented by ``-ks dt v_t``, with ``v_t`` the tangential relative velocity
of ``pj`` with respect to ``pi`` at the contact point ``c = xi + (ri - u/2) n``. No contact moments.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .floating import relieve_floating
from .contact_law import (COHESION, FRICTION, STIFFNESS_RATIO, TENSILE_STRENGTH, normal_stiffness,
                          shear_bond_strength, tensile_bond_strength)


# IEEE arithmetic, no fastmath: with fastmath=True the machine code that numba compiled in a process and the
# code it loaded from its cache in the next one rounded differently (the same scene, two runs, spheres apart by
# ~1e-18 m/s after one step, a different crack later: tests/scenarios/test_determinism.py).
@njit(cache=True)
def pair_forces(pi, pj, state, u0, props, shear, fn, break_time, x, v, w, r, young, force, torque, dt, time):
    """Add every pair's force and torque to ``force``/``torque``; break bonds that exceed their strength.

    Returns ``(sum of |contact force| [N], active contacts, new tension breaks, new shear breaks)``.
    """
    total = 0.0
    active = 0
    new_tension = 0
    new_shear = 0
    for k in range(pi.shape[0]):
        a = pi[k]
        b = pj[k]
        dx = x[b, 0] - x[a, 0]
        dy = x[b, 1] - x[a, 1]
        dz = x[b, 2] - x[a, 2]
        dist2 = dx * dx + dy * dy + dz * dz
        st = state[k]
        reach = r[a] + r[b] - u0[k]
        if st != 0 and dist2 >= reach * reach:  # unbonded and not pressed beyond the reference
            fn[k] = 0.0
            shear[k, 0] = 0.0
            shear[k, 1] = 0.0
            shear[k, 2] = 0.0
            continue
        dist = np.sqrt(dist2)
        nx = dx / dist
        ny = dy / dist
        nz = dz / dist
        u = r[a] + r[b] - dist
        kn = normal_stiffness(young[a], r[a], young[b], r[b])
        ks = props[k, STIFFNESS_RATIO] * kn
        # carry the shear force to the new tangent plane, keep its magnitude, spin it about n
        sx = shear[k, 0]
        sy = shear[k, 1]
        sz = shear[k, 2]
        old2 = sx * sx + sy * sy + sz * sz
        if old2 > 0.0:
            sn = sx * nx + sy * ny + sz * nz
            sx -= sn * nx
            sy -= sn * ny
            sz -= sn * nz
            spin = 0.5 * dt * ((w[a, 0] + w[b, 0]) * nx + (w[a, 1] + w[b, 1]) * ny + (w[a, 2] + w[b, 2]) * nz)
            tx = sx + spin * (ny * sz - nz * sy)
            ty = sy + spin * (nz * sx - nx * sz)
            tz = sz + spin * (nx * sy - ny * sx)
            new2 = tx * tx + ty * ty + tz * tz
            if new2 > 0.0:
                scale = np.sqrt(old2 / new2)
                sx = tx * scale
                sy = ty * scale
                sz = tz * scale
        # relative velocity of b with respect to a at the contact point
        la = r[a] - 0.5 * u
        lb = r[b] - 0.5 * u
        # w x n for both spheres
        wanx = w[a, 1] * nz - w[a, 2] * ny
        wany = w[a, 2] * nx - w[a, 0] * nz
        wanz = w[a, 0] * ny - w[a, 1] * nx
        wbnx = w[b, 1] * nz - w[b, 2] * ny
        wbny = w[b, 2] * nx - w[b, 0] * nz
        wbnz = w[b, 0] * ny - w[b, 1] * nx
        rvx = v[b, 0] - v[a, 0] - lb * wbnx - la * wanx
        rvy = v[b, 1] - v[a, 1] - lb * wbny - la * wany
        rvz = v[b, 2] - v[a, 2] - lb * wbnz - la * wanz
        rvn = rvx * nx + rvy * ny + rvz * nz
        sx -= ks * dt * (rvx - rvn * nx)
        sy -= ks * dt * (rvy - rvn * ny)
        sz -= ks * dt * (rvz - rvn * nz)
        f = kn * (u - u0[k])
        rmin = min(r[a], r[b])
        if st == 0:
            if -f > tensile_bond_strength(props[k, TENSILE_STRENGTH], rmin):
                st = 1
            elif sx * sx + sy * sy + sz * sz > shear_bond_strength(props[k, COHESION], rmin, props[k, FRICTION], f) ** 2:
                st = 2
            if st != 0:
                state[k] = st
                break_time[k] = time
                if st == 1:
                    new_tension += 1
                else:
                    new_shear += 1
        if st != 0:  # Coulomb friction only, and no force in tension
            if f <= 0.0:
                f = 0.0
                sx = 0.0
                sy = 0.0
                sz = 0.0
            else:
                limit = props[k, FRICTION] * f
                s2 = sx * sx + sy * sy + sz * sz
                if s2 > limit * limit:
                    scale = limit / np.sqrt(s2)
                    sx *= scale
                    sy *= scale
                    sz *= scale
        fn[k] = f
        shear[k, 0] = sx
        shear[k, 1] = sy
        shear[k, 2] = sz
        if f == 0.0 and sx == 0.0 and sy == 0.0 and sz == 0.0:
            continue
        fx = f * nx + sx
        fy = f * ny + sy
        fz = f * nz + sz
        total += np.sqrt(fx * fx + fy * fy + fz * fz)
        active += 1
        force[b, 0] += fx
        force[b, 1] += fy
        force[b, 2] += fz
        force[a, 0] -= fx
        force[a, 1] -= fy
        force[a, 2] -= fz
        # torques: (c - xb) x Fs = -lb n x Fs on b, (c - xa) x (-Fs) = -la n x Fs on a
        cx = ny * sz - nz * sy
        cy = nz * sx - nx * sz
        cz = nx * sy - ny * sx
        torque[b, 0] -= lb * cx
        torque[b, 1] -= lb * cy
        torque[b, 2] -= lb * cz
        torque[a, 0] -= la * cx
        torque[a, 1] -= la * cy
        torque[a, 2] -= la * cz
    return total, active, new_tension, new_shear


@njit(cache=True)
def _damped(acc, vel, alpha, dt):
    """Cundall local damping of one degree of freedom, YADE's second-order form:
    ``a <- a (1 - alpha sign(a (v + a dt/2)))``, i.e. ``F <- F - alpha |F| sign(v)`` with v at the step."""
    s = acc * (vel + 0.5 * dt * acc)
    if s > 0.0:
        return acc * (1.0 - alpha)
    if s < 0.0:
        return acc * (1.0 + alpha)
    return acc


@njit(cache=True)
def integrate(x, v, w, q, force, torque, external, mass, inertia, dof, v_prescribed, velocity_scale,
              alpha, dt, x_ref):
    """Leapfrog (Stormer-Verlet) for positions and rotations, Cundall damping per degree of freedom.

    ``v(t+dt/2) = v(t-dt/2) + dt F/m``, ``x(t+dt) = x(t) + dt v(t+dt/2)``; likewise ``w`` with
    ``T/I``; the orientation turns by ``|w| dt`` about ``w`` (exact quaternion of a constant spin):
    ``q <- (cos(|w|dt/2), sin(|w|dt/2) w/|w|) q``. Prescribed-velocity particles move at
    ``velocity_scale * v_prescribed`` without rotating; fixed ones stay.

    Returns ``(max |x - x_ref|^2 [m^2], sum over free particles of |F| [N], free particles)``.
    """
    max_disp2 = 0.0
    unbalanced = 0.0
    n_free = 0
    for i in range(x.shape[0]):
        mode = dof[i]
        if mode == 1:
            for k in range(3):
                v[i, k] = 0.0
                w[i, k] = 0.0
            continue
        if mode == 2:
            for k in range(3):
                v[i, k] = velocity_scale * v_prescribed[i, k]
                w[i, k] = 0.0
                x[i, k] += dt * v[i, k]
        else:
            f2 = 0.0
            for k in range(3):
                fk = force[i, k] + external[i, k]
                f2 += fk * fk
                acc = _damped(fk / mass[i], v[i, k], alpha, dt)
                v[i, k] += dt * acc
                x[i, k] += dt * v[i, k]
                alpha_k = _damped(torque[i, k] / inertia[i], w[i, k], alpha, dt)
                w[i, k] += dt * alpha_k
            unbalanced += np.sqrt(f2)
            n_free += 1
            spin = np.sqrt(w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2)
            if spin > 0.0:
                half = 0.5 * spin * dt
                c = np.cos(half)
                s = np.sin(half) / spin
                ax = s * w[i, 0]
                ay = s * w[i, 1]
                az = s * w[i, 2]
                q0, q1, q2, q3 = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
                n0 = c * q0 - ax * q1 - ay * q2 - az * q3
                n1 = c * q1 + ax * q0 + ay * q3 - az * q2
                n2 = c * q2 - ax * q3 + ay * q0 + az * q1
                n3 = c * q3 + ax * q2 - ay * q1 + az * q0
                norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
                q[i, 0] = n0 / norm
                q[i, 1] = n1 / norm
                q[i, 2] = n2 / norm
                q[i, 3] = n3 / norm
        d2 = (x[i, 0] - x_ref[i, 0]) ** 2 + (x[i, 1] - x_ref[i, 1]) ** 2 + (x[i, 2] - x_ref[i, 2]) ** 2
        if d2 > max_disp2:
            max_disp2 = d2
    return max_disp2, unbalanced, n_free


@njit(cache=True)
def advance(n_steps, dt, time, time_per_step, alpha, velocity_scale, tolerance, check_every, disp2_limit, force_floor,
            pi, pj, state, u0, props, shear, fn, break_time,
            x, v, w, q, r, young, mass, inertia, external, dof, v_prescribed, x_ref, force, torque, hold_below=0):
    """Up to ``n_steps`` leapfrog steps of ``dt``; stop early when the unbalanced-force ratio (checked
    every ``check_every`` steps) is below ``tolerance`` or a particle moved more than
    ``sqrt(disp2_limit)`` since the neighbour list was built. Bonds broken at step k are stamped
    ``time + k * time_per_step``.

    ``hold_below`` (quasi-static relaxation; 0: off): a free particle no pair touches is held at rest,
    one touched by fewer than ``hold_below`` pairs does not rotate, and both are left out of the
    unbalanced force (see :func:`hold_rattlers`); a cluster of free particles joined to no fixed or
    prescribed one gets inertia relief (:func:`.floating.relieve_floating`).

    Returns ``(steps done, unbalanced-force ratio, new tension breaks, new shear breaks, rebuild due)``.
    The ratio is ``mean_free |F| / max(mean_contacts |F_c|, force_floor)`` (YADE's ``unbalancedForce``;
    the floor keeps it meaningful when an assembly unloads completely, e.g. after it cracks through).
    """
    new_tension = 0
    new_shear = 0
    ratio = np.inf
    rebuild = False
    steps = 0
    touches = np.zeros(x.shape[0], dtype=np.int64)
    for step in range(n_steps):
        force[:, :] = 0.0
        torque[:, :] = 0.0
        total, active, nt, ns = pair_forces(pi, pj, state, u0, props, shear, fn, break_time,
                                            x, v, w, r, young, force, torque, dt, time + step * time_per_step)
        new_tension += nt
        new_shear += ns
        if hold_below > 0:  # before hold_rattlers, so that the rattlers' left-out force is the relieved one
            relieve_floating(pi, pj, state, fn, shear, dof, hold_below, x, v, w, mass, inertia, external, force, torque,
                             touches)
        held, rattlers, rattling = hold_rattlers(hold_below, pi, pj, state, fn, shear, dof, external, v, w, force, torque,
                                                 touches)
        disp2, unbalanced, n_free = integrate(x, v, w, q, force, torque, external, mass, inertia, dof,
                                              v_prescribed, velocity_scale, alpha, dt, x_ref)
        if hold_below > 0:
            n_free -= held + rattlers
            unbalanced = max(unbalanced - rattling, 0.0)
        steps += 1
        if (step + 1) % check_every == 0 or step + 1 == n_steps:
            if n_free == 0 or unbalanced == 0.0:
                ratio = 0.0
            else:
                mean_contact = total / active if active > 0 else 0.0
                ratio = (unbalanced / n_free) / max(mean_contact, force_floor)
            if ratio < tolerance:
                break
        if disp2 > disp2_limit:
            rebuild = True
            break
    return steps, ratio, new_tension, new_shear, rebuild


@njit(cache=True)
def hold_rattlers(hold_below, pi, pj, state, fn, shear, dof, external, v, w, force, torque, touches):
    """Hold the loose free particles and stop the rolling of the under-constrained ones (rattlers).

    Returns ``(held, rattlers, sum of the rattlers' |F| [N])``: the loose ones held (their force is
    zeroed) and the under-constrained ones, whose force the caller leaves out of the unbalanced
    force too (as rattlers are left out of a packing's force balance: they carry no load).

    A pair touches its two particles when it is an intact bond or carries a force this step (``fn`` or
    ``shear`` non-zero, as :func:`pair_forces` leaves them). A free particle that no pair touches, under an external
    (fluid) force, has no equilibrium: the fictitious dynamics of a quasi-static relaxation would
    fling it away; it is held at rest (velocities zero, ``force = -external``, so that
    :func:`integrate` leaves it in place and adds nothing to the unbalanced force) until a neighbour
    touches it. One touched by fewer than ``hold_below`` pairs (``hold_below`` > 1) is a mechanism:
    the pairs carry no moment, so it rolls about one or two contact points under any tangential
    load and never settles; its rotation is held (``w = 0``, ``torque = 0``), while it still
    translates to its force balance (so it does not pin its bonds in place).
    """
    if hold_below <= 0:
        return 0, 0, 0.0
    touches[:] = 0
    for k in range(pi.shape[0]):
        if state[k] == 0 or fn[k] != 0.0 or shear[k, 0] != 0.0 or shear[k, 1] != 0.0 or shear[k, 2] != 0.0:
            touches[pi[k]] += 1
            touches[pj[k]] += 1
    held = 0
    rattlers = 0
    rattling = 0.0
    for i in range(touches.shape[0]):
        if dof[i] != 0 or touches[i] >= hold_below:
            continue
        for k in range(3):
            w[i, k] = 0.0
            torque[i, k] = 0.0
        if touches[i] == 0:
            for k in range(3):
                v[i, k] = 0.0
                force[i, k] = -external[i, k]
            held += 1
        else:
            f2 = 0.0
            for k in range(3):
                fk = force[i, k] + external[i, k]
                f2 += fk * fk
            rattling += np.sqrt(f2)
            rattlers += 1
    return held, rattlers, rattling


@njit(cache=True)
def stiffness_sums(pi, pj, state, u0, props, x, r, young, n_particles):
    """Per particle: translational stiffness ``K = sum max(kn, ks)`` [N/m] (bounds the stiffness of each
    degree of freedom, ``kn n_k^2 + ks (1 - n_k^2)``) and rotational stiffness ``Kr = sum ks r^2``
    [N m], over the pairs that carry force now (intact bonds and contacts pressed beyond their
    reference overlap)."""
    k_trans = np.zeros(n_particles)
    k_rot = np.zeros(n_particles)
    for k in range(pi.shape[0]):
        a = pi[k]
        b = pj[k]
        if state[k] != 0:
            d2 = (x[b, 0] - x[a, 0]) ** 2 + (x[b, 1] - x[a, 1]) ** 2 + (x[b, 2] - x[a, 2]) ** 2
            reach = r[a] + r[b] - u0[k]
            if d2 >= reach * reach:
                continue
        kn = normal_stiffness(young[a], r[a], young[b], r[b])
        ks = props[k, STIFFNESS_RATIO] * kn
        k_trans[a] += max(kn, ks)
        k_trans[b] += max(kn, ks)
        k_rot[a] += ks * r[a] * r[a]
        k_rot[b] += ks * r[b] * r[b]
    return k_trans, k_rot


@njit(cache=True)
def critical_step_and_speed(pi, pj, state, u0, props, x, r, young, mass, inertia, dof, v):
    """``(min sqrt(m/K) and sqrt(I/Kr) over the free particles with K > 0 [s] (inf if none), the largest
    particle speed [m/s])`` in one call: :func:`stiffness_sums` and the minimum over its sums, and
    ``max |v|`` with ``|v|^2`` summed as ``np.einsum("ij,ij->i", v, v)`` sums it here, ``(v0^2 + v2^2) + v1^2``
    (the same value to the bit as the numpy form it replaces, :meth:`DemMechanics.max_dt`)."""
    n = r.shape[0]
    k_trans, k_rot = stiffness_sums(pi, pj, state, u0, props, x, r, young, n)
    dt = np.inf
    for i in range(n):
        if dof[i] != 0:
            continue
        if k_trans[i] > 0:
            dt = min(dt, np.sqrt(mass[i] / k_trans[i]))
        if k_rot[i] > 0:
            dt = min(dt, np.sqrt(inertia[i] / k_rot[i]))
    speed2 = 0.0
    for i in range(v.shape[0]):
        s = (v[i, 0] * v[i, 0] + v[i, 2] * v[i, 2]) + v[i, 1] * v[i, 1]
        if s > speed2:
            speed2 = s
    return dt, np.sqrt(speed2)
