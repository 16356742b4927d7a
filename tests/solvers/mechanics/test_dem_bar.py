"""Uniaxial tension and compression of a small bonded bar between velocity-driven plates (issue 4 item 5).

There is no closed form for a random bonded packing; what must hold is that the response is
quasi-static: the elastic modulus, the peak strengths and their ratio do not change when the
loading rate is halved (Krzaczek & Tejchman §2.1: with alpha_d = 0.08 "the loading velocity v
does not affect the results"). Each loading runs once (module fixture) and the tests check it.
The figures are printed (``pytest -s``) for the record.
"""

import numpy as np
import pytest

from cosim.fields import FieldStore
from cosim.materials import Material
from cosim.specimen import bar_specimen
from solvers.mechanics.dem import DemMechanics

WIDTH, HEIGHT = 5e-3, 10e-3  # [m]
# nominal strain rates [1/s], each loading at a rate and at half of it. At 0.7/s the tension peak
# comes after ~15,000 steps (~300 wave transits of the bar); at 1.4/s the compression peak after ~45,000.
RATES = {"tension": 0.7, "compression": 1.4}
SLOW_COMPRESSION_RATE = 0.35
LOADINGS = {"tension": (1, 3e-3), "compression": (-1, 2e-2)}  # sign, strain at which to give up


@pytest.fixture(scope="module")
def bar():
    return bar_specimen(WIDTH, HEIGHT, (0.4e-3, 0.6e-3), porosity=0.3, overlap=0.4, seed=2)


def load(specimen, sign, rate, max_strain):
    """Pull (sign +1) or push (-1) the plates (the sphere layers at zmin and zmax) apart at
    ``rate * HEIGHT / 2`` each; returns strain, stress [Pa] (tension positive) and the component."""
    v = sign * rate * HEIGHT / 2
    dem = DemMechanics(specimen, options={"boundaries": [
        {"region": "zmin", "kind": "velocity", "velocity": [0, 0, -v]},
        {"region": "zmax", "kind": "velocity", "velocity": [0, 0, v]}]})
    dem.initialize(None, FieldStore())
    bottom, top = dem.groups["zmin"], dem.groups["zmax"]
    gauge0 = dem.positions[top, 2].mean() - dem.positions[bottom, 2].mean()
    area = WIDTH * WIDTH
    strain, stress = [], []
    peak = 0.0
    step = 0
    dt = 0.9 * dem.max_dt()
    while True:
        if step % 500 == 0:
            dt = 0.9 * dem.max_dt()  # new contacts stiffen the assembly in compression
        dem.step(dt)
        step += 1
        if step % 10:
            continue
        gauge = dem.positions[top, 2].mean() - dem.positions[bottom, 2].mean()
        s = 0.5 * (dem.group_force("zmin")[2] - dem.group_force("zmax")[2]) / area
        strain.append(gauge / gauge0 - 1)
        stress.append(s)
        peak = max(peak, sign * s)
        if sign * s < 0.5 * peak or sign * strain[-1] > max_strain:
            break
    return np.array(strain), np.array(stress), dem


def summarise(strain, stress, sign):
    """Peak |stress| [Pa], its strain and the secant-fit modulus [Pa] over 10-50 % of the peak."""
    s, e = sign * stress, sign * strain
    k = int(np.argmax(s))
    rising = slice(0, k + 1)
    sel = (s[rising] > 0.1 * s[k]) & (s[rising] < 0.5 * s[k])
    modulus = np.polyfit(e[rising][sel], s[rising][sel], 1)[0]
    return s[k], e[k], modulus


def run_loadings(specimen, rates):
    out = {}
    for name, rate in rates.items():
        sign, max_strain = LOADINGS[name]
        for factor in (1.0, 0.5):
            strain, stress, dem = load(specimen, sign, rate * factor, max_strain)
            peak, peak_strain, modulus = summarise(strain, stress, sign)
            out[name, factor] = dict(peak=peak, peak_strain=peak_strain, modulus=modulus, strain=strain, stress=stress,
                                     broken=dem.broken_bond_counts(), bonds=dem.n_bonds, ended=strain[-1])
            print(f"{name:12s} rate {rate * factor:5.3f}/s: peak {peak / 1e6:7.2f} MPa at strain {peak_strain:.2e}, "
                  f"E {modulus / 1e9:6.2f} GPa, broken (tension, shear) {out[name, factor]['broken']} of {dem.n_bonds}")
    return out


@pytest.fixture(scope="module")
def results(bar):
    return run_loadings(bar, RATES)


def voigt_modulus(specimen, material=Material()):
    """Affine (Voigt) uniaxial-strain modulus C_zzzz [Pa] of the bonded springs over the bar's volume."""
    a, b = specimen.bonds.T
    ra, rb = specimen.radii[a], specimen.radii[b]
    kn = material.young_modulus * 2 * ra * rb / (ra + rb)
    ks = material.stiffness_ratio * kn
    branch = specimen.positions[b] - specimen.positions[a]
    length = np.linalg.norm(branch, axis=1)
    nz = branch[:, 2] / length
    return float((length**2 * (kn * nz**4 + ks * (nz**2 - nz**4))).sum() / (WIDTH * WIDTH * HEIGHT))


@pytest.mark.parametrize("name", ["tension", "compression"])
def test_softens_after_peak_with_broken_bonds(bar, results, name):
    r = results[name, 1.0]
    assert sum(r["broken"]) > 0  # the peak is a failure, not the end of the loading range
    sign = LOADINGS[name][0]
    assert sign * r["stress"][-1] < 0.5 * r["peak"]  # softening: it fell to half the peak before the strain cap
    # the modulus against the Voigt (affine) bound of the bar's own bonds with the paper's springs,
    # kn = E_c 2 Ra Rb / (Ra + Rb), ks = nu_c kn: C_zzzz = sum l^2 [kn n_z^4 + ks (n_z^2 - n_z^4)] / V.
    # An affine field is admissible, so the modulus cannot exceed it; measured 0.87 of it in tension and
    # compression (non-affine relaxation of a random packing); 0.6 fails a halved or doubled stiffness
    voigt = voigt_modulus(bar)
    assert 0.6 * voigt < r["modulus"] <= voigt, (r["modulus"], voigt)


@pytest.mark.parametrize("name", ["tension", "compression"])
def test_modulus_independent_of_loading_rate(results, name):
    # 3 %: the modulus is a fit to ~100 samples of an elastic branch; inertia at this rate is ~1/60 of a transit
    assert results[name, 0.5]["modulus"] == pytest.approx(results[name, 1.0]["modulus"], rel=3e-2)


def test_tensile_peak_independent_of_loading_rate(results):
    # 2 %: the tensile peak is the first bonds failing in a nearly elastic bar (measured: equal to 3 digits
    # at 1.4, 0.7, 0.35 and 0.175 /s)
    assert results["tension", 0.5]["peak"] == pytest.approx(results["tension", 1.0]["peak"], rel=2e-2)


def test_compressive_peak_independent_of_loading_rate(results):
    # 15 %: the compressive peak of a ~350-sphere bar follows a crack path chosen by a few of its ~500
    # broken bonds; the halved rate changes the path (measured 27.1, 28.2, 26.3, 29.0 MPa at 1.4, 0.7,
    # 0.35, 0.175 /s, no trend; a last-bit change of the packing gave 27.2, 31.0, 28.9, 32.5). The slow
    # test repeats it at lower rates.
    assert results["compression", 0.5]["peak"] == pytest.approx(results["compression", 1.0]["peak"], rel=0.15)


@pytest.mark.slow
def test_compression_at_lower_rates(bar):
    slow = run_loadings(bar, {"compression": SLOW_COMPRESSION_RATE})
    # modulus as in the fast test; peak 15 %, the same path scatter (measured 26.3 and 29.0 MPa at 0.35 and
    # 0.175 /s): the rate is low enough that the scatter no longer shrinks with it
    assert slow["compression", 0.5]["modulus"] == pytest.approx(slow["compression", 1.0]["modulus"], rel=3e-2)
    assert slow["compression", 0.5]["peak"] == pytest.approx(slow["compression", 1.0]["peak"], rel=0.15)


def test_strength_ratio(results):
    """Compressive over tensile strength: well above 1, as for concrete (stable under the halved rate)."""
    ratio = {f: results["compression", f]["peak"] / results["tension", f]["peak"] for f in (1.0, 0.5)}
    print(f"strength ratio compression/tension: {ratio[1.0]:.2f} (rates x1), {ratio[0.5]:.2f} (rates x0.5)")
    assert ratio[1.0] > 4  # measured 5.4-6.1; concrete 8-12, a 5-sphere-wide bar is weaker in compression
    assert ratio[0.5] == pytest.approx(ratio[1.0], rel=0.17)  # the two peaks' 2 % and 15 % combined


def test_quasi_static_mode_matches_dynamic_elastic_response(bar, results):
    """The same bar pulled in ``quasi_static`` mode (10 plate increments, each relaxed to the
    unbalanced-force tolerance) reaches the stress of the dynamic run at the same strain."""
    v = 1e-4  # [m/s] per plate; 10 steps of 5e-4 s: strain ~1.2e-4, a tenth of the tensile peak strain
    dem = DemMechanics(bar, options={"mode": "quasi_static", "boundaries": [
        {"region": "zmin", "kind": "velocity", "velocity": [0, 0, -v]},
        {"region": "zmax", "kind": "velocity", "velocity": [0, 0, v]}]})
    dem.initialize(None, FieldStore())
    bottom, top = dem.groups["zmin"], dem.groups["zmax"]
    gauge0 = dem.positions[top, 2].mean() - dem.positions[bottom, 2].mean()
    for _ in range(10):
        dem.step(5e-4)
        assert dem.last_unbalanced < dem.options.tolerance
    strain = (dem.positions[top, 2].mean() - dem.positions[bottom, 2].mean()) / gauge0 - 1
    stress = 0.5 * (dem.group_force("zmin")[2] - dem.group_force("zmax")[2]) / WIDTH**2
    dynamic = results["tension", 0.5]
    expected = np.interp(strain, dynamic["strain"], dynamic["stress"])
    print(f"quasi-static {stress / 1e6:.4f} MPa vs dynamic {expected / 1e6:.4f} MPa at strain {strain:.3e}")
    # 1 %: both are the elastic equilibrium (measured 0.05 % apart); the dynamic run lags by ~1/300 of a transit
    assert stress == pytest.approx(expected, rel=1e-2)
