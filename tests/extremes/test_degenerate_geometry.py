"""The extremes matrix, degenerate geometry: apertures tending to zero and a mesh with slivers.

Each case runs stably — finite, inside the initial range (closed networks and an adiabatic box:
the discrete maximum principle of the explicit network below its step limit, of backward Euler on
an M-matrix, and of the monotone-limited thermal step) and conserving mass or energy to round-off
(antisymmetric channel fluxes; a conservative finite-volume update) — or is refused in one line.

- Face apertures -> 0: ``hydraulics.gamma`` = 1e-12 scales every face aperture of eq. 2 (h = gamma
  2A / l), so every conductance by 1e-36 (cubic law).
- Contact aperture 0 and 1e-12 (h0 of the contact channels, eq. 1), on a bar whose two fluid ends
  are joined only through the contact sheet between two solid halves (the contact-channel tests' bar).
- Slivers: a 2 x 2 x 2 box whose centre node is moved to within 1e-6 h of a face: the eight
  tetrahedra on that face keep 1e-6 of their volume (near-degenerate, still positive).
"""

import numpy as np
import pytest

from cosim.component import BuildContext
from cosim.fields import FieldStore
from cosim.mesh import FLUID, SOLID, SharedMesh
from cosim.mesh.contacts import attach_contact_channels
from solvers.hydraulics import create_vpn, create_vpn_implicit
from solvers.thermal import create_fvm

LINEAR_WATER = {"backend": "linear", "fluid": "water"}
FACTORIES = {"vpn": create_vpn, "vpn_implicit": create_vpn_implicit}
#: pressures: the linear water's EOS round trip P -> rho -> P (K eps ~ 2e-7 Pa on 1 MPa) and the
#: Newton stop of vpn_implicit (1e-10 of the pore mass, times K / P ~ 2e3: 2e-7 relative)
P_ROUND_OFF = 1e-6
#: masses: antisymmetric fluxes, ~1e-16 per step over a few hundred steps
MASS_ROUND_OFF = 1e-12


def _run_closed(comp, mesh, steps, dt=None, seed=7):
    """Random pressures 0.1-1 MPa in a closed network, ``steps`` steps (explicit: at max_dt);
    returns (initial range, final pressures, initial mass, final mass)."""
    comp.initialize(mesh, FieldStore())
    comp.impose(pressure=np.random.default_rng(seed).uniform(1e5, 1e6, mesh.n_vp))
    low, high, mass0 = comp.pressure.min(), comp.pressure.max(), sum(comp.total_masses())
    for _ in range(steps):
        h = comp.max_dt() if dt is None else dt
        comp.step(min(h, 1.0))  # 1 s: an "infinite" limit is a finite step all the same
    return (low, high), comp.pressure.copy(), mass0, sum(comp.total_masses())


def _assert_bounded_and_conserving(result):
    (low, high), p, mass0, mass = result
    assert np.isfinite(p).all()
    assert p.min() >= low * (1 - P_ROUND_OFF) and p.max() <= high * (1 + P_ROUND_OFF), (p.min(), p.max(), low, high)
    assert abs(mass - mass0) <= MASS_ROUND_OFF * mass0, (mass - mass0) / mass0


# --- face apertures -> 0 -------------------------------------------------------------------------

@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_face_apertures_tending_to_zero(backend):
    mesh = SharedMesh.structured_box([[0, 0, 0], [4e-3, 2e-3, 2e-3]], (4, 2, 2), solid=False)
    normal = FACTORIES[backend]({"liquid": LINEAR_WATER})
    tiny = FACTORIES[backend]({"liquid": LINEAR_WATER, "gamma": 1e-12})
    for comp in (normal, tiny):
        comp.initialize(mesh, FieldStore())
    if backend == "vpn":  # the explicit limit C / S grows as 1/gamma^3 (or is inf when nothing flows)
        assert tiny.max_dt() >= 1e30 * normal.max_dt()
    result = _run_closed(tiny, mesh, 20, dt=None if backend == "vpn" else 1.0)
    _assert_bounded_and_conserving(result)
    (low, high), p, _, _ = result
    assert p.max() - p.min() > 0.5 * (high - low)  # a conductance of 1e-36 leaves the pores nearly as they were


# --- contact aperture 0 and 1e-12 ----------------------------------------------------------------

def _split_bar(shape=(2, 4, 20), ends=2, size=(2e-3, 2e-3, 1e-2)):
    """Two solid halves (particles 0 | 1 across x = size/2) between fluid end layers at zmin, zmax."""
    box = np.array([[0, 0, 0], size], float)
    base = SharedMesh.structured_box(box, shape, solid=False)
    c = base.centroids
    dz = size[2] / shape[2]
    fluid = (c[:, 2] < ends * dz) | (c[:, 2] > size[2] - ends * dz)
    particle = np.where(fluid, -1, (c[:, 0] > 0.5 * size[0]).astype(np.int64))
    mesh = SharedMesh(base.nodes, base.cells, np.where(fluid, FLUID, SOLID).astype(np.int8), particle, box)
    attach_contact_channels(mesh)
    return mesh


@pytest.mark.parametrize("h0", [0.0, 1e-12, 1e-6], ids=["h0=0", "h0=1e-12", "h0=1e-6"])
@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_contact_aperture_tending_to_zero(backend, h0):
    mesh = _split_bar()
    assert mesh.entity_sizes()["contact_channel"] > 0
    comp = FACTORIES[backend]({"liquid": LINEAR_WATER, "contact_aperture": h0})
    result = _run_closed(comp, mesh, 50, dt=None if backend == "vpn" else 1e-3)
    _assert_bounded_and_conserving(result)


# --- a mesh with slivers -------------------------------------------------------------------------

def sliver_box(squeeze=1e-6, h=1e-3, solid=False):
    """2 x 2 x 2 cubes of side ``h``, the centre node moved to (2h - squeeze h, h, h)."""
    base = SharedMesh.structured_box([[0, 0, 0], [2 * h, 2 * h, 2 * h]], (2, 2, 2), solid=solid)
    nodes = base.nodes.copy()
    centre = int(np.argmin(np.linalg.norm(nodes - h, axis=1)))
    assert np.allclose(nodes[centre], h)
    nodes[centre, 0] = 2 * h - squeeze * h
    return SharedMesh(nodes, base.cells, base.cell_kind, base.cell_particle, base.box)


def test_the_sliver_box_has_near_degenerate_cells():
    mesh = sliver_box()
    v = mesh.volumes
    assert v.min() > 0 and v.min() < 1e-5 * np.median(v)  # positive, and 1e-6 of a regular cell
    assert abs(v.sum() - 8e-9) < 1e-12 * 8e-9  # the box is still filled (8 mm^3)


@pytest.mark.parametrize("backend", ["vpn", "vpn_implicit"])
def test_pore_network_on_slivers_is_bounded_and_conserves_mass(backend):
    mesh = sliver_box()
    comp = FACTORIES[backend]({"liquid": LINEAR_WATER})
    _assert_bounded_and_conserving(_run_closed(comp, mesh, 200, dt=None if backend == "vpn" else 1e-6))


@pytest.mark.parametrize("scheme", ["implicit", "tr_bdf2", "crank_nicolson"])
def test_heat_on_slivers_is_bounded_and_conserves_energy(scheme):
    """An adiabatic box of the paper's equivalent solid, random initial temperatures 293-353 K,
    non-orthogonal correction with the monotone limiter (the defaults), 20 steps of 0.1 s (~30x the
    explicit limit of the regular cells, ~3e7x that of the slivers)."""
    from cosim.materials import Material

    mesh = sliver_box(solid=True)
    comp = create_fvm({"scheme": scheme}, BuildContext(None, [Material(density=2422.74, thermal_conductivity=3.357,
                                                                              heat_capacity=929.51)]))
    store = FieldStore(mesh.entity_sizes())
    store.set_size("particle", 1)
    comp.initialize(mesh, store)
    t0 = np.random.default_rng(2).uniform(293.0, 353.0, mesh.n_cells)
    state = comp.save_state()
    state["u"] = t0  # the finite-volume unknowns are the cell temperatures
    comp.restore_state(state)
    start = comp.cell_temperature()
    e0 = comp.energy()
    for _ in range(20):
        comp.step(0.1)
        t = comp.cell_temperature()
        assert np.isfinite(t).all()
        # 1e-9 K: round-off of the sparse solves; the limited step stays in the local range
        assert t.min() >= start.min() - 1e-9 and t.max() <= start.max() + 1e-9, (t.min(), t.max())
    assert abs(comp.energy() - e0) <= 1e-10 * e0  # conservative fluxes; 1e-10: LU and sums at 1e-15 per step
    assert np.ptp(t) < 0.5 * np.ptp(start)  # it did diffuse
