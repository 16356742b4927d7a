"""Unit tests of the thermal properties (paper eq. 4–7, 13–14), options and the component contract."""

import numpy as np
import pytest

from cosim.component import BuildContext, Component
from cosim.materials import Material
from cosim.mesh import FLUID, SharedMesh
from cosim.specimen import Specimen
from solvers.thermal import create_fem, create_fvm, parse_options
from solvers.thermal.properties import (
    EffectiveProperties,
    homogenised_fluid,
    solid_cell_properties,
    solid_for_targets,
    volume_averages,
)

WATER = dict(liquid_density=1000.0, liquid_conductivity=0.6, liquid_heat_capacity=4180.0)
AIR = dict(gas_density=1.2, gas_conductivity=0.026, gas_heat_capacity=1005.0)
PAPER = EffectiveProperties(3.357, 929.51, 2422.74)  # §3, eq. 14 values


def test_homogenised_fluid_limits_and_volume_average():
    alpha = np.array([1.0, 0.0, 0.25])
    rho, lam, cp = homogenised_fluid(alpha, **WATER, **AIR)
    # pure phases give the phase values; mixtures the volume averages sum alpha_i x_i (eq. 5)
    np.testing.assert_allclose(rho, [1000.0, 1.2, 0.25 * 1000 + 0.75 * 1.2], rtol=1e-15)
    np.testing.assert_allclose(lam, [0.6, 0.026, 0.25 * 0.6 + 0.75 * 0.026], rtol=1e-15)
    np.testing.assert_allclose(cp, [4180.0, 1005.0, 0.25 * 4180 + 0.75 * 1005], rtol=1e-15)


def test_mass_averaged_heat_capacity_is_energy_consistent():
    alpha = np.array([0.3])
    rho, _, cp = homogenised_fluid(alpha, 1000.0, 1.2, 0.6, 0.026, 4180.0, 1005.0, heat_capacity_average="mass")
    # rho_eff c_eff = sum alpha_i rho_i c_i by construction
    np.testing.assert_allclose(rho * cp, 0.3 * 1000 * 4180 + 0.7 * 1.2 * 1005, rtol=1e-14)


def test_volume_averages_eq_14():
    # two phases by hand: 90% solid (3.7, 570, 2580), 10% water (0.6, 4180, 1000)
    avg = volume_averages([0.9, 0.1], [3.7, 0.6], [570.0, 4180.0], [2580.0, 1000.0])
    assert avg.thermal_conductivity == pytest.approx(0.9 * 3.7 + 0.1 * 0.6, rel=1e-15)
    assert avg.heat_capacity == pytest.approx(0.9 * 570 + 0.1 * 4180, rel=1e-15)
    assert avg.density == pytest.approx(0.9 * 2580 + 0.1 * 1000, rel=1e-15)
    # eq. 13; for the paper's values alpha_eqv = 3.357 / (929.51 * 2422.74) = 1.4907e-6 m^2/s
    assert PAPER.diffusivity == pytest.approx(1.49071e-6, rel=1e-5)


@pytest.mark.parametrize("porosity", [0.0, 0.05, 0.1, 0.2])
def test_solid_for_targets_reproduces_the_paper_values(porosity):
    lam_s, cp_s, rho_s = solid_for_targets(porosity, PAPER, 0.6, 4180.0, 1000.0)
    back = volume_averages([1 - porosity, porosity], [lam_s, 0.6], [cp_s, 4180.0], [rho_s, 1000.0])
    for name in ("thermal_conductivity", "heat_capacity", "density"):
        assert getattr(back, name) == pytest.approx(getattr(PAPER, name), rel=1e-13)


def test_solid_for_targets_refuses_an_impossible_porosity():
    # water alone has c_p = 4180 J/(kg K): above porosity 929.51 / 4180 = 0.2224 no solid can average to 929.51
    with pytest.raises(ValueError, match="porosity < 0.2224"):
        solid_for_targets(0.3, PAPER, 0.6, 4180.0, 1000.0)


def test_solid_cell_properties_follow_the_particle_material():
    mesh = SharedMesh.structured_box([[0, 0, 0], [1, 1, 1]], (1, 1, 1))  # six tets, particle 0
    particle = np.array([0, 1, 1, 0, -1, 1])
    kind = np.where(particle >= 0, 1, FLUID)
    mesh = SharedMesh(mesh.nodes, mesh.cells, kind, particle, mesh.box)
    materials = [Material(thermal_conductivity=2.0, density=2000.0, heat_capacity=800.0),
                 Material(thermal_conductivity=5.0, density=3000.0, heat_capacity=700.0)]
    lam, rho_c = solid_cell_properties(mesh, materials, specimen_material=np.array([1, 0]))  # particle 0 -> mat 1
    np.testing.assert_allclose(lam[[0, 3]], 5.0)
    np.testing.assert_allclose(lam[[1, 2, 5]], 2.0)
    np.testing.assert_allclose(rho_c[[1, 2, 5]], 2000.0 * 800.0)
    assert np.isnan(lam[4]) and np.isnan(rho_c[4])


def test_options_name_the_bad_key_and_the_allowed_values():
    with pytest.raises(ValueError, match=r"^thermal\.shceme: unknown key; did you mean scheme\?$"):
        parse_options({"shceme": "implicit"})
    with pytest.raises(ValueError, match=r"thermal\.scheme = 'fast'.*'explicit', 'implicit', 'crank_nicolson' or 'tr_bdf2'"):
        parse_options({"scheme": "fast"})
    with pytest.raises(ValueError, match=r"^thermal\.boundary\.zmn: unknown key; did you mean zmin\?$"):
        parse_options({"boundary": {"zmn": {"kind": "temperature"}}})
    with pytest.raises(ValueError, match=r"thermal\.boundary\.zmin\.kind"):
        parse_options({"boundary": {"zmin": {"kind": "hot"}}})
    with pytest.raises(ValueError, match=r"thermal\.correction_limiter = 'vanleer'.*'monotone' or 'none'"):
        parse_options({"correction_limiter": "vanleer"})
    with pytest.raises(ValueError, match=r"thermal\.advection_scheme = 'superbee'.*'upwind', 'minmod' or 'van_leer'"):
        parse_options({"advection_scheme": "superbee"})
    with pytest.raises(ValueError, match=r"thermal\.linear_solver = 'gmres'.*'auto', 'direct' or 'iterative'"):
        parse_options({"linear_solver": "gmres"})
    assert parse_options({}).scheme == "implicit" and parse_options({}).correction_limiter == "monotone"


def test_factories_build_components_of_the_contract():
    context = BuildContext(None, [Material()])
    for factory in (create_fvm, create_fem):
        comp = factory({}, context)
        assert isinstance(comp, Component) and comp.name == "thermal"
    with pytest.raises(ValueError, match="backend"):
        create_fvm({"backend": "fem"}, context)


def test_hydraulics_switches_on_advection_and_the_fluid_fields():
    # what hydraulics writes, as the coupler passes it to connect (cosim.wiring.resolve_reads)
    from solvers.hydraulics.declaration import DECLARATION as HYDRAULICS

    written = frozenset(HYDRAULICS.writes)
    fluid = {"vp.liquid_fraction", "vp.liquid_density", "vp.gas_density"}
    context = BuildContext(None, [Material()])
    comp = create_fvm({}, context)
    assert comp.reads == frozenset()  # nothing connected yet: no advection, constant fluid
    comp.connect(written & comp.optional_reads)
    totals = {"channel.mass_flux", "contact_channel.mass_flux", "boundary.mass_flux"}
    # the network publishes each phase's fluxes too: advection reads them (each phase upwinded on its own)
    phases = {name.replace(".mass", f".{k}_mass") for name in totals for k in ("liquid", "gas")}
    assert comp.reads == totals | phases | fluid
    comp = create_fvm({"advection": True}, context)  # a source of the totals only: no per-phase read
    comp.connect(totals & comp.optional_reads)
    assert comp.reads == totals
    comp = create_fvm({"advection": False}, context)
    comp.connect(written & comp.optional_reads)
    assert comp.reads == fluid
    with pytest.raises(ValueError, match="thermal.fem is a diffusion-only cross-check"):
        create_fem({}, context).connect(written)
    comp = create_fem({"advection": False}, context)
    comp.connect(written & comp.optional_reads)
    assert comp.reads == fluid


def test_fluid_properties_come_from_the_hydraulic_fields():
    from cosim.fields import FieldStore

    base = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.01]], (2, 2, 2))
    kind = base.cell_kind.copy()
    kind[::2] = FLUID
    mesh = SharedMesh(base.nodes, base.cells, kind, np.where(kind == FLUID, -1, 0), base.box)
    comp = create_fvm({"advection": False, "fluid_from_hydraulics": True}, BuildContext(None, [Material()]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", 1)
    store["vp.liquid_fraction"] = np.full(mesh.n_vp, 0.5)
    store["vp.liquid_density"] = np.full(mesh.n_vp, 1010.0)
    store["vp.gas_density"] = np.full(mesh.n_vp, 1.2)
    comp.initialize(mesh, store)
    fluid = mesh.fluid_cells
    # eq. 5 with the default fluids' constants (the [fluids] water and air: solvers.fluids.model's constant
    # transport, liquid c_p 4184, gas 1006, lambda 0.598 and 0.0259) and the hydraulic densities
    from solvers.fluids.model import DEFAULT_TRANSPORT

    water, air = DEFAULT_TRANSPORT["water"], DEFAULT_TRANSPORT["air"]
    assert (water.isobaric_heat_capacity, air.isobaric_heat_capacity) == (4184.0, 1006.0)
    np.testing.assert_allclose(comp.rho_c[fluid], (0.5 * 1010 + 0.5 * 1.2) * (0.5 * 4184.0 + 0.5 * 1006.0))
    np.testing.assert_allclose(comp.lam[fluid], 0.5 * 0.598 + 0.5 * 0.0259)
    store["vp.liquid_fraction"] = np.full(mesh.n_vp, 1.0)
    comp.receive(store)
    comp.step(1.0)  # the new properties take effect on the next step
    np.testing.assert_allclose(comp.rho_c[fluid], 1010.0 * 4184.0)


def test_particle_temperature_is_the_volume_mean_of_its_solid_cells():
    from cosim.fields import FieldStore

    base = SharedMesh.structured_box([[0, 0, 0], [0.01, 0.01, 0.01]], (1, 1, 2))
    particle = np.array([0, 0, 1, 1, 2, 2, 0, 0, 1, 1, -1, 2])
    mesh = SharedMesh(base.nodes, base.cells, np.where(particle >= 0, 1, FLUID), particle, base.box)
    specimen = Specimen(np.zeros((4, 3)), np.full(4, 1e-3), mesh.box)  # particle 3 owns no cell
    comp = create_fvm({}, BuildContext(specimen, [Material()]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", 4)
    t = np.linspace(300.0, 311.0, mesh.n_cells)
    store["cell.temperature"] = t
    comp.initialize(mesh, store)
    tp = store["particle.temperature"]
    for p in range(3):
        own = particle == p
        assert tp[p] == pytest.approx(np.average(t[own], weights=mesh.volumes[own]), rel=1e-14)
    solid = particle >= 0
    assert tp[3] == pytest.approx(np.average(t[solid], weights=mesh.volumes[solid]), rel=1e-14)
