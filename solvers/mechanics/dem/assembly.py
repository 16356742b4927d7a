"""Setting up a bonded assembly for the DEM: per-sphere constants, the pair table, boundary groups.

Pure functions of the specimen, the materials and the options; :class:`.component.DemMechanics`
calls them once at construction (and :func:`pair_constants` again for each new contact candidate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.specimen import overlapping_pairs

from .contact_law import COHESION, FRICTION, PAIR_CONSTANTS, STIFFNESS_RATIO, TENSILE_STRENGTH
from .neighbours import pair_keys

#: degrees of freedom of a boundary group's particles (the kernels' ``dof``)
DOF = {"free": 0, "fixed": 1, "velocity": 2}
#: the pair ``state`` of the kernels
INTACT_BOND, NEVER_BONDED = 0, 3


@dataclass
class SphereConstants:
    """Material constants per sphere (P,), from its material's :class:`cosim.materials.Material`."""

    young: np.ndarray  #: contact modulus E_c [Pa]
    stiffness_ratio: np.ndarray  #: nu_c = ks / kn [-]
    friction: np.ndarray  #: tan of the friction angle [-]
    cohesion: np.ndarray  #: bond cohesion C [Pa]
    tensile_strength: np.ndarray  #: bond tensile strength T [Pa]
    thermal_expansion: np.ndarray  #: linear expansion coefficient beta [1/K]
    density: np.ndarray  #: [kg/m^3]


def sphere_constants(materials, index) -> SphereConstants:
    """Each sphere's constants from ``materials[index[p]]``; ValueError (one line) naming a material
    that lacks one or an index without a material."""
    index = np.asarray(index, dtype=np.int64)
    if len(index) and index.max() >= len(materials):
        raise ValueError(f"mechanics: sphere material index {int(index.max())} but only {len(materials)} materials given")

    def per_sphere(attr):
        values = [getattr(m, attr, None) for m in materials]
        if any(v is None for v in values):
            raise ValueError(f"mechanics: material {values.index(None)} lacks {attr!r}, which the DEM needs")
        return np.array(values, dtype=np.float64)[index]

    return SphereConstants(
        young=per_sphere("young_modulus"), stiffness_ratio=per_sphere("stiffness_ratio"),
        friction=np.tan(np.radians(per_sphere("friction_angle"))), cohesion=per_sphere("cohesion"),
        tensile_strength=per_sphere("tensile_strength"), thermal_expansion=per_sphere("thermal_expansion"),
        density=per_sphere("density"))


def pair_constants(constants: SphereConstants, i, j) -> np.ndarray:
    """The kernels' pair table (N, PAIR_CONSTANTS) of the pairs ``(i, j)``, columns named in
    :mod:`.contact_law`: the mean ``nu_c`` of the two spheres and the smaller friction, cohesion
    and tensile strength (YADE's CohFrictMat)."""
    c = constants
    table = np.empty((len(i), PAIR_CONSTANTS))
    table[:, STIFFNESS_RATIO] = 0.5 * (c.stiffness_ratio[i] + c.stiffness_ratio[j])
    table[:, FRICTION] = np.minimum(c.friction[i], c.friction[j])
    table[:, COHESION] = np.minimum(c.cohesion[i], c.cohesion[j])
    table[:, TENSILE_STRENGTH] = np.minimum(c.tensile_strength[i], c.tensile_strength[j])
    return table


@dataclass
class PersistentPairs:
    """The pairs the DEM keeps for the whole run, sorted by key: the bonds, then the unbonded pairs
    that overlap initially (so that their reference overlap is kept)."""

    pi: np.ndarray  #: (N,) first sphere
    pj: np.ndarray  #: (N,) second sphere (i < j)
    state: np.ndarray  #: (N,) int8: INTACT_BOND or NEVER_BONDED
    keys: np.ndarray  #: (N,) sorted pair keys
    bond_slot: np.ndarray  #: (B,) row of each specimen bond


def persistent_pairs(bonds, positions, radii) -> PersistentPairs:
    """:class:`PersistentPairs` of a specimen; ValueError if it lists a bond twice."""
    n = len(radii)
    bonds = np.sort(np.asarray(bonds).astype(np.int64), axis=1)
    bond_keys = pair_keys(bonds[:, 0], bonds[:, 1], n)
    overlap = overlapping_pairs(positions, radii)
    extra = overlap[~np.isin(pair_keys(overlap[:, 0], overlap[:, 1], n), bond_keys)]
    pairs = np.concatenate([bonds, extra])
    state = np.concatenate([np.full(len(bonds), INTACT_BOND, np.int8), np.full(len(extra), NEVER_BONDED, np.int8)])
    keys = pair_keys(pairs[:, 0], pairs[:, 1], n)
    order = np.argsort(keys, kind="stable")
    if len(np.unique(keys)) != len(keys):
        raise ValueError("mechanics: the specimen lists a bond twice")
    pairs = pairs[order]
    return PersistentPairs(np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1]), state[order],
                           keys[order], np.argsort(order)[: len(bonds)])


@dataclass
class BoundaryGroups:
    """Particles held by the options' ``boundaries``: each group's indices, and per particle its
    degree of freedom (:data:`DOF`) and prescribed velocity [m/s]."""

    groups: dict  #: name -> particle indices
    dof: np.ndarray  #: (P,) int8
    v_prescribed: np.ndarray  #: (P, 3) [m/s]


def boundary_groups(boundaries, positions, radii, box) -> BoundaryGroups:
    """The groups of ``boundaries`` (DEM options): by ``indices``, or the particles within
    ``thickness`` (default the largest radius) of a box face ``region``; ValueError (one line) for a
    missing particle or an empty group."""
    n = len(radii)
    dof, v_prescribed, groups = np.zeros(n, np.int8), np.zeros((n, 3)), {}
    for k, b in enumerate(boundaries):
        name = b.name or b.region or f"group{k}"
        if b.indices is not None:
            idx = np.asarray(b.indices, dtype=np.int64)
            if len(idx) and idx.max() >= n:
                raise ValueError(f"mechanics.boundaries[{k}].indices: particle {int(idx.max())} does not exist (P = {n})")
        else:
            axis = "xyz".index(b.region[0])
            thickness = float(np.max(radii)) if b.thickness is None else b.thickness
            if b.region.endswith("min"):
                sel = positions[:, axis] - radii <= box[0, axis] + thickness
            else:
                sel = positions[:, axis] + radii >= box[1, axis] - thickness
            idx = np.flatnonzero(sel)
        if len(idx) == 0:
            raise ValueError(f"mechanics.boundaries[{k}] ({name}): selects no particle; increase thickness")
        groups[name] = idx
        dof[idx] = DOF[b.kind]
        v_prescribed[idx] = b.velocity if b.kind == "velocity" else 0.0
    return BoundaryGroups(groups, dof, v_prescribed)
