"""Independent references for the terms that carry mesh motion into the pores and fluid forces onto
the particles.

* Mesh volume rate: a tetrahedron of base area A (in the plane z = 0) and apex height H has
  :math:`V = A H / 3` wherever the apex moves in its plane, so moving the apex from height H to
  H (1 - eps) over dt gives :math:`\\dot V = -A H \\varepsilon / (3\\,dt)` exactly.
* A sealed pore compressed by that motion keeps its mass, so :math:`\\rho' = \\rho V / V'`; its pressure
  follows from the EOS: exactly :math:`P' = P_0 + K(\\rho'/\\rho_0 - 1)` for the linear EOS, and
  :math:`\\Delta P = K \\Delta V / V` to first order with :math:`K = \\rho\\, \\partial P / \\partial \\rho`
  for Peng-Robinson water (definition of the bulk modulus).
* Pressure force on a particle in a uniform pressure gradient G: :math:`F = -\\oint P n\\, dA = -G V_s`
  (Gauss; Archimedes' law in a linear field). The pore pressure sits at the cell centroids, a
  first-order offset from the wall, so the discrete force converges linearly and Richardson's
  extrapolation of two meshes gives -G V_s (the face law, ``hydraulics.pressure_force = "faces"``).
  The volume-work law (the default) gives the particle :math:`\\sum_c P_c \\partial V_c/\\partial x` over its
  nodes, :math:`= \\int P \\nabla\\varphi` with :math:`\\varphi` the P1 hat function that is 1 on the
  particle's nodes (:math:`\\partial V_c/\\partial x_k = V_c \\nabla\\lambda_k`, and a linear P integrates
  over a tetrahedron to V_c times its centroid value); by parts, :math:`F = -G (V_s + \\int_{fluid}
  \\varphi)` with :math:`\\int_{fluid} \\varphi = \\sum_c V_c k_c / 4` (k_c: the particle's nodes in fluid cell
  c): the buoyancy of the particle and of a share of its adjacent pore layer, which vanishes with the cells.
* With the volume-work law a face whose nodes ride on a particle also takes the pressure difference of
  the two pores it separates: moving it by dx along its normal changes each tetrahedron (V = A H / 3) by
  A dx / 3, so it gets :math:`(P_0 - P_1) A / 3` on top of the channel's wall shear.
* Wall shear of a Poiseuille channel (parallel plates, gap h, width b, length L, pressure drop dP):
  :math:`u(y) = \\frac{dP}{2\\mu L} y (h - y)`, :math:`\\tau_w = \\mu u'(0) = \\frac{h\\, dP}{2L}` on each wall,
  so both walls together carry :math:`2 \\tau_w b L = dP\\, h\\, b`, along the flow.
* The same on a crack between two spheres (the contact channels of their contact sheet, opening w, width
  W, pressure drop dP along its length): the walls carry :math:`dP\\, w\\, W`, half on each sphere, along
  the flow; the contact channels' part is what an opening w adds to the force at the same pressures.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.mesh import FLUID, SOLID, SharedMesh
from solvers.fluids import fluid_model
from solvers.fluids.linear import LINEAR_CONSTANTS
from solvers.hydraulics import create_vpn, create_vpn_implicit
from solvers.hydraulics.vpn.network import add_volume_work_forces, interface_faces, particle_fluid_forces
from tests.solvers.hydraulics.test_contact_channels import _split_bar

FACTORIES = {"vpn": create_vpn, "vpn_implicit": create_vpn_implicit}
EDGE = 1e-3  # [m]
BASE_AREA = EDGE * EDGE / 2  # [m^2], the right triangle (0,0,0), (a,0,0), (0,a,0)


def single_tetrahedron(kind=FLUID):
    nodes = np.array([[0, 0, 0], [EDGE, 0, 0], [0, EDGE, 0], [0.2 * EDGE, 0.3 * EDGE, EDGE]], float)
    box = np.array([[0, 0, 0], [EDGE, EDGE, EDGE]], float)
    return SharedMesh(nodes, np.array([[0, 1, 2, 3]]), np.array([kind], np.int8),
                      np.array([-1 if kind == FLUID else 0]), box)


def squeezed_apex(mesh, eps, shift=(0.1, -0.05)):
    """The nodes with the apex lowered to height H (1 - eps) and moved within its plane."""
    nodes = mesh.nodes.copy()
    nodes[3] = [nodes[3, 0] + shift[0] * EDGE, nodes[3, 1] + shift[1] * EDGE, EDGE * (1 - eps)]
    return nodes


def test_mesh_volume_rate_is_the_exact_volume_change_of_a_moved_tetrahedron():
    mesh = single_tetrahedron()
    assert mesh.volumes[0] == pytest.approx(BASE_AREA * EDGE / 3, rel=1e-14)  # V = A H / 3, round-off
    eps, dt = 0.03, 2e-4
    rate = mesh.move_nodes(squeezed_apex(mesh, eps), dt)
    expected = -BASE_AREA * EDGE * eps / 3 / dt  # [m^3/s], negative: the cell shrinks
    # a difference of two volumes of ~1.7e-10 m^3 over dt: round-off ~1e-26 m^3 / dt; 1e-12 relative bounds it
    np.testing.assert_allclose(rate, [expected], rtol=1e-12, atol=0)
    np.testing.assert_allclose(mesh.volumes, [BASE_AREA * EDGE * (1 - eps) / 3], rtol=1e-14, atol=0)


def test_mesh_volume_rate_of_a_random_motion_matches_the_triple_product():
    # a general check on a box mesh: every cell's rate is (det[x1-x0, x2-x0, x3-x0]' - det[...]) / (6 dt)
    mesh = SharedMesh.structured_box([[0, 0, 0], [2e-3, 2e-3, 2e-3]], (2, 2, 2), solid=False)
    rng = np.random.default_rng(7)
    new = mesh.nodes + rng.uniform(-1.5e-4, 1.5e-4, mesh.nodes.shape)  # small enough to invert no cell
    x0 = mesh.nodes[mesh.cells]
    x1 = new[mesh.cells]
    vol = lambda x: np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / 6  # noqa: E731
    dt = 1e-3
    rate = mesh.move_nodes(new, dt)
    # cells of ~2.2e-10 m^3; round-off of the volumes ~1e-25 m^3; 1e-9 of the typical rate bounds it
    np.testing.assert_allclose(rate, (vol(x1) - vol(x0)) / dt, rtol=0, atol=1e-9 * np.abs(vol(x0)).mean() / dt)


def compressed_pore(backend, liquid, eps=1e-4, dt=1e-3):
    """A sealed single-pore network whose cell is squeezed by eps of its volume through the mesh."""
    mesh = single_tetrahedron()
    comp = FACTORIES[backend]({"liquid": liquid})
    fields = FieldStore()
    comp.initialize(mesh, fields)
    v0, m0, rho0, p0 = comp.volume.copy(), comp.liquid_mass.copy(), comp.liquid_density.copy(), comp.pressure.copy()
    fields["cell.volume_rate"] = mesh.move_nodes(squeezed_apex(mesh, eps), dt)
    comp.receive(fields)
    comp.step(dt)
    return comp, mesh, v0, m0, rho0, p0


@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_sealed_pore_compressed_by_the_mesh_follows_the_linear_eos(backend):
    eps = 1e-4
    comp, mesh, v0, m0, rho0, p0 = compressed_pore(backend, {"backend": "linear", "fluid": "water"}, eps)
    np.testing.assert_allclose(comp.volume, mesh.volumes, rtol=1e-12, atol=0)  # the pore follows the mesh
    np.testing.assert_allclose(comp.liquid_mass, m0, rtol=1e-13, atol=0)  # sealed: no flux in or out
    water = LINEAR_CONSTANTS["water"]
    rho = rho0 / (1 - eps)  # mass over the exact new volume A H (1 - eps) / 3
    expected = water.reference_pressure + water.bulk_modulus * (rho / water.reference_density - 1)
    # dP = K eps / (1 - eps) = 218 kPa; the EOS round trip carries K eps_mach ~ 1e-6 Pa, the implicit
    # backend's Newton stops at 1e-10 relative of its mass balance (~2e-1 Pa through K): 1e-5 of dP bounds both
    np.testing.assert_allclose(comp.pressure - p0, expected - p0, rtol=1e-5, atol=0)
    assert np.all(comp.pressure - p0 > 2e5)  # compression raises the pressure


@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_sealed_pore_compressed_by_the_mesh_gains_k_dv_over_v_peng_robinson(backend):
    eps = 1e-5
    comp, mesh, v0, m0, rho0, p0 = compressed_pore(backend, {"backend": "peng_robinson", "fluid": "water"}, eps)
    water = fluid_model("peng_robinson", "water")
    bulk = rho0 * water.dpressure_ddensity(rho0, np.full(1, 293.15))  # K = rho dP/drho [Pa]
    expected = bulk * eps  # K dV/V to first order in eps
    # the second-order term (K'/2 - ...) eps^2 relative to K eps is O(eps) ~ 1e-5 times a modulus
    # derivative of order 10; 1e-3 bounds it and the Newton tolerance, a sign or factor 2 fails it
    np.testing.assert_allclose(comp.pressure - p0, expected, rtol=1e-3, atol=0)
    # a liquid's modulus, not a unit slip: PR water at 293 K, 0.1 MPa gives 7.3 GPa (stiffer than
    # IAPWS-95's 2.2 GPa, a known weakness of cubic EOS for liquids)
    assert 1e9 < bulk[0] < 1e10


def solid_block_in_fluid(n, side=4e-3):
    """A cube of fluid cells around a solid cube of half the side (particle 0), n^3 hexahedra."""
    mesh = SharedMesh.structured_box([[0, 0, 0], [side, side, side]], (n, n, n), solid=False)
    inner = np.all(np.abs(mesh.centroids - side / 2) < side / 4, axis=1)
    kind, particle = mesh.cell_kind.copy(), mesh.cell_particle.copy()
    kind[inner], particle[inner] = SOLID, 0
    return SharedMesh(mesh.nodes, mesh.cells, kind, particle, mesh.box)


def riding_block_in_fluid(n, side=4e-3):
    """:func:`solid_block_in_fluid` with the solid cube's nodes riding on particle 0 (as the mesh builder
    sets them for a sphere's surface), the other nodes on the box."""
    mesh = solid_block_in_fluid(n, side)
    node_particle = np.full(len(mesh.nodes), -1)
    node_particle[np.unique(mesh.cells[mesh.cell_kind == SOLID])] = 0
    return SharedMesh(mesh.nodes, mesh.cells, mesh.cell_kind, mesh.cell_particle, mesh.box, node_particle=node_particle)


def gradient_force(backend, n, gradient, law="faces"):
    mesh = (solid_block_in_fluid if law == "faces" else riding_block_in_fluid)(n)
    comp = FACTORIES[backend]({"liquid": {"backend": "linear", "fluid": "water"}, "pressure_force": law})
    fields = FieldStore()
    comp.initialize(mesh, fields)
    comp.impose(pressure=2e5 + mesh.centroids[mesh.fluid_cells] @ gradient)
    comp.publish(fields)
    return fields["particle.fluid_force"][0], mesh.solid_volume()


def pressure_part(n, gradient, law):
    """The pressure's force alone on particle 0 (no wall shear) by the network's two laws
    (solvers/hydraulics/vpn/network.py; the component publishes them: tests/solvers/hydraulics/test_volume_work_force.py),
    and the mesh."""
    mesh = riding_block_in_fluid(n)
    excess = 1e5 + mesh.centroids[mesh.fluid_cells] @ gradient  # [Pa] over a reference pressure
    if law == "faces":
        return particle_fluid_forces(1, mesh, interface_faces(mesh), excess, None)[0], mesh
    force = np.zeros((1, 3))
    add_volume_work_forces(force, mesh, excess)
    return force[0], mesh


@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_pressure_gradient_pushes_a_particle_with_minus_g_times_its_volume(backend):
    # the face law (pinned: its first-order error is the centroids' offset, so Richardson's extrapolation is exact)
    gradient = np.array([1e7, -3e6, 5e6])  # [Pa/m]
    coarse, volume = gradient_force(backend, 4, gradient)
    fine, volume_fine = gradient_force(backend, 8, gradient)
    assert volume == pytest.approx(volume_fine, rel=1e-12) and volume == pytest.approx(8e-9, rel=1e-12)
    exact = -gradient * volume  # [N], Gauss: -integral of grad P over the solid
    scale = np.linalg.norm(exact)
    # first order: the centroid offset halves with the cells, so the error halves
    assert np.linalg.norm(fine - exact) < 0.55 * np.linalg.norm(coarse - exact)
    assert np.linalg.norm(fine - exact) < 0.2 * scale  # 16% at 8^3 (centroids h/4 off the wall): no gross slip
    # Richardson's extrapolation of a first-order error: round-off only on this structured mesh
    np.testing.assert_allclose(2 * fine - coarse, exact, rtol=0, atol=1e-10 * scale)


def test_volume_work_force_in_a_pressure_gradient_is_the_hat_functions_buoyancy():
    gradient = np.array([1e7, -3e6, 5e6])  # [Pa/m]
    errors = []
    for n in (4, 8, 16):
        force, mesh = pressure_part(n, gradient, "volume_work")
        fluid = mesh.fluid_cells
        on_block = (mesh.node_particle[mesh.cells[fluid]] == 0).sum(axis=1)  # k_c
        layer = float(np.sum(mesh.volumes[fluid] * on_block / 4.0))  # integral of the hat function over the fluid
        expected = -gradient * (mesh.solid_volume() + layer)  # module docstring: the Galerkin identity
        scale = np.linalg.norm(expected)
        np.testing.assert_allclose(force, expected, rtol=0, atol=1e-12 * scale)  # round-off of ~1e4 cell sums
        errors.append(np.linalg.norm(force + gradient * mesh.solid_volume()))
    # the layer's share vanishes with the cells: (a + h)^3 - a^3 over a^3 for the cube of half-side a, first order
    assert errors[1] < 0.5 * errors[0] and errors[2] < 0.5 * errors[1], errors
    # the face law on the same mesh: its pressure part is the block's own buoyancy plus the centroids' offset
    faces, _ = pressure_part(16, gradient, "faces")
    assert np.linalg.norm(faces + gradient * mesh.solid_volume()) < errors[2]


def bipyramid_channel(d=1e-3):
    """Two fluid tetrahedra sharing the triangle (0,0,0), (0,2e-3,0), (0,0,1e-3) (its nodes ride on
    particle 0), apexes at x = -d and +d: one straight channel along x normal to its face."""
    nodes = np.array([[0, 0, 0], [0, 2e-3, 0], [0, 0, 1e-3], [-d, 5e-4, 3e-4], [d, 5e-4, 3e-4]], float)
    box = np.array([nodes.min(axis=0), nodes.max(axis=0)])
    node_particle = np.array([0, 0, 0, -1, -1])
    return SharedMesh(nodes, np.array([[0, 1, 2, 3], [0, 1, 2, 4]]), np.full(2, FLUID, np.int8), np.full(2, -1),
                      box, node_particle=node_particle)


@pytest.mark.parametrize("law", ["faces", "volume_work"])
@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_wall_shear_of_a_poiseuille_channel(backend, law):
    gamma = 0.5
    mesh = bipyramid_channel()
    comp = FACTORIES[backend]({"gamma": gamma, "liquid": {"backend": "linear", "fluid": "water"}, "pressure_force": law})
    fields = FieldStore()
    fields.set_size("particle", 1)
    comp.initialize(mesh, fields)
    comp.impose(pressure=np.array([3e5, 1e5]))  # flow from pore 0 (x < 0) to pore 1 (x > 0)
    comp.publish(fields)
    # the channel's slot (paper eq. 2 with the face's own size): h = gamma 2 A / l, b = l / 2 with A the
    # face area and l its longest side (closed-form geometry of this face: A = 1e-6 m^2, l = sqrt(5) mm)
    area, longest = 0.5 * 2e-3 * 1e-3, np.sqrt(5) * 1e-3
    h, b = gamma * 2 * area / longest, longest / 2
    dp = comp.pressure[0] - comp.pressure[1]
    assert dp == pytest.approx(2e5, rel=1e-12)
    expected = np.array([dp * h * b, 0.0, 0.0])  # [N], both walls, along the flow (+x)
    if law == "volume_work":  # the face between the pores rides on the particle: + (P0 - P1) A / 3 (module docstring)
        expected[0] += dp * area / 3
    # no solid cell: with the face law the particle feels the shear only; closed-form geometry, round-off only
    np.testing.assert_allclose(fields["particle.fluid_force"][0], expected, rtol=0, atol=1e-12 * expected[0])


def contact_shear_of_a_crack(shape, opening=2e-5, drop=2e5):
    """The force an ``opening`` of the crack adds on each sphere (2, 3) [N], with the pores held at a
    pressure falling by ``drop`` over the bar's 10 mm along z; and the plate's share of one wall,
    :math:`dP_{crack} w W / 2` with the drop over the crack's length."""
    mesh, length = _split_bar(shape)
    R, d = 5e-3, 1e-4  # two large spheres whose radical plane is x = 1 mm, overlapping by 2d
    reference = (np.array([[1e-3 - R + d, 1e-3, 5e-3], [1e-3 + R - d, 1e-3, 5e-3]]), np.array([R, R]))
    forces = []
    for w in (0.0, opening):
        now = reference[0].copy()
        now[1, 0] += w  # the second sphere moved away: the crack opens by w
        mesh.set_spheres(now, reference[1])
        comp = create_vpn_implicit({"liquid": {"backend": "linear", "fluid": "water"}, "contact_aperture": 1e-8,
                                    "pressure_force": "faces"})
        comp._reference = reference
        fields = FieldStore()
        fields.set_size("particle", 2)
        comp.initialize(mesh, fields)
        comp.impose(pressure=3e5 - drop * mesh.centroids[mesh.fluid_cells, 2] / 1e-2)  # flow towards +z
        comp.publish(fields)
        forces.append(fields["particle.fluid_force"].copy())
    return forces[1] - forces[0], 0.5 * (drop * length / 1e-2) * opening * 2e-3


def test_wall_shear_of_a_crack_goes_half_to_each_sphere_along_the_flow():
    ratios = []
    for shape in ((2, 4, 20), (2, 8, 40)):
        added, plate = contact_shear_of_a_crack(shape)
        np.testing.assert_allclose(added[0], added[1], rtol=1e-12, atol=0)  # half to each sphere: round-off only
        ratios.append(added[0, 2] / plate)
        # the cross-stream part (the channels join pores on either side of the sheet: centroid to centroid)
        # is a discretisation artefact, first order in the cell size across: ~4% of the shear at 2 cells
        assert np.hypot(*added[0, :2]) < 0.05 * added[0, 2]
    # the pores sit at cell centroids beyond the crack's ends, so the channels see a drop larger than the
    # crack's by a first-order offset (measured +8.6% and +3.8% on these two meshes); the offset halves
    # with the cells and Richardson's extrapolation of the two is the plate's (measured -1.0%)
    assert all(1.0 < r < 1.1 for r in ratios), ratios
    assert ratios[1] - 1.0 < 0.6 * (ratios[0] - 1.0), ratios
    assert abs(2 * ratios[1] - ratios[0] - 1.0) < 0.02, ratios  # second-order remainder of the extrapolation


def test_shrinking_pore_limits_the_explicit_step_to_half_its_volume():
    # a sealed pore shrinking at 100 %/s with nothing flowing: the only limit is the volume's own,
    # V / |dV/dt| / 2 (no pore may lose more than half its volume in one step, so V stays positive)
    mesh = single_tetrahedron()
    comp = create_vpn({"liquid": {"backend": "linear", "fluid": "water"}})
    fields = FieldStore()
    comp.initialize(mesh, fields)
    assert comp.max_dt() == np.inf  # no channel, no volume change: nothing limits the step
    fields["cell.volume_rate"] = -mesh.volumes
    comp.receive(fields)
    assert comp.max_dt() == pytest.approx(0.5, rel=1e-14)  # 0.5 V / |dV/dt| = 0.5 s, round-off
    v0 = comp.volume.copy()
    comp.step(comp.max_dt())
    np.testing.assert_allclose(comp.volume, 0.5 * v0, rtol=1e-14, atol=0)
