"""Uniaxial tension of a bonded concrete-like bar between velocity-driven plates (bonded DEM only).

:func:`run` builds the bar (:func:`cosim.specimen.bar_specimen`), pulls the sphere layers at its
two ends apart at a nominal strain rate and returns the stress-strain curve; :func:`main` writes it
as a PNG. Stress is the mean plate reaction over the cross-section [Pa], tension positive; strain is
the change of the distance between the two plates' mean centres over its initial value.

    python -m scenarios.uniaxial_tension_bar [--out uniaxial_tension_bar.png]
"""

from __future__ import annotations

import argparse
import logging

import numpy as np

from cosim.fields import FieldStore
from cosim.specimen import bar_specimen
from solvers.mechanics.dem import DemMechanics

log = logging.getLogger(__name__)


def run(width=5e-3, height=10e-3, radius_range=(0.4e-3, 0.6e-3), *, porosity=0.3, overlap=0.4, seed=2,
        strain_rate=0.7, max_strain=3e-3, stop_fraction=0.5, materials=None, options=None, sample_every=10,
        sign=1):
    """Load the bar until the stress falls below ``stop_fraction`` of its peak or ``|strain| > max_strain``.

    ``strain_rate`` [1/s] sets the plate speeds ``strain_rate * height / 2`` each; ``sign = -1``
    compresses instead. ``options`` are extra ``mechanics`` options. Returns a dict of arrays
    ``time`` [s], ``strain`` [-], ``stress`` [Pa], ``broken_tension``, ``broken_shear`` and the
    scalars ``peak_stress`` [Pa], ``peak_strain``, ``n_particles``, ``n_bonds``.
    """
    specimen = bar_specimen(width, height, radius_range, porosity=porosity, overlap=overlap, seed=seed)
    v = sign * strain_rate * height / 2
    opts = dict(options or {})
    opts["boundaries"] = [{"region": "zmin", "kind": "velocity", "velocity": [0, 0, -v]},
                          {"region": "zmax", "kind": "velocity", "velocity": [0, 0, v]}]
    dem = DemMechanics(specimen, materials, opts)
    dem.initialize(None, FieldStore())
    bottom, top = dem.groups["zmin"], dem.groups["zmax"]
    gauge0 = dem.positions[top, 2].mean() - dem.positions[bottom, 2].mean()
    area = width * (specimen.box_size[1])
    rows = []
    peak, step, dt = 0.0, 0, 0.0
    while True:
        if step % 500 == 0:
            dt = 0.9 * dem.max_dt()  # new contacts stiffen the assembly
        dem.step(dt)
        step += 1
        if step % sample_every:
            continue
        strain = (dem.positions[top, 2].mean() - dem.positions[bottom, 2].mean()) / gauge0 - 1
        stress = 0.5 * (dem.group_force("zmin")[2] - dem.group_force("zmax")[2]) / area
        rows.append((dem.time, strain, stress, *dem.broken_bond_counts()))
        peak = max(peak, sign * stress)
        if sign * stress < stop_fraction * peak or sign * strain > max_strain:
            break
    t, e, s, bt, bs = (np.array(c) for c in zip(*rows))
    k = int(np.argmax(sign * s))
    log.info("uniaxial bar: %d spheres, %d bonds, peak %.3g Pa at strain %.3g after %d steps",
             specimen.n_particles, len(specimen.bonds), s[k], e[k], step)
    return dict(time=t, strain=e, stress=s, broken_tension=bt.astype(np.int64), broken_shear=bs.astype(np.int64),
                peak_stress=float(s[k]), peak_strain=float(e[k]), n_particles=specimen.n_particles,
                n_bonds=len(specimen.bonds))


def plot(result, path) -> None:
    """Stress-strain curve with the broken-bond count on a second axis, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(result["strain"] * 1e3, result["stress"] / 1e6, color="C0")
    ax.set_xlabel("strain [1e-3]")
    ax.set_ylabel("stress [MPa]", color="C0")
    ax.set_title(f"uniaxial tension, {result['n_particles']} spheres, {result['n_bonds']} bonds")
    twin = ax.twinx()
    twin.plot(result["strain"] * 1e3, result["broken_tension"] + result["broken_shear"], color="C3", lw=0.8)
    twin.set_ylabel("broken bonds", color="C3")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="uniaxial tension of a bonded DEM bar")
    parser.add_argument("--out", default="uniaxial_tension_bar.png")
    parser.add_argument("--strain-rate", type=float, default=0.7)
    args = parser.parse_args(argv)
    result = run(strain_rate=args.strain_rate)
    plot(result, args.out)
    print(f"peak {result['peak_stress'] / 1e6:.2f} MPa at strain {result['peak_strain']:.3e}; wrote {args.out}")


if __name__ == "__main__":
    main()


def report(path, scene) -> dict:
    """After ``cosim run scenarios/uniaxial_tension_bar.toml``: the stress-strain PNG from the run file.

    Stress is the zz component of the assembly's Love-Weber stress [Pa] (tension positive); the
    nominal strain is the plates' separation rate times time over the bar height.
    """
    from pathlib import Path

    from cosim.io import read_run

    run_data = read_run(path)
    t = run_data["time"]
    stress = run_data["fields"]["assembly.stress"][:, 2, 2]
    vz = [b["velocity"][2] for b in scene.mechanics.options()["boundaries"]]
    height = scene.specimen.size[2]
    strain = (max(vz) - min(vz)) * t / height
    tension = run_data["fields"]["assembly.broken_bonds_tension"]
    shear = run_data["fields"]["assembly.broken_bonds_shear"]
    broken = tension + shear
    bond_count = run_data["fields"]["bond.state"].shape[1]
    result = dict(strain=strain, stress=stress, broken_tension=tension, broken_shear=shear,
                  n_particles=run_data["particles"]["position"].shape[1], n_bonds=bond_count)
    png = Path(path).with_suffix(".png")
    plot(result, png)
    k = int(np.argmax(stress))
    print(f"peak {stress[k] / 1e6:.2f} MPa at nominal strain {strain[k]:.3e}; {int(broken[-1])} bonds broken; wrote {png}")
    return result
