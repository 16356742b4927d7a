"""The §4 scene's two DEM modes against each other, and the axial stress the comparison reads.

scenarios/thermal_contraction_modes.py ``compare_mechanics_modes`` runs the scene quasi-static and
dynamic; the axial stress it compares is the force across planes of the bar over its cross-section
(``section_stress``) beside the assembly's Love-Weber mean over the whole box, which also holds the
laterally held, coldest end layers. What is checked:
- at equilibrium every plane carries the end reaction (statics: no body force acts), a sphere moved
  out of the bar does not change it (nor the published stress's volume: tests/solvers/mechanics/
  test_dem_volume.py), and the stress of a uniformly cooled fixed-end bar is the same whichever mode
  relaxed it;
- on the shrunk coupled scene, before any bond breaks and with the fluid forces off, the two modes
  give one axial stress to the relaxation's tolerance (docs/paper_comparison.md §4: on the full bar
  to 0.15 s they then break the same 8 bonds, 0.08% apart; with the fluid forces on, the dynamic
  run's spheres on fewer than 3 bonds roll, the mesh is rebuilt and the pore pressures move).
"""

from pathlib import Path

import numpy as np
import pytest

from cosim.build import build_specimen
from cosim.scene import load_scene
from scenarios.thermal_contraction_modes import compare_mechanics_modes, elastic_stage, loose_spheres, section_stress
from solvers.mechanics.dem.component import DemMechanics

SCENE = Path(__file__).resolve().parents[2] / "scenarios" / "thermal_contraction_bar.toml"
# the shrunk bar of tests/scenarios/test_thermal_contraction_bar.py (8 x 8 x 16 mm, ~150 spheres), its time left to the caller
SHRUNK = ["specimen.size=[0.008, 0.008, 0.016]", "mesh.resolution=8", "coupling.dt_max=0.02"]
PLANES = (0.2, 0.35, 0.5, 0.65, 0.8)


def cooled_bar(mode: str, cooling: float = 0.02) -> DemMechanics:
    """The shrunk scene's packing with its end layers fixed, cooled uniformly by ``cooling`` [K] in one step."""
    scene = load_scene(SCENE, SHRUNK)
    options = dict(scene.mechanics.options(), mode=mode, thermal_expansion=True, fluid_forces=False)
    mech = DemMechanics(build_specimen(scene), list(scene.materials.values()), options)
    t0 = np.full(len(mech.radii), 372.16)
    mech.receive({"particle.temperature": t0})  # the reference temperature
    mech.receive({"particle.temperature": t0 - cooling})
    if mode == "quasi_static":
        mech.step(1.0)
    else:  # damped true dynamics until the stress waves have died out (ratio as the quasi-static one's)
        h = mech.max_dt()
        for _ in range(400):
            for _ in range(100):
                mech.step(h)
            if mech.last_unbalanced < 1e-5:
                break
    return mech


@pytest.fixture(scope="module")
def cooled():
    return {mode: cooled_bar(mode) for mode in ("quasi_static", "dynamic")}


def test_every_plane_carries_the_end_reaction(cooled):
    mech = cooled["quasi_static"]
    sections = section_stress(mech, PLANES)
    (x0, y0, _), (x1, y1, _) = mech._box
    area = (x1 - x0) * (y1 - y0)
    # statics: the pairs into the lower fixed layer pull it up (+z) by the tension, those into the upper one down
    reaction = np.array([mech.group_force(name)[2] for name in ("zmin", "zmax")]) * np.array([1.0, -1.0]) / area
    assert sections.min() > 0  # cooled between fixed ends: tension
    # 1e-3: the relaxation stops at an unbalanced-force ratio of 1e-3 of the mean pair force (measured: 2e-4)
    assert np.abs(sections / reaction.mean() - 1).max() < 1e-3, (sections, reaction)
    assert abs(reaction[0] / reaction[1] - 1) < 1e-3, reaction


def test_a_sphere_off_the_planes_does_not_set_the_section(cooled):
    """A sphere that carries almost nothing, moved 5 mm sideways out of the bar (the §4 dynamic run's loose spheres
    rolled up to 2.7 mm): statics, the same force crosses every plane, so the same stress."""
    mech = cooled["quasi_static"]
    before = section_stress(mech, PLANES)
    k = int(loose_spheres(mech)[0])
    x = mech._x[k].copy()
    try:
        mech._x[k, 0] += 5e-3  # the stored pair forces are kept: only where the sphere sits changes
        after = section_stress(mech, PLANES)
    finally:
        mech._x[k] = x
    # 1e-3: its bonds' share of a section (measured ~1e-5: it hangs on fewer than 3 bonds)
    assert np.abs(after / before - 1).max() < 1e-3, (before, after)


def test_the_modes_relax_the_cooled_bar_to_one_stress(cooled):
    q, d = (section_stress(cooled[m], PLANES) for m in ("quasi_static", "dynamic"))
    assert d.min() > 0
    # 1e-3 as above (the dynamic bar is damped to a ratio of 1e-5, 100 x tighter; measured: 2.4e-4 apart)
    assert np.abs(q / d - 1).max() < 1e-3, (q, d)
    assert np.isclose(cooled["quasi_static"].stress()[2, 2], cooled["dynamic"].stress()[2, 2], rtol=1e-3)


def test_loose_spheres_are_the_free_spheres_on_fewer_than_three_bonds(cooled):
    mech = cooled["quasi_static"]
    n = len(mech.radii)
    bonds = mech._state[:mech.n_bonds] == 0
    held = np.bincount(mech._pi[:mech.n_bonds][bonds], minlength=n) + np.bincount(mech._pj[:mech.n_bonds][bonds], minlength=n)
    loose = loose_spheres(mech)
    assert np.all(held[loose] < 3) and np.all(mech._dof[loose] == 0)
    others = np.setdiff1d(np.arange(n), loose)
    assert np.all((held[others] >= 3) | (mech._dof[others] != 0))


@pytest.fixture(scope="module")
def elastic_comparison():
    """The shrunk coupled scene to 0.05 s (its first bonds break later, ~0.2 s), fluid forces off, in both modes."""
    return compare_mechanics_modes(SCENE, 0.05, [*SHRUNK, "mechanics.fluid_forces=false"])


def test_the_modes_agree_before_the_first_break(elastic_comparison):
    r = elastic_comparison
    e = r["elastic"]
    assert np.isfinite(e["time"]) and e["time"] > 0.01
    q, d = e["section"]
    assert q > 0 and d > 0
    # 3e-3: the quasi-static relaxation's tolerance as above (the full §4 bar to 0.15 s: 8e-4)
    assert abs(q / d - 1) < 3e-3, e
    assert abs(e["stress"][0] / e["stress"][1] - 1) < 3e-3, e
    for mode in ("quasi_static", "dynamic"):
        assert r[mode]["broken"] == (0, 0)
        assert np.allclose(r[mode]["section"], r[mode]["section"][1], rtol=3e-3)  # every plane the same force
    assert r["bonds_differing"] == 0


@pytest.fixture(scope="module")
def fluid_comparison():
    """The same with the pore network's fluid forces on (the scene as it is)."""
    return compare_mechanics_modes(SCENE, 0.05, SHRUNK)


def test_the_dynamic_modes_loose_sphere_rolls_under_the_fluid_force(fluid_comparison):
    """What parts the modes on the full §4 bar (docs/paper_comparison.md §4): with no contact moments a sphere on
    fewer than 3 bonds rolls about them at no cost; the dynamic mode lets the fluid force roll it, the quasi-static
    mode does not rotate it (``mechanics.rattler_contacts``)."""
    q, d = fluid_comparison["quasi_static"], fluid_comparison["dynamic"]
    assert q["loose"] == d["loose"] >= 1
    # the bar's own elastic motion is ~1 um here (every sphere, either mode): x 20 is a sphere that rolled
    assert d["loose_displacement"] > 20 * max(q["loose_displacement"], 1e-6), (q["loose_displacement"], d["loose_displacement"])
    assert q["loose_displacement"] < 5e-6


def test_the_elastic_stage_is_read_where_both_modes_are_unbroken():
    # rows time, broken, stress, section; the dynamic run's steps part from the quasi-static one's at 0.2 s
    q = np.array([[0.1, 0, 1.0, 0.5], [0.3, 0, 3.0, 1.5], [0.4, 2, 3.5, 1.6]])
    d = np.array([[0.1, 0, 1.0, 0.5], [0.2, 0, 2.2, 1.1], [0.35, 1, 3.0, 1.4]])
    e = elastic_stage(q, d)
    assert e["time"] == 0.2  # the dynamic run's last unbroken step; the quasi-static one interpolated there
    assert np.allclose(e["stress"], (2.0, 2.2)) and np.allclose(e["section"], (1.0, 1.1))
    assert np.isnan(elastic_stage(q, d[2:])["time"])
