"""A remesh keeps the temperature the DEM reads for every sphere (``particle.temperature``,
``ThermalComponentBase.on_remesh`` / ``sphere_temperatures``).

The DEM turns a sphere's temperature into its radius, r = r0 (1 + beta (T - T_ref)): with beta = 8.3e-4
1/K a jump of 1 K is 14 DEM thermal sub-increments of 1e-4 and moves the packing. On the shrunk §4 bar
(8 x 8 x 16 mm, resolution 8) whose cut spheres' centres have moved off the box faces by up to 10 um,
each of two remeshes gives a few small cut spheres solid cells in one mesh and none in the next (and back).
Before the fix such a sphere was published at the bar's mean solid temperature as soon as it had no
cell (+22 K measured here on the first remesh; +1.46 K on the §4 heat-flux bar at 0.811 s, sphere 487
losing its one cell), and one regaining cells took the overlap temperatures of its new cells (+13 K). The expected values:

- a sphere present in both meshes and not handed heat keeps its heat and its capacity
  (``test_remesh_sphere_capacity``), so its volume-mean temperature, to round-off;
- a sphere that loses its cells, or has none before and after, or regains them, keeps the
  temperature read before (then it follows the cells its material went to);
- a sphere handed the heat and capacity of one that lost its cells mixes with it: its new
  temperature is a capacity-weighted mean of its own and the lost spheres' old ones, so within
  their range (energy balance of the mixing, the only change a remesh makes);
- the total energy is kept to round-off.
"""

from pathlib import Path

import numpy as np
import pytest

from cosim.build import build_specimen
from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.mesh import SOLID
from cosim.mesh.builder import build_mesh
from cosim.mesh.remap import remesh
from cosim.scene import load_scene
from solvers.thermal import create_fvm

SCENE = Path(__file__).resolve().parents[3] / "scenarios" / "thermal_contraction_bar.toml"
SIZE = (0.008, 0.008, 0.016)
SHRUNK = [f"specimen.size=[{SIZE[0]}, {SIZE[1]}, {SIZE[2]}]", "mesh.resolution=8"]
#: [K] round-off of sums over a sphere's cells of temperatures ~370 K (~1e-13), with margin
ROUND_OFF = 1e-9


def pore_fluid(mesh, n_particles) -> FieldStore:
    """A field store on ``mesh`` with the network's pore state (80% water, as the §4 scene starts)."""
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", n_particles)
    store["vp.liquid_fraction"] = np.full(mesh.n_vp, 0.8)
    store["vp.liquid_density"] = np.full(mesh.n_vp, 943.44)
    store["vp.gas_density"] = np.full(mesh.n_vp, 0.936)
    return store


def published(comp, mesh, n) -> np.ndarray:
    store = pore_fluid(mesh, n)
    comp.publish(store)
    return np.array(store["particle.temperature"])


def capacity(comp, n) -> np.ndarray:
    """Per sphere, the heat capacity of its solid cells [J/K]."""
    m = comp.mesh
    solid = m.cell_kind == SOLID
    return np.bincount(m.cell_particle[solid], weights=(comp.rho_c * m.volumes)[solid], minlength=n)


def cells(mesh, n) -> np.ndarray:
    return np.bincount(mesh.cell_particle[mesh.cell_kind == SOLID], minlength=n)


@pytest.fixture(scope="module")
def remeshes():
    """Two remeshes of the shrunk bar (a steep field: 40 K over 8 mm) with the cut spheres' centres
    moved off the faces: per remesh (old mesh, new mesh, temperatures, capacities before and after,
    energy before and after)."""
    scene = load_scene(SCENE, SHRUNK)
    specimen = build_specimen(scene)
    n = specimen.n_particles
    mesh = build_mesh(specimen, 8)
    materials = [scene.materials[k] for k in scene.materials]
    comp = create_fvm({"scheme": "implicit", "fluid_from_hydraulics": True, "advection": False},
                      BuildContext(specimen, materials))
    store = pore_fluid(mesh, n)
    store["cell.temperature"] = 333.0 + 40.0 * np.sin(np.pi * mesh.centroids[:, 2] / SIZE[2])
    comp.initialize(mesh, store)
    comp.receive(store)
    positions, radii = np.array(specimen.positions, dtype=float), np.array(specimen.radii, dtype=float)
    on_face = np.any(np.isclose(positions, 0.0, atol=1e-9) | np.isclose(positions, SIZE, atol=1e-9), axis=1)
    rng = np.random.default_rng(0)
    out = []
    for _ in range(2):
        comp._refresh()
        t0, c0, e0 = published(comp, mesh, n), capacity(comp, n), comp.energy()
        moved = positions.copy()
        moved[on_face] += rng.uniform(-1e-5, 1e-5, (int(on_face.sum()), 3))  # off the faces by up to 10 um
        new, remap = remesh(mesh, specimen, moved, radii)
        comp.on_remesh(remap)
        comp.receive(pore_fluid(new, n))  # the network's remapped pore state
        comp._refresh()
        out.append((mesh, new, t0, published(comp, new, n), c0, capacity(comp, n), e0, comp.energy()))
        mesh = new
    return n, out, comp


def test_spheres_lose_and_regain_all_their_cells(remeshes):
    """The case the fix is for exists here."""
    n, out, _ = remeshes
    lost = sum(np.count_nonzero((cells(a, n) > 0) & (cells(b, n) == 0)) for a, b, *_ in out)
    regained = sum(np.count_nonzero((cells(a, n) == 0) & (cells(b, n) > 0)) for a, b, *_ in out)
    assert lost >= 3 and regained >= 3, (lost, regained)


def test_a_remesh_keeps_every_sphere_temperature_but_the_mixing_of_handed_heat(remeshes):
    n, out, _ = remeshes
    for old, new, t0, t1, c0, c1, e0, e1 in out:
        had, has = cells(old, n) > 0, cells(new, n) > 0
        lost = had & ~has
        # handed capacity (the test_remesh_sphere_capacity criterion: 1e-12 relative, round-off of sums)
        handed = has & (c1 > c0 * (1 + 1e-12) + 1e-200)
        kept = ~handed
        assert np.count_nonzero(kept) > 0.9 * n
        jump = np.abs(t1 - t0)[kept]
        assert jump.max() < ROUND_OFF, (np.flatnonzero(kept)[np.argsort(-jump)[:3]], np.sort(jump)[-3:])
        if np.any(handed):  # a mixture of its own and the lost spheres' old temperatures
            lo = np.minimum(np.where(c0 > 1e-200, t0, np.inf), t0[lost].min())[handed]
            hi = np.maximum(np.where(c0 > 1e-200, t0, -np.inf), t0[lost].max())[handed]
            assert np.all(t1[handed] >= lo - ROUND_OFF) and np.all(t1[handed] <= hi + ROUND_OFF)
        assert e1 == pytest.approx(e0, rel=1e-12)  # kept by body: round-off of sums over ~2k cells


def test_a_sphere_without_cells_follows_the_cells_its_material_went_to(remeshes):
    """After the remeshes a sphere without cells is read from the cells over its old ones: warming
    those cells by 5 K warms it by 5 K (before the fix it was read at the bar's mean solid
    temperature, which moves by the warmed cells' share of the bar only)."""
    n, out, comp = remeshes
    mesh = comp.mesh
    t_cell = comp.cell_temperature()
    before = published(comp, mesh, n)
    without = np.flatnonzero(cells(mesh, n) == 0)
    lost = [p for p in without if cells(out[-1][0], n)[p] > 0]  # lost its cells at the last remesh
    assert lost
    p = lost[0]
    # the new solid cells over its old solid cells (the remap's overlap: its material's place)
    old = out[-1][0]
    x, r = old.sphere_centres[p], old.sphere_radii[p]
    near = np.linalg.norm(mesh.centroids - x, axis=1) < r + 2e-3
    u = comp.u
    comp.u = comp._unknowns_from_cells(t_cell + 5.0 * near)
    after = published(comp, mesh, n)
    comp.u = u
    # a mean over cells all warmed by 5 K (the cells over its old ones lie within 2 mm of its surface)
    assert after[p] - before[p] == pytest.approx(5.0, abs=ROUND_OFF)
