"""The cell properties' compiled passes and kept parts (solvers/thermal/cell_properties.py), and the
heat component's other kept inputs of a step (the phases' split, the boundary conditions per face).

Expected values: the array forms the compiled passes replaced (b91b23d, copied below: the solid
density factor's bincount and masks, the fluid cells' masked assignment and the pores' mass
factor, cosim's cell_to_particle_mean); the passes add the same terms in the same order, so the
results are equal bit for bit (``tobytes``, no tolerance). Each kept part (the solid's, the
fluid's, a move's groups, the split, the boundary conditions) must be rebuilt when what it is
computed from changes: a move of the mesh, a new fluid state, a changed fluid constant, another
mesh, a gas flux received, other boundary options.
"""

import numpy as np
import pytest

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.mesh import FLUID, SOLID, build_mesh
from cosim.specimen import bar_specimen
from solvers.thermal import create_fvm
from solvers.thermal.properties import cell_properties, homogenised_fluid, solid_density_factor
from solvers.thermal.remesh import _particle_means

MATERIAL = Material(density=2600.0, thermal_conductivity=3.0, heat_capacity=800.0)


def _solid_density_factor_array(mesh, reference_volumes):
    factor = np.ones(mesh.n_cells)
    ref = np.asarray(reference_volumes, dtype=np.float64)
    solid = mesh.cell_kind == SOLID
    now = np.bincount(mesh.cell_particle[solid], weights=mesh.volumes[solid], minlength=len(ref))
    if len(now) != len(ref):
        return factor
    p = mesh.cell_particle[solid]
    ok = (ref[p] > 0) & (now[p] > 0)
    factor[solid] = np.where(ok, ref[p] / np.where(ok, now[p], 1.0), 1.0)
    return factor


def _cell_properties_array(mesh, lam_s, rho_c_s, lam_f, rhocp_f, cp_f, ref):
    lam, rho_c = lam_s.copy(), rho_c_s.copy()
    fluid = mesh.cell_kind == FLUID
    lam[fluid], rho_c[fluid] = lam_f, rhocp_f
    held = np.isfinite(ref) & (mesh.volumes > 0)
    rho_c *= np.where(held, ref / np.where(held, mesh.volumes, 1.0), 1.0)
    cp = np.zeros(mesh.n_cells)
    cp[fluid] = cp_f
    return lam, rho_c, cp


@pytest.fixture(scope="module")
def specimen():
    return bar_specimen(0.003, 0.004, (0.0004, 0.0006), porosity=0.4, overlap=0.4, seed=2)


def _component(specimen):
    mesh = build_mesh(specimen, 8, seed=2)
    comp = create_fvm({"initial_temperature": 350.0}, BuildContext(None, [MATERIAL]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", specimen.n_particles)
    comp.initialize(mesh, store)
    return mesh, comp


def _moved(mesh, shrink, seed=5):
    radii0 = mesh.particle_radii_built
    nodes = mesh.node_positions(mesh.sphere_centres, None, radii0 * shrink, radii0)
    nodes = nodes + 1e-8 * np.random.default_rng(seed).uniform(-1.0, 1.0, nodes.shape)
    mesh.move_nodes(nodes, 1.0, spheres=(mesh.sphere_centres, radii0 * shrink))


def test_compiled_passes_equal_the_array_forms_bit_for_bit(specimen):
    mesh, comp = _component(specimen)
    _moved(mesh, 0.99)
    rng = np.random.default_rng(1)
    ref = comp._reference_volumes * rng.uniform(0.9, 1.1, len(comp._reference_volumes))
    ref[2] = 0.0  # no reference: factor 1
    assert solid_density_factor(mesh, ref).tobytes() == _solid_density_factor_array(mesh, ref).tobytes()
    short = ref[: int(mesh.cell_particle.max())]  # fewer reference volumes than particles: no factor
    assert solid_density_factor(mesh, short).tobytes() == np.ones(mesh.n_cells).tobytes()
    # the cell properties: per-pore fluid values, a mass reference in some cells (NaN, zero volume elsewhere)
    n = mesh.n_cells
    lam_s, rho_c_s = rng.uniform(1.0, 4.0, n), rng.uniform(1e6, 3e6, n)
    v = len(mesh.fluid_cells)
    lam_f, rhocp_f, cp_f = rng.uniform(0.5, 0.7, v), rng.uniform(3e6, 5e6, v), rng.uniform(3e3, 5e3, v)
    cell_ref = np.where(rng.random(n) < 0.5, mesh.volumes * rng.uniform(0.9, 1.1, n), np.nan)
    got = cell_properties(lam_s, rho_c_s, mesh.fluid_cells, lam_f, rhocp_f, cp_f, cell_ref, mesh.volumes)
    expected = _cell_properties_array(mesh, lam_s, rho_c_s, lam_f, rhocp_f, cp_f, cell_ref)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(got, expected))
    got = cell_properties(lam_s, rho_c_s, mesh.fluid_cells, lam_f, rhocp_f, cp_f, None, mesh.volumes)
    expected = _cell_properties_array(mesh, lam_s, rho_c_s, lam_f, rhocp_f, cp_f, np.full(n, np.nan))
    assert all(a.tobytes() == b.tobytes() for a, b in zip(got, expected))
    # the spheres' mean temperatures (a sphere without cells: NaN)
    t = rng.uniform(300.0, 360.0, n)
    means = _particle_means(mesh.cell_kind == SOLID, mesh.cell_particle, mesh.volumes, t, specimen.n_particles + 3)
    with np.errstate(invalid="ignore"):
        assert means.tobytes() == mesh.cell_to_particle_mean(t, specimen.n_particles + 3).tobytes()
    assert np.isnan(means[-1])


def test_kept_parts_are_rebuilt_when_their_inputs_change(specimen):
    mesh, comp = _component(specimen)
    lam0, rho_c0, cp0 = comp._cell_properties()
    solid_kept, fluid_kept, groups = comp._solid_properties, comp._fluid_properties_kept, comp._move_groups(mesh.n_cells)
    # unchanged inputs: the same kept parts
    comp._cell_properties()
    assert comp._solid_properties is solid_kept and comp._fluid_properties_kept is fluid_kept
    assert comp._move_groups(mesh.n_cells)[0] is groups[0]
    # a move (new volumes): the solid's part again, each sphere keeping its heat capacity
    _moved(mesh, 0.99)
    _, rho_c1, _ = comp._cell_properties()
    assert comp._solid_properties is not solid_kept and comp._fluid_properties_kept is fluid_kept
    solid = mesh.cell_kind == SOLID
    c0 = np.bincount(mesh.cell_particle[solid], (rho_c0 * comp._geometry[1])[solid])
    c1 = np.bincount(mesh.cell_particle[solid], (rho_c1 * mesh.volumes)[solid])
    np.testing.assert_allclose(c1, c0, rtol=1e-12)  # the sphere keeps its mass (1e-12: round-off of the sums)
    assert not np.allclose(rho_c1[solid], rho_c0[solid], rtol=1e-6)  # while its density changed
    # a new fluid state (a new tuple, as receive sets it): the fluid's part again, at its values
    v = len(mesh.fluid_cells)
    comp._fluid_state = (np.full(v, 0.5), np.full(v, 990.0), np.full(v, 1.2))
    lam2, rho_c2, cp2 = comp._cell_properties()
    f = comp.options.fluid
    rho, lam_f, cp_f = homogenised_fluid(0.5, 990.0, 1.2, f.thermal_conductivity, f.gas_thermal_conductivity,
                                         f.heat_capacity, f.gas_heat_capacity, comp.options.heat_capacity_average)
    fluid = mesh.fluid_cells
    assert np.all(lam2[fluid] == lam_f) and np.all(cp2[fluid] == cp_f)
    np.testing.assert_allclose(rho_c2[fluid], rho * cp_f * comp._cell_reference_volumes[fluid] / mesh.volumes[fluid],
                               rtol=1e-15)  # 1e-15: one product and one quotient of round-off
    assert not np.allclose(cp2[fluid], cp0[fluid])
    # a changed fluid constant with the same state: rebuilt
    kept = comp._fluid_properties_kept
    comp.options = comp.options.model_copy(update={"fluid": f.model_copy(update={"gas_heat_capacity": 2.0 * f.gas_heat_capacity})})
    lam3, _, cp3 = comp._cell_properties()
    assert comp._fluid_properties_kept is not kept and np.all(cp3[fluid] > cp2[fluid])
    # another mesh: every part again, the groups those of its spheres
    other, comp2 = _component(specimen)
    comp._solid_properties, comp.mesh = solid_kept, other
    comp._reference_volumes = comp2._reference_volumes
    comp._cell_reference_volumes, comp._fluid_state = comp2._cell_reference_volumes, None
    lam4, rho_c4, _ = comp._cell_properties()
    assert comp._solid_properties is not solid_kept
    np.testing.assert_array_equal(rho_c4, comp2._cell_properties()[1])
    group, n_groups, members = comp._move_groups(other.n_cells)
    assert group is not groups[0] and n_groups == len(comp2._reference_volumes)
    np.testing.assert_array_equal(group, np.where(other.cell_kind == SOLID, other.cell_particle, -1))
    np.testing.assert_array_equal(members, np.flatnonzero(other.cell_kind == SOLID))
    assert comp._move_groups(other.n_cells + 1)[1] == 0  # node unknowns (another count): no groups


def test_kept_split_and_boundary_conditions_follow_their_inputs(specimen):
    # advected_phases keeps whether to split the phases while the fluxes and the pores' state are the same
    # arrays: a gas flux received (a new array) or a pore state with gas splits them, all liquid again does not
    from solvers.thermal.declaration import FLUX_FIELDS, GAS_FLUX_FIELDS, LIQUID_FLUX_FIELDS
    from solvers.thermal.finite_volume_operator import boundary_face_conditions

    mesh, comp = _component(specimen)
    sizes = (mesh.n_channels, len(mesh.contact_channel_vp), len(mesh.boundary_cell))
    rng = np.random.default_rng(2)
    for names in (FLUX_FIELDS, LIQUID_FLUX_FIELDS):
        comp._fluxes.update({n: rng.normal(0.0, 1e-9, k) for n, k in zip(names, sizes)})
    comp._fluxes.update({n: np.zeros(k) for n, k in zip(GAS_FLUX_FIELDS, sizes)})
    assert len(comp.advected_phases()) == 1  # no gas anywhere: the totals with the mixture's c_p
    kept = comp._split_kept
    assert len(comp.advected_phases()) == 1 and comp._split_kept is kept
    comp._fluxes[GAS_FLUX_FIELDS[0]] = rng.normal(0.0, 1e-12, sizes[0])  # gas flows: liquid and gas apart
    assert len(comp.advected_phases()) == 2 and comp._split_kept is not kept
    comp._fluxes[GAS_FLUX_FIELDS[0]] = np.zeros(sizes[0])
    assert len(comp.advected_phases()) == 1
    v = len(mesh.fluid_cells)
    comp._fluid_state = (np.full(v, 0.9), np.full(v, 990.0), np.full(v, 1.2))  # pores hold gas (no gas flux)
    assert len(comp.advected_phases()) == 2
    # the boundary conditions per face, kept while the mesh and the options are the same objects
    comp._assemble()
    kept = comp._boundary_kept
    comp._assemble()
    assert comp._boundary_kept is kept
    boundary = {"zmin": {"kind": "temperature", "value": 290.0}}
    comp.options = comp.options.model_copy(update={"boundary": type(comp.options.boundary).model_validate(boundary)})
    comp._assemble()
    kind, value = boundary_face_conditions(mesh, comp.options.boundary)
    assert comp._boundary_kept is not kept and np.any(kind != kept[3])
    np.testing.assert_array_equal(comp._boundary_kept[3], kind)
    np.testing.assert_array_equal(comp._boundary_kept[4], value)
