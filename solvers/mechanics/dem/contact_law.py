"""The contact law of the bonded DEM (YADE's CohFrictMat, Nitka & Tejchman), as pure functions.

Every function works on scalars (and on numpy arrays where it is plain arithmetic); the numba
kernels in :mod:`.kernels` call the scalar forms. Conventions: ``u`` is the overlap
``ra + rb - |xb - xa|`` [m], positive when the spheres interpenetrate; ``u0`` is the reference
overlap, the overlap in which the pair is stress-free (the initial overlap of a bond, kept after
it breaks; zero for a contact that forms later); normal forces are positive in compression.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: columns of the kernels' pair table ``props`` (N, PAIR_CONSTANTS): ks/kn [-], tan of the friction
#: angle [-], bond cohesion C [Pa], bond tensile strength T [Pa] (module constants, so numba
#: compiles them in)
STIFFNESS_RATIO, FRICTION, COHESION, TENSILE_STRENGTH = 0, 1, 2, 3
PAIR_CONSTANTS = 4


@njit(cache=True)
def normal_stiffness(young_a, radius_a, young_b, radius_b):
    """Normal contact stiffness [N/m] (YADE ``Ip2_CohFrictMat_CohFrictMat_CohFrictPhys``).

    .. math:: k_n = \\frac{2 E_a R_a E_b R_b}{E_a R_a + E_b R_b}

    which for one material is ``kn = E_c 2 Ra Rb / (Ra + Rb)``. E [Pa], R [m].
    """
    return 2.0 * young_a * radius_a * young_b * radius_b / (young_a * radius_a + young_b * radius_b)


def shear_stiffness_ratio(ratio_a, ratio_b):
    """``ks / kn`` [-] of a pair: the mean of the two materials' ``nu_c`` (YADE); ``ks = nu_c kn``."""
    return 0.5 * (np.asarray(ratio_a) + np.asarray(ratio_b))


@njit(cache=True)
def tensile_bond_strength(tensile_stress, radius_min):
    """Largest tensile normal force of a bond [N]: ``Fn_max = T Rmin^2``; T [Pa], Rmin [m]."""
    return tensile_stress * radius_min * radius_min


@njit(cache=True)
def shear_bond_strength(cohesion, radius_min, friction_coefficient, normal_force):
    """Largest shear force of a bond [N]: ``Fs_max = C Rmin^2 + mu Fn``.

    C [Pa], Rmin [m], mu = tan(friction angle) [-], Fn [N] positive in compression (YADE's
    ``shearAdhesion + Fn tan(phi)``; a tensile Fn lowers the shear strength).
    """
    return cohesion * radius_min * radius_min + friction_coefficient * normal_force


@njit(cache=True)
def normal_force(stiffness, overlap, reference_overlap):
    """``Fn = kn (u - u0)`` [N], positive in compression; kn [N/m], u, u0 [m]."""
    return stiffness * (overlap - reference_overlap)


def thermal_radius(radius0, expansion, temperature, reference_temperature):
    """``r = r0 (1 + beta (T_p - T_ref))`` [m]; beta [1/K], T [K]."""
    return np.asarray(radius0) * (1.0 + np.asarray(expansion) * (np.asarray(temperature) - reference_temperature))


def sphere_mass(density, radius):
    """``m = rho 4/3 pi r^3`` [kg] (a sphere's full volume, overlaps not subtracted, as in YADE)."""
    return np.asarray(density) * 4.0 / 3.0 * np.pi * np.asarray(radius) ** 3


def sphere_inertia(mass, radius):
    """Moment of inertia of a solid sphere ``I = 2/5 m r^2`` [kg m^2]."""
    return 0.4 * np.asarray(mass) * np.asarray(radius) ** 2


def critical_time_step(mass, stiffness):
    """``dt_crit = sqrt(m / K)`` [s] with K the summed stiffness on the degree of freedom [N/m].

    YADE's GlobalStiffnessTimeStepper; for leapfrog on one mass-spring the true limit is
    ``2 sqrt(m/K)``, and ``sqrt(2)`` times ``sqrt(m/K)`` bounds it from below on any network of
    equal masses (Gershgorin), so ``safety = 0.8`` leaves margin.
    """
    return np.sqrt(np.asarray(mass) / np.asarray(stiffness))


def restitution_coefficient(damping):
    """Restitution of a linear-spring collision under Cundall local damping [-].

    Approach: force and velocity opposed, the force is scaled by (1 + a), an effective stiffness
    k(1 + a); rebound: force and velocity aligned, stiffness k(1 - a). Equating the spring energy at
    the turning point, ``m v0^2 = k (1 + a) x^2`` and ``m v1^2 = k (1 - a) x^2``, so

    .. math:: e = v_1 / v_0 = \\sqrt{(1 - \\alpha_d) / (1 + \\alpha_d)}

    (0.92296 at alpha_d = 0.08). Exact in the centre-of-mass frame of a head-on collision.
    """
    return np.sqrt((1.0 - damping) / (1.0 + damping))


def contact_duration(effective_mass, stiffness, damping=0.0):
    """Duration of a linear-spring collision [s]: two quarter periods of the two effective stiffnesses.

    .. math:: t_c = \\frac{\\pi}{2}\\left(\\sqrt{\\frac{m}{k(1+\\alpha_d)}} + \\sqrt{\\frac{m}{k(1-\\alpha_d)}}\\right)

    which is ``pi sqrt(m_eff / kn)`` without damping. m [kg], k [N/m].
    """
    m, k = effective_mass, stiffness
    return 0.5 * np.pi * (np.sqrt(m / (k * (1.0 + damping))) + np.sqrt(m / (k * (1.0 - damping))))


def spring_energy(normal_force, shear_force, normal_stiffness, shear_stiffness):
    """Elastic energy stored in linear contact springs [J]: ``sum Fn^2 / (2 kn) + |Fs|^2 / (2 ks)``.

    Fn [N] (C,), Fs [N] (C, 3), kn, ks [N/m] (C,); a pair with ``ks = 0`` stores no shear energy.
    """
    fs2 = np.sum(np.asarray(shear_force) ** 2, axis=1)
    ks = np.asarray(shear_stiffness, dtype=np.float64)
    shear = np.divide(fs2, ks, out=np.zeros_like(fs2), where=ks > 0)
    return 0.5 * float(np.sum(np.asarray(normal_force) ** 2 / normal_stiffness) + np.sum(shear))


@njit(cache=True)
def pair_stress_sum(x, pi, pj, fn, shear):
    """``sum_c f_c (x) l_c`` (3, 3) of the pairs ``pi -> pj`` at positions ``x``: branch ``l = x[pj] - x[pi]``,
    force ``fn l/|l| + shear`` (the pair forces of :func:`love_weber_stress`), in one pass (the nine sums in
    registers; each is added to in pair order, as before)."""
    s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
    for c in range(pi.shape[0]):
        a, b = pi[c], pj[c]
        l0 = x[b, 0] - x[a, 0]
        l1 = x[b, 1] - x[a, 1]
        l2 = x[b, 2] - x[a, 2]
        norm = np.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        f0 = fn[c] * (l0 / norm) + shear[c, 0]
        f1 = fn[c] * (l1 / norm) + shear[c, 1]
        f2 = fn[c] * (l2 / norm) + shear[c, 2]
        s00 += f0 * l0
        s01 += f0 * l1
        s02 += f0 * l2
        s10 += f1 * l0
        s11 += f1 * l1
        s12 += f1 * l2
        s20 += f2 * l0
        s21 += f2 * l1
        s22 += f2 * l2
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = s00, s01, s02
    out[1, 0], out[1, 1], out[1, 2] = s10, s11, s12
    out[2, 0], out[2, 1], out[2, 2] = s20, s21, s22
    return out


def love_weber_stress(branch, contact_force, volume):
    """Average stress of an assembly [Pa], tension positive (Love-Weber).

    .. math:: \\sigma = -\\frac{1}{V} \\sum_c \\mathbf{f}_c \\otimes \\mathbf{l}_c

    ``branch`` (C, 3) the vectors ``xb - xa`` [m], ``contact_force`` (C, 3) the force on b by a [N]
    (compressive contacts push b along +l, giving negative = compressive stress), V [m^3].
    """
    branch = np.asarray(branch, dtype=np.float64).reshape(-1, 3)
    force = np.asarray(contact_force, dtype=np.float64).reshape(-1, 3)
    return -(force.T @ branch) / volume
