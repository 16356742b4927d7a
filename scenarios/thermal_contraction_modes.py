"""§4 thermal contraction: the quasi-static DEM against the dynamic one on a shortened run of the scene
(docs/paper_comparison.md §4, "Quasi-static against dynamic"), with the section stress that a loose sphere
does not change.

    python -m scenarios.thermal_contraction_bar --end 0.15      # or python -m scenarios.thermal_contraction_modes
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from scenarios.thermal_contraction_bar import run_coupled


def section_stress(mech, fractions=(0.25, 0.5, 0.75)) -> np.ndarray:
    """Axial stress [Pa] (tension positive) of a DEM assembly across the planes ``z = z_min + f (z_max - z_min)``
    of its box, one per fraction ``f``: minus the z force that the pairs crossing a plane exert on the spheres above
    it, over the box's cross-section as built. In equilibrium with no body force every plane carries the end
    reaction; unlike the assembly's Love-Weber zz stress (:meth:`DemMechanics.stress`, a mean over the whole box) it
    leaves out the fixed end layers, which cannot contract laterally and, cooled through the ends, are the coldest.
    The area is the box's as built: the bar's own lateral strain, beta dT, is ~3e-4 here (the published stress's
    volume, :meth:`DemMechanics.volume`, follows it through the face layers' median displacements; the spheres'
    extent, which it followed before, grew the area by 20% in the §4 dynamic run when one sphere rolled off)."""
    x, pi, pj = mech._x, mech._pi, mech._pj
    branch = x[pj] - x[pi]
    force = mech._fn[:, None] * branch / np.linalg.norm(branch, axis=1)[:, None] + mech._shear  # on pj (pair_stress_sum)
    (x0, y0, z0), (x1, y1, z1) = mech._box
    area = (x1 - x0) * (y1 - y0)
    low, high = np.minimum(x[pi, 2], x[pj, 2]), np.maximum(x[pi, 2], x[pj, 2])
    out = []
    for f in fractions:
        plane = z0 + f * (z1 - z0)
        cross = (low < plane) & (high >= plane)
        out.append(-float(np.sum(force[cross, 2] * np.sign(branch[cross, 2]))) / area)
    return np.array(out)


def loose_spheres(mech, below: int = 3) -> np.ndarray:
    """Free spheres held by fewer than ``below`` intact bonds (as built: the rattlers of the quasi-static mode,
    ``mechanics.rattler_contacts``). With no contact moments a sphere on one or two bonds can roll about them
    at no cost: the dynamic mode lets a fluid force drive it, the quasi-static mode does not rotate it."""
    n = len(mech.radii)
    bonds = np.flatnonzero(mech._state[:mech.n_bonds] == 0)
    held = np.bincount(mech._pi[bonds], minlength=n) + np.bincount(mech._pj[bonds], minlength=n)
    return np.flatnonzero((held < below) & (mech._dof == 0))


def compare_mechanics_modes(scene_path, end: float = 0.01, extra=(), sample_every: int = 50) -> dict:
    """The same scene run to ``end`` [s] with the DEM quasi-static and dynamic: the quasi-static error.

    Returns per mode the broken bonds (tension, shear), the assembly's Love-Weber zz stress [Pa]
    (``stress``, over :meth:`DemMechanics.volume`, the box stretched by its face layers' strain; ``stress_built``, the same
    sum over the box as built) and the axial stress across the planes at 1/4, 1/2 and 3/4 of the bar (``section``,
    :func:`section_stress`), both also per macro step (``history``: time, broken bonds, stress, mid
    section) and, sampled every ``sample_every`` DEM steps over the last macro step, their range
    (``last_step``: the dynamic run's oscillation; one sample quasi-static), the positions, sphere
    temperatures and pore pressures, the volume-mean pore pressure, the remeshes, and the largest
    displacement of the spheres on fewer than 3 bonds (:func:`loose_spheres`). The differences:
    positions (largest and RMS [m], and the largest displacement of the dynamic run), bonds in a
    different state, sphere temperatures [K] and pore pressures [Pa] (largest and pore-volume RMS; if
    the two runs ended on different meshes, the quasi-static pressures as the overlap-volume mean on
    the dynamic run's pores, :meth:`cosim.mesh.remap.Remap.vp_intensive`), and both stresses before
    the first broken bond (``elastic``, :func:`elastic_stage`: there the two must agree to the
    relaxation's tolerance).
    """
    import time

    out = {}
    for mode in ("quasi_static", "dynamic"):
        start = time.perf_counter()
        history, samples, last = [], [], {}

        def on_start(c):
            mech = next(comp for comp in c.components if comp.name == "mechanics")
            step, count = mech.step, [0]

            def sampled(dt):
                step(dt)
                count[0] += 1
                if count[0] % sample_every == 0 or mech.mode == "quasi_static":
                    samples.append((mech.time, mech.stress()[2, 2], section_stress(mech, (0.5,))[0]))

            mech.step = sampled  # the coupler's sub-steps (a retried macro step resamples)

        def on_step(c, record):
            mech = next(comp for comp in c.components if comp.name == "mechanics")
            history.append((c.time, sum(mech.broken_bond_counts()), mech.stress()[2, 2], section_stress(mech, (0.5,))[0]))
            s = np.array(samples) if samples else np.full((1, 3), np.nan)
            back = np.flatnonzero(np.diff(s[:, 0]) < 0)  # a rollback: keep the samples of the accepted try
            last["samples"] = s[back[-1] + 1:] if len(back) else s
            samples.clear()

        c = run_coupled(scene_path, [f"time.end={end}", f"mechanics.mode={mode}", *extra], on_step, on_start)
        mech = next(comp for comp in c.components if comp.name == "mechanics")
        hyd = next(comp for comp in c.components if comp.name == "hydraulics")
        loose = loose_spheres(mech)
        vol = c.mesh.volumes[c.mesh.fluid_cells]
        s = last["samples"]
        box_volume = float(np.prod(mech._box[1] - mech._box[0]))
        out[mode] = dict(broken=mech.broken_bond_counts(), stress=float(mech.stress()[2, 2]),
                         stress_built=float(mech.stress()[2, 2]) * mech.volume() / box_volume, volume=mech.volume(),
                         section=section_stress(mech), history=np.array(history),
                         last_step=dict(stress=(s[:, 1].min(), s[:, 1].mean(), s[:, 1].max()),
                                        section=(s[:, 2].min(), s[:, 2].mean(), s[:, 2].max()), samples=len(s)),
                         positions=mech.positions.copy(), initial=mech._x0.copy(), wall=time.perf_counter() - start,
                         bond_state=mech.bond_state, temperature=np.array(c.fields["particle.temperature"]),
                         pressure=np.array(hyd.pressure), mean_pressure=float(np.average(np.asarray(hyd.pressure)[:len(vol)],
                                                                                         weights=vol)),
                         remeshes=sum(bool(r.remeshed) for r in c.records), mesh=c.mesh, loose=len(loose),
                         loose_displacement=float(np.max(np.linalg.norm(mech.positions[loose] - mech._x0[loose], axis=1),
                                                         initial=0.0)))
    q, d = out["quasi_static"], out["dynamic"]
    diff = np.linalg.norm(q["positions"] - d["positions"], axis=1)
    moved = np.linalg.norm(d["positions"] - d["initial"], axis=1)
    out["position_max"] = float(diff.max())
    out["position_rms"] = float(np.sqrt(np.mean(diff**2)))
    out["dynamic_displacement_max"] = float(moved.max())
    out["bonds_differing"] = int(np.count_nonzero(q["bond_state"] != d["bond_state"]))
    out["temperature_max"] = float(np.max(np.abs(q["temperature"] - d["temperature"])))
    pressure_q = q["pressure"]
    if q["remeshes"] or d["remeshes"]:  # not the same pores (without a remesh both keep the initial mesh's)
        from cosim.mesh.remap import Remap

        pressure_q = Remap(q["mesh"], d["mesh"]).vp_intensive(pressure_q)
    dp = pressure_q - d["pressure"]
    out["pressure_max"] = float(np.max(np.abs(dp)))
    out["pressure_rms"] = float(np.sqrt(np.average(dp**2, weights=d["mesh"].volumes[d["mesh"].fluid_cells])))
    out["elastic"] = elastic_stage(q["history"], d["history"])
    return out


def elastic_stage(history_q, history_d) -> dict:
    """Both modes before their first broken bond (rows ``time, broken, stress, section`` per macro step): the
    earlier of the two runs' last macro-step ends with no bond broken, ``t``, and each mode's stress and
    mid-section stress [Pa] there, interpolated linearly in time between its unbroken macro steps (the runs'
    adaptive steps part once one retries); NaN if either broke a bond at its first step."""
    rows = [h[h[:, 1] == 0] for h in (history_q, history_d)]
    if not all(len(r) for r in rows):
        return dict(time=float("nan"))
    t = min(r[-1, 0] for r in rows)
    return dict(time=float(t), stress=tuple(float(np.interp(t, r[:, 0], r[:, 2])) for r in rows),
                section=tuple(float(np.interp(t, r[:, 0], r[:, 3])) for r in rows))


def main(argv=None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description="§4 thermal contraction: quasi-static vs dynamic DEM on a shortened run")
    parser.add_argument("--scene", default=str(Path(__file__).with_name("thermal_contraction_bar.toml")))
    parser.add_argument("--end", type=float, default=0.01, help="shortened run [s]")
    parser.add_argument("--set", action="append", default=[], help="extra scene override key=value")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    r = compare_mechanics_modes(args.scene, args.end, args.set)
    for mode in ("quasi_static", "dynamic"):
        m = r[mode]
        lo, mean, hi = (v / 1e6 for v in m["last_step"]["section"])
        print(f"{mode:>12}: broken tension/shear {m['broken'][0]}/{m['broken'][1]}, stress_zz {m['stress'] / 1e6:.4g} MPa "
              f"(whole box; {m['stress_built'] / 1e6:.4g} MPa over the box as built, the published one over "
              f"{m['volume'] * 1e6:.4g} cm^3), section {' / '.join(f'{v / 1e6:.4g}' for v in m['section'])} MPa (z = 1/4, 1/2, 3/4; "
              f"last macro step {lo:.4g} - {hi:.4g}, mean {mean:.4g}, {m['last_step']['samples']} samples), "
              f"mean pore pressure {m['mean_pressure'] / 1e3:.2f} kPa, {m['loose']} spheres on < 3 bonds moved up to "
              f"{m['loose_displacement'] * 1e6:.3g} um, wall {m['wall']:.1f} s")
    e = r["elastic"]
    if np.isfinite(e["time"]):
        print(f"before the first broken bond (t = {e['time']:.4g} s): stress_zz (published) {e['stress'][0] / 1e6:.4g} / "
              f"{e['stress'][1] / 1e6:.4g} MPa, mid-section {e['section'][0] / 1e6:.4g} / {e['section'][1] / 1e6:.4g} MPa "
              f"(quasi-static / dynamic)")
    print(f"positions: largest difference {r['position_max'] * 1e6:.3g} um, RMS {r['position_rms'] * 1e6:.3g} um "
          f"(largest dynamic displacement {r['dynamic_displacement_max'] * 1e6:.3g} um); "
          f"bonds in a different state: {r['bonds_differing']}")
    print(f"sphere temperatures: largest difference {r['temperature_max']:.3g} K; pore pressures: largest difference "
          f"{r['pressure_max']:.3g} Pa, RMS {r['pressure_rms']:.3g} Pa; remeshes {r['quasi_static']['remeshes']} / "
          f"{r['dynamic']['remeshes']}")


if __name__ == "__main__":
    main()
