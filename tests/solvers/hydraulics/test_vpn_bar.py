"""Pressure in a bar of fluid: steady linear profile with two held faces, transient diffusion vs its series.

The bar is an all-fluid structured box (Kuhn-split hexahedra) 10 mm long, 20 cells, filled with
linear-compressibility water (constant dP/drho, so the pressure equation is linear). Expected
values: the linear profile between the held pressures, and the Fourier series of
P_t = D P_xx with P(0, t) = P1, P_x(L, t) = 0, where D = (dP/drho) rho k_eff / mu and the
effective permeability k_eff is the one the steady test measures on the same mesh.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn, create_vpn_implicit

LENGTH, NX = 1e-2, 20
P_HIGH, P_LOW = 2e5, 1e5
LINEAR_WATER = {"backend": "linear", "fluid": "water"}
MU = 1.0016e-3  # constant viscosity of water (solvers.fluids.model)


def bar_mesh(nx=NX):
    dx = LENGTH / nx
    return SharedMesh.structured_box([[0, 0, 0], [LENGTH, dx, dx]], (nx, 1, 1), solid=False)


def run(comp, end):
    while comp.time < end * (1 - 1e-12):
        comp.step(min(comp.max_dt(), end - comp.time))


def steady_state(nx=NX):
    mesh = bar_mesh(nx)
    comp = create_vpn({"liquid": LINEAR_WATER, "initial_pressure": 0.5 * (P_HIGH + P_LOW),
                       "boundary": {"xmin": {"kind": "pressure", "value": P_HIGH},
                                    "xmax": {"kind": "pressure", "value": P_LOW}}})
    comp.initialize(mesh, FieldStore())
    while True:  # explicit steps until the pressure stops changing (1e-9 of the drop over 1000 steps)
        before = comp.pressure.copy()
        for _ in range(1000):
            comp.step(comp.max_dt())
        if np.max(np.abs(comp.pressure - before)) < 1e-9 * (P_HIGH - P_LOW):
            return mesh, comp


def mass_flow_through(mesh, comp, x_cut):
    """Instantaneous liquid mass flow [kg/s] across the plane x = x_cut (pores split by centroid)."""
    flux = comp._rates()[0]
    x = mesh.centroids[mesh.fluid_cells, 0]
    xi, xj = x[comp._i], x[comp._j]
    return flux[(xi < x_cut) & (xj >= x_cut)].sum() - flux[(xj < x_cut) & (xi >= x_cut)].sum()


def effective_permeability(mesh, comp):
    """k_eff = Q mu L / (A dP) [m^2] from the volume flow Q through the mid-plane of the bar."""
    area = (mesh.box[1, 1] - mesh.box[0, 1]) * (mesh.box[1, 2] - mesh.box[0, 2])
    q = mass_flow_through(mesh, comp, 0.5 * LENGTH) / comp.liquid_density.mean()
    return q * MU * LENGTH / (area * (P_HIGH - P_LOW))


@pytest.fixture(scope="module")
def steady():
    mesh, comp = steady_state()
    return mesh, comp, effective_permeability(mesh, comp)


def test_steady_pressure_is_linear(steady):
    mesh, comp, _ = steady
    x = mesh.centroids[mesh.fluid_cells, 0]
    exact = P_HIGH + (P_LOW - P_HIGH) * x / LENGTH
    # O(dx) boundary layer: the half-channels to the held faces are not normal to them on Kuhn
    # tetrahedra (measured 1.1 % at 10 cells, 0.57 % at 20, 0.29 % expected at 40)
    assert np.max(np.abs(comp.pressure - exact)) < 0.01 * (P_HIGH - P_LOW)


def test_steady_flux_is_the_same_through_every_section(steady):
    mesh, comp, _ = steady
    flows = [mass_flow_through(mesh, comp, f * LENGTH) for f in (0.2, 0.4, 0.6, 0.8)]
    # exactly equal at steady state; the stopping test (1e-9 of the drop per 1000 steps) leaves a
    # residual transient measured at 1.4e-8 of the flow
    assert np.ptp(flows) < 1e-7 * abs(np.mean(flows))
    assert np.mean(flows) > 0


def test_effective_permeability_scales_with_the_cell_size_squared(steady):
    # the cubic law on a structured mesh: h ~ dx, so k ~ h^3 b / (L dx^2) ~ dx^2; measured k/dx^2 = 0.0369
    _, _, k = steady
    dx = LENGTH / NX
    assert k / dx**2 == pytest.approx(0.0369, rel=0.01)  # regression value of this mesh, 1 % to allow refactoring noise


@pytest.mark.slow
def test_effective_permeability_converges_with_resolution():
    # k_eff / dx^2 approaches a constant (the bulk value) as the held-face boundary layer shrinks, O(dx)
    ratios = []
    for nx in (10, 20, 40):
        mesh, comp = steady_state(nx)
        ratios.append(effective_permeability(mesh, comp) / (LENGTH / nx) ** 2)
    d1, d2 = abs(ratios[1] - ratios[0]), abs(ratios[2] - ratios[1])
    assert d2 < 0.6 * d1  # at least ~first-order convergence of the ratio


def series_solution(x, t, diffusivity, terms=400):
    """P(x, t) for P(x, 0) = P_LOW, P(0, t) = P_HIGH, P_x(L, t) = 0 (Carslaw & Jaeger, §3.3)."""
    total = np.zeros_like(x)
    for n in range(terms):
        lam = (2 * n + 1) * np.pi / (2 * LENGTH)
        total += 4 / ((2 * n + 1) * np.pi) * np.sin(lam * x) * np.exp(-lam * lam * diffusivity * t)
    return P_HIGH - (P_HIGH - P_LOW) * total


@pytest.mark.parametrize("factory", [create_vpn, create_vpn_implicit], ids=["vpn", "vpn_implicit"])
def test_transient_diffusion_matches_series(steady, factory):
    _, _, k = steady
    mesh = bar_mesh()
    comp = factory({"liquid": LINEAR_WATER, "initial_pressure": P_LOW,
                    "boundary": {"xmin": {"kind": "pressure", "value": P_HIGH}}})
    comp.initialize(mesh, FieldStore())
    c2 = comp.liquid.dpressure_ddensity(1000.0, 293.15)
    diffusivity = c2 * comp.liquid_density.mean() * k / MU
    x = mesh.centroids[mesh.fluid_cells, 0]
    for tau in (0.05, 0.1, 0.2, 0.5):  # t D / L^2
        end = tau * LENGTH**2 / diffusivity
        if factory is create_vpn:
            run(comp, end)
        else:  # 1000 backward-Euler steps per unit of tau: first-order time error below 0.5 % at tau = 0.05
            while comp.time < end * (1 - 1e-12):
                comp.step(min(1e-3 * LENGTH**2 / diffusivity, end - comp.time))
        error = np.max(np.abs(comp.pressure - series_solution(x, comp.time, diffusivity))) / (P_HIGH - P_LOW)
        assert error < 0.02, f"tau = {tau}: {error:.4f}"  # the 2 %; measured <= 1.5 % (front resolution at small tau)
