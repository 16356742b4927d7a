"""Thermal properties as pure array functions: the homogenised pore fluid (paper eq. 4–7), the
volume averages of the equivalent solid (eq. 13–14) and the per-cell heat capacity and conductivity.

Units: density [kg/m^3], conductivity [W/(m K)], specific heat [J/(kg K)], volumetric heat
capacity rho c_p [J/(m^3 K)].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from cosim.mesh import FLUID, SOLID
from solvers.thermal.advection_kernels import capacity_inflow_kernel


def homogenised_fluid(liquid_fraction, liquid_density, gas_density, liquid_conductivity, gas_conductivity,
                      liquid_heat_capacity, gas_heat_capacity, heat_capacity_average: str = "volume"):
    """Effective properties of a two-phase pore fluid, volume-averaged over the phases (paper §2.3.1).

    With :math:`\\alpha_l` the liquid and :math:`\\alpha_g = 1 - \\alpha_l` the gas volume fraction:

    .. math::

        \\rho_{eff} = \\alpha_l \\rho_l + \\alpha_g \\rho_g, \\qquad
        \\lambda_{eff} = \\alpha_l \\lambda_l + \\alpha_g \\lambda_g, \\qquad
        c_{p,eff} = \\alpha_l c_{p,l} + \\alpha_g c_{p,g} \\quad \\text{(eq. 5, ``"volume"``)}

    or, with ``heat_capacity_average="mass"``, the energy-consistent
    :math:`c_{p,eff} = (\\alpha_l \\rho_l c_{p,l} + \\alpha_g \\rho_g c_{p,g}) / \\rho_{eff}`, for which
    :math:`\\rho_{eff} c_{p,eff}` is the volume average of :math:`\\rho c_p`.

    Returns ``(density, conductivity, heat_capacity)`` arrays broadcast over the inputs.
    """
    al = np.clip(np.asarray(liquid_fraction, dtype=np.float64), 0.0, 1.0)
    ag = 1.0 - al
    rho = al * liquid_density + ag * gas_density
    lam = al * liquid_conductivity + ag * gas_conductivity
    if heat_capacity_average == "volume":
        cp = al * liquid_heat_capacity + ag * gas_heat_capacity
    elif heat_capacity_average == "mass":
        cp = (al * liquid_density * liquid_heat_capacity + ag * gas_density * gas_heat_capacity) / rho
    else:
        raise ValueError(f"heat_capacity_average must be 'volume' or 'mass', got {heat_capacity_average!r}")
    return np.broadcast_to(rho, np.shape(lam)).copy(), lam, np.broadcast_to(cp, np.shape(lam)).copy()


def homogenised_fluid_cells(liquid_fraction, liquid_density, gas_density, liquid_conductivity, gas_conductivity,
                            liquid_heat_capacity, gas_heat_capacity, heat_capacity_average: str = "volume"):
    """``(lam, rho c_p, c_p)`` (V,) per pore of :func:`homogenised_fluid` for per-pore arrays (V,) of the
    fraction and densities and scalar phase constants: one compiled pass, the same products and sums as
    the array form (the product ``rho * c_p`` after it), so the same values bit for bit; other inputs
    (scalars, broadcast shapes) take the array form."""
    arrays = [np.asarray(a) for a in (liquid_fraction, liquid_density, gas_density)]
    scalars = (liquid_conductivity, gas_conductivity, liquid_heat_capacity, gas_heat_capacity)
    if heat_capacity_average in ("volume", "mass") and all(isinstance(c, (int, float)) for c in scalars) \
            and all(a.dtype == np.float64 and a.ndim == 1 and a.shape == arrays[0].shape for a in arrays):
        return _homogenised_fluid_cells(*(np.ascontiguousarray(a) for a in arrays), *(float(c) for c in scalars),
                                        heat_capacity_average == "mass")
    rho, lam, cp = homogenised_fluid(*arrays, *scalars, heat_capacity_average)
    n = np.shape(lam)
    return tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (lam, rho * cp, np.broadcast_to(cp, n)))


@njit(cache=True, error_model="numpy")
def _homogenised_fluid_cells(fraction, rho_l, rho_g, lam_l, lam_g, cp_l, cp_g, mass):
    n = fraction.shape[0]
    lam, rho_cp, cp = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        al = fraction[i]  # np.clip(al, 0, 1): NaN and -0.0 kept
        if al < 0.0:
            al = 0.0
        elif al > 1.0:
            al = 1.0
        ag = 1.0 - al
        rho = al * rho_l[i] + ag * rho_g[i]
        lam[i] = al * lam_l + ag * lam_g
        c = (al * rho_l[i] * cp_l + ag * rho_g[i] * cp_g) / rho if mass else al * cp_l + ag * cp_g
        cp[i] = c
        rho_cp[i] = rho * c
    return lam, rho_cp, cp


@dataclass(frozen=True)
class EffectiveProperties:
    """Volume averages of phase properties over a specimen (paper eq. 14) and eq. 13's diffusivity."""

    thermal_conductivity: float  #: lambda_eff [W/(m K)]
    heat_capacity: float  #: c_p,eff [J/(kg K)]
    density: float  #: rho_eff [kg/m^3]

    @property
    def diffusivity(self) -> float:
        """:math:`\\alpha_{eqv} = \\lambda_{eff} / (c_{p,eff} \\rho_{eff})` [m^2/s] (eq. 13)."""
        return self.thermal_conductivity / (self.heat_capacity * self.density)


def volume_averages(volumes, conductivity, heat_capacity, density) -> EffectiveProperties:
    """Eq. 14: :math:`\\lambda_{eff} = \\frac{1}{V_r}\\sum_k \\lambda_k V_k`, likewise
    :math:`c_{p,eff}` and :math:`\\rho_{eff}`; ``volumes`` [m^3] of the phases (or cells)."""
    v = np.asarray(volumes, dtype=np.float64)
    total = v.sum()
    return EffectiveProperties(
        float(np.dot(v, conductivity) / total), float(np.dot(v, heat_capacity) / total), float(np.dot(v, density) / total)
    )


def solid_for_targets(porosity, target: EffectiveProperties, fluid_conductivity, fluid_heat_capacity, fluid_density):
    """Solid-phase values whose eq.-14 volume averages with a pore fluid of volume fraction
    ``porosity`` give ``target``: :math:`x_s = (x_{eff} - \\phi x_f) / (1 - \\phi)` for each of
    :math:`\\lambda, c_p, \\rho`. Raises ValueError when a value would not be positive.

    Returns ``(conductivity, heat_capacity, density)`` of the solid.
    """
    phi = float(porosity)
    if not 0.0 <= phi < 1.0:
        raise ValueError(f"porosity must lie in [0, 1), got {phi}")
    values = {
        "thermal_conductivity": (target.thermal_conductivity - phi * fluid_conductivity) / (1 - phi),
        "heat_capacity": (target.heat_capacity - phi * fluid_heat_capacity) / (1 - phi),
        "density": (target.density - phi * fluid_density) / (1 - phi),
    }
    for name, value in values.items():
        if value <= 0:
            limit = getattr(target, name) / {"thermal_conductivity": fluid_conductivity, "heat_capacity": fluid_heat_capacity,
                                              "density": fluid_density}[name]
            raise ValueError(
                f"no positive solid {name} gives the target at porosity {phi:.4f}: the fluid alone exceeds it "
                f"(eq. 14 needs porosity < {limit:.4f})"
            )
    return values["thermal_conductivity"], values["heat_capacity"], values["density"]


def particle_solid_volumes(mesh, n_particles: int | None = None) -> np.ndarray:
    """Per particle, the volume of its SOLID cells (P,) [m^3]."""
    solid = mesh.cell_kind == SOLID
    n = int(mesh.cell_particle[solid].max()) + 1 if n_particles is None and np.any(solid) else int(n_particles or 0)
    return np.bincount(mesh.cell_particle[solid], weights=mesh.volumes[solid], minlength=n)


def solid_density_factor(mesh, reference_volumes) -> np.ndarray:
    r"""Per cell, the factor on the solid density that keeps each particle's mass as its cells change volume.

    A sphere that shrinks or swells (thermally, :math:`r = r_0 (1 + \beta (T - T_{ref}))`) keeps its
    mass: its density is :math:`\rho_0 V_{p,0} / V_p` with :math:`V_p` the volume of its solid cells
    now and :math:`V_{p,0}` at the start, so the heat capacity :math:`\rho c_p V_p` of the particle
    does not change, through a motion and through a remesh. (At a fixed :math:`\rho c_p` a sphere
    cooled by 1 K with :math:`\beta = 8.3 \cdot 10^{-4}` /K loses 0.25% of its volume and would be
    reheated by 0.25% of its absolute temperature, 0.9 K at 370 K.)

    ``reference_volumes`` (P,) [m^3]: :func:`particle_solid_volumes` of the initial mesh. Returns
    :math:`V_{p,0} / V_p` in SOLID cells and 1 elsewhere (everywhere when ``reference_volumes`` is None).
    """
    if reference_volumes is None:
        return np.ones(mesh.n_cells)
    # one compiled pass each for the particles' volumes (bincount's sums, in its order) and the factors
    return _solid_density_factor(mesh.cell_kind == SOLID, mesh.cell_particle, np.asarray(mesh.volumes, dtype=np.float64),
                                 np.ascontiguousarray(reference_volumes, dtype=np.float64))


@njit(cache=True, error_model="numpy")
def _solid_density_factor(solid, particle, volumes, ref):
    """:func:`solid_density_factor`: each SOLID cell's :math:`V_{p,0} / V_p` (1 where either is not
    positive, everywhere where a particle index is past ``ref``), 1 in the other cells."""
    n = solid.shape[0]
    factor = np.ones(n)
    now = np.zeros(ref.shape[0])
    for i in range(n):
        if solid[i]:
            if particle[i] >= ref.shape[0]:
                return factor  # more particles than reference volumes: no factor
            now[particle[i]] += volumes[i]
    for i in range(n):
        if solid[i]:
            p = particle[i]
            if ref[p] > 0 and now[p] > 0:
                factor[i] = ref[p] / now[p]
    return factor


def cell_properties(solid_lam, solid_rho_c, fluid_cells, fluid_lam, fluid_rho_c, fluid_cp, mass_reference, volumes):
    """(lam, rho_c, cp) per cell (M,): ``solid_lam``, ``solid_rho_c`` (M,) outside the FLUID cells
    ``fluid_cells`` (V,), there the pores' ``fluid_lam`` [W/(m K)], ``fluid_rho_c`` [J/(m^3 K)] and
    ``fluid_cp`` [J/(kg K)] (V,) (cp 0 elsewhere); rho_c times :math:`V_{ref} / V` where
    ``mass_reference`` (M,) [m^3] is finite and the volume positive (a cell keeping its mass;
    ``mass_reference`` None: nowhere). One compiled pass: the values of
    :func:`fluid_cell_properties` and the mass factor's product, bit for bit."""
    held = mass_reference is not None
    ref = np.ascontiguousarray(mass_reference, dtype=np.float64) if held else np.zeros(0)
    return _cell_properties(np.asarray(solid_lam, dtype=np.float64), np.asarray(solid_rho_c, dtype=np.float64),
                            np.asarray(fluid_cells, dtype=np.int64), np.ascontiguousarray(fluid_lam, dtype=np.float64),
                            np.ascontiguousarray(fluid_rho_c, dtype=np.float64), np.ascontiguousarray(fluid_cp, dtype=np.float64),
                            held, ref, np.asarray(volumes, dtype=np.float64))


@njit(cache=True, error_model="numpy")
def _cell_properties(solid_lam, solid_rho_c, fluid_cells, fluid_lam, fluid_rho_c, fluid_cp, held, ref, volumes):
    """:func:`cell_properties` in one pass over the pores and one over the cells."""
    lam = solid_lam.copy()
    rho_c = solid_rho_c.copy()
    cp = np.zeros(lam.shape[0])
    for v in range(fluid_cells.shape[0]):
        c = fluid_cells[v]
        lam[c] = fluid_lam[v]
        rho_c[c] = fluid_rho_c[v]
        cp[c] = fluid_cp[v]
    if held:
        for i in range(lam.shape[0]):
            if np.isfinite(ref[i]) and volumes[i] > 0:
                rho_c[i] *= ref[i] / volumes[i]
    return lam, rho_c, cp


def solid_cell_properties(mesh, materials, specimen_material=None):
    """Conductivity [W/(m K)] and volumetric heat capacity rho c_p [J/(m^3 K)] of every SOLID cell
    from its particle's material, as (M,) arrays (NaN in fluid cells).

    ``materials[k]`` has ``thermal_conductivity``, ``heat_capacity``, ``density``;
    ``specimen_material[p]`` is particle p's material index (all 0 when None).
    """
    m = mesh.n_cells
    lam = np.full(m, np.nan)
    rho_c = np.full(m, np.nan)
    solid = mesh.cell_kind == SOLID
    if not np.any(solid):
        return lam, rho_c
    if not materials:
        raise ValueError("thermal: the mesh has solid cells but no [materials] were given")
    table_lam = np.array([mat.thermal_conductivity for mat in materials], dtype=np.float64)
    table_rc = np.array([mat.density * mat.heat_capacity for mat in materials], dtype=np.float64)
    particle = mesh.cell_particle[solid]
    index = np.zeros(len(particle), dtype=np.int64) if specimen_material is None else np.asarray(specimen_material)[particle]
    if index.max() >= len(materials):
        raise ValueError(f"thermal: a particle has material {int(index.max())}, only {len(materials)} materials are given")
    lam[solid] = table_lam[index]
    rho_c[solid] = table_rc[index]
    return lam, rho_c


def fluid_cell_properties(mesh, lam, rho_c, fluid_conductivity, fluid_volumetric_heat_capacity):
    """Fill the FLUID cells of ``lam`` and ``rho_c`` (M,) in place with per-pore values (V,) (or scalars)."""
    fluid = mesh.cell_kind == FLUID
    if np.any(fluid):
        lam[fluid] = np.broadcast_to(fluid_conductivity, (int(fluid.sum()),)) if np.ndim(fluid_conductivity) else fluid_conductivity
        rho_c[fluid] = (np.broadcast_to(fluid_volumetric_heat_capacity, (int(fluid.sum()),))
                        if np.ndim(fluid_volumetric_heat_capacity) else fluid_volumetric_heat_capacity)
    return lam, rho_c


class AdvectedPhase(NamedTuple):
    """One fluid phase advected by its own mass fluxes (or the homogenised mixture by the total ones).

    Each phase is upwinded by the direction of its own flux: the enthalpy a channel carries is
    :math:`\\sum_k |\\dot m_k|\\, c_{p,k}(u_k)\\, T_{u_k}` over the phases k, :math:`u_k` the upwind
    cell of phase k (liquid and gas may flow in opposite directions through one channel). Signs as in
    :func:`capacity_inflow`; a flux None (or empty) carries nothing."""

    specific_heat: np.ndarray  #: (M,) [J/(kg K)] of the phase in each cell (0 in solid cells)
    channel: np.ndarray | None = None  #: (C,) [kg/s] face channels, first to second cell
    contact: np.ndarray | None = None  #: (K,) [kg/s] contact channels, first to second pore
    boundary: np.ndarray | None = None  #: (G,) [kg/s] boundary faces, positive out of the specimen


def capacity_inflow(mesh, specific_heat, channel_flux=None, contact_flux=None, boundary_flux=None) -> np.ndarray:
    """Net inflow of heat capacity (M,) [W/K] into every cell by the upwind mass fluxes.

    For each channel and contact channel c with mass flow rate :math:`\\dot m_c` [kg/s] (signs as in
    :func:`solvers.thermal.advection_operator.upwind_advection_operator`), upwind cell u and
    downwind cell w, and each boundary face j of cell b(j) with :math:`\\dot m_j` [kg/s] positive out
    of the specimen:

    .. math:: d_i = \\sum_{c:\\,w(c)=i} |\\dot m_c|\\, c_{p,u(c)} - \\sum_{c:\\,u(c)=i} |\\dot m_c|\\, c_{p,i}
              - \\sum_{j:\\,b(j)=i} \\dot m_j\\, c_{p,i}

    (``specific_heat`` (M,) [J/(kg K)], zero in solid cells). Its time integral is the change of a
    pore's heat capacity :math:`c_p M` when the pore masses change by the net inflow of these fluxes
    (the pore network's own mass balance); :math:`\\mathrm{diag}(d)` turns the upwind operator of the
    temperature form, :math:`C\\,dT/dt = \\sum_{in} |\\dot m| c_{p,u} (T_u - T_i)`, into that of the
    conservative form :math:`d(CT)/dt = \\sum_{in} |\\dot m| c_{p,u} T_u - \\sum_{out} |\\dot m| c_{p,i} T_i`.
    One phase (or the mixture); :func:`phase_capacity_inflow` sums the phases.
    """
    cp = np.asarray(specific_heat, dtype=np.float64)
    empty = np.zeros(0)
    channel = np.asarray(channel_flux, dtype=np.float64) if channel_flux is not None and len(channel_flux) else empty
    contact = np.asarray(contact_flux, dtype=np.float64) if contact_flux is not None and len(contact_flux) else empty
    boundary = np.asarray(boundary_flux, dtype=np.float64) if boundary_flux is not None and len(boundary_flux) else empty
    # one compiled pass: d_i = sum of the inflows' |m| c_p,u minus the outflows', in the order of the channels
    # (face channels, then contact channels), as bincount sums them (solvers/thermal/advection_kernels.py)
    return capacity_inflow_kernel(mesh.n_cells, cp, mesh.face_cells, mesh.channel_face, channel, mesh.fluid_cells,
                                  mesh.contact_channel_vp, contact, mesh.boundary_cell, boundary,
                                  bool(len(channel) or len(contact)), bool(len(boundary)))


def phase_capacity_inflow(mesh, phases) -> np.ndarray:
    """:func:`capacity_inflow` summed over ``phases`` (:class:`AdvectedPhase`), each upwinded by its own flux.

    With two phases, :math:`d_i = \\sum_k \\big(\\sum_{c:\\,w_k(c)=i} |\\dot m_{k,c}|\\, c_{p,k,u_k(c)} -
    \\sum_{c:\\,u_k(c)=i} |\\dot m_{k,c}|\\, c_{p,k,i} - \\sum_{j:\\,b(j)=i} \\dot m_{k,j}\\, c_{p,k,i}\\big)`:
    with constant phase specific heats its time integral is the change of a pore's heat capacity
    :math:`\\sum_k c_{p,k} M_k` (the ``"mass"`` average's :math:`\\rho c_p V`) when each phase's mass
    changes by the net inflow of its own fluxes (the network's per-phase mass balance). A single
    phase gives :func:`capacity_inflow` bit for bit.
    """
    d = None
    for phase in phases:
        part = capacity_inflow(mesh, phase.specific_heat, phase.channel, phase.contact, phase.boundary)
        d = part if d is None else d + part
    return np.zeros(mesh.n_cells) if d is None else d
