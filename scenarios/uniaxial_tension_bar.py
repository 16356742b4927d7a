"""Uniaxial tension of a bonded concrete-like bar between velocity-driven plates (bonded DEM only).

:func:`run` runs the scene file for a given bar through its coupler, pulling the sphere layers at
its two ends apart at a nominal strain rate, and returns the stress-strain curve of :func:`analyse`
(also the report of ``cosim run``); :func:`main` writes it as a PNG. Stress is the zz component of
the assembly's Love-Weber stress [Pa], tension positive; strain is the nominal one, the plates'
separation over the bar height.

    python -m scenarios.uniaxial_tension_bar [--out uniaxial_tension_bar.png]
"""

from __future__ import annotations

import argparse
import logging

import numpy as np

log = logging.getLogger(__name__)


def bar_scene(width=5e-3, height=10e-3, radius_range=(0.4e-3, 0.6e-3), *, porosity=0.3, overlap=0.4, seed=2,
              strain_rate=0.7, max_strain=3e-3, materials=None, options=None, sample_dt=5e-6, sign=1):
    """``scenarios/uniaxial_tension_bar.toml`` for a ``width x width x height`` bar [m] pulled (``sign =
    -1``: pushed) at the nominal ``strain_rate`` [1/s] (plates at ``strain_rate * height / 2`` each)
    until ``|strain| >= max_strain``, a frame every ``sample_dt`` [s]; ``options`` are extra
    ``mechanics`` options, ``materials`` a list of :class:`cosim.materials.Material` (default the scene's)."""
    from scenarios.runner import scenario_scene

    v = sign * strain_rate * height / 2
    n_steps = max(1, int(np.ceil(max_strain / strain_rate / sample_dt - 1e-9)))
    mechanics = dict(options or {})
    mechanics["boundaries"] = [{"region": "zmin", "kind": "velocity", "velocity": [0.0, 0.0, -v]},
                               {"region": "zmax", "kind": "velocity", "velocity": [0.0, 0.0, v]}]
    replace = {} if materials is None else {"materials": {f"material_{k}": m.model_dump() for k, m in enumerate(materials)}}
    return scenario_scene("uniaxial_tension_bar", {
        "specimen": {"size": [width, width, height], "radius_range": list(radius_range), "porosity": porosity,
                     "overlap": overlap, "seed": seed},
        "mechanics": mechanics,
        "coupling": {"dt": sample_dt},
        "time": {"end": n_steps * sample_dt},
    }, replace=replace)


def run(width=5e-3, height=10e-3, radius_range=(0.4e-3, 0.6e-3), *, porosity=0.3, overlap=0.4, seed=2,
        strain_rate=0.7, max_strain=3e-3, stop_fraction=0.5, materials=None, options=None, sample_dt=5e-6,
        sign=1, out=None):
    """Load the bar (:func:`bar_scene`, the scene file through its coupler into the run file ``out``,
    default a temporary one) to ``|strain| = max_strain``; the curve of :func:`analyse` ends where the
    stress falls below ``stop_fraction`` of its peak.

    Returns a dict of arrays ``time`` [s], ``strain`` [-], ``stress`` [Pa], ``broken_tension``,
    ``broken_shear`` and the scalars ``peak_stress`` [Pa], ``peak_strain``, ``n_particles``, ``n_bonds``.
    """
    from scenarios.runner import run_file, run_scene

    scene = bar_scene(width, height, radius_range, porosity=porosity, overlap=overlap, seed=seed,
                      strain_rate=strain_rate, max_strain=max_strain, materials=materials, options=options,
                      sample_dt=sample_dt, sign=sign)
    with run_file(out) as path:
        run_scene(scene, path)
        result = analyse(path, scene, stop_fraction)
    log.info("uniaxial bar: %d spheres, %d bonds, peak %.3g Pa at strain %.3g", result["n_particles"],
             result["n_bonds"], result["peak_stress"], result["peak_strain"])
    return result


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


def analyse(path, scene, stop_fraction=None) -> dict:
    """The stress-strain curve of the run file ``path`` of ``scene`` (the dict of :func:`run`).

    Stress is the zz component of the assembly's Love-Weber stress [Pa] (tension positive); the
    nominal strain is the plates' separation rate times time over the bar height. With
    ``stop_fraction`` the curve ends at the first frame after the peak whose stress (in the loading
    direction) is below ``stop_fraction`` of the peak.
    """
    from cosim.io import read_run

    run_data = read_run(path)
    t = run_data["time"]
    stress = run_data["fields"]["assembly.stress"][:, 2, 2]
    vz = {b["region"]: b["velocity"][2] for b in scene.mechanics.options()["boundaries"]}
    strain = (vz["zmax"] - vz["zmin"]) * t / scene.specimen.size[2]
    sign = 1.0 if vz["zmax"] >= vz["zmin"] else -1.0
    tension = run_data["fields"]["assembly.broken_bonds_tension"].reshape(len(t))
    shear = run_data["fields"]["assembly.broken_bonds_shear"].reshape(len(t))
    end = len(t)
    if stop_fraction is not None:
        k = int(np.argmax(sign * stress))
        below = np.flatnonzero(sign * stress[k:] < stop_fraction * sign * stress[k])
        end = k + int(below[0]) + 1 if below.size else len(t)
    k = int(np.argmax(sign * stress[:end]))
    return dict(time=t[:end], strain=strain[:end], stress=stress[:end], broken_tension=tension[:end],
                broken_shear=shear[:end], peak_stress=float(stress[k]), peak_strain=float(strain[k]),
                n_particles=run_data["particles"]["position"].shape[1], n_bonds=run_data["fields"]["bond.state"].shape[1])


def report(path, scene) -> dict:
    """After ``cosim run scenarios/uniaxial_tension_bar.toml``: the stress-strain PNG from the run file
    (:func:`analyse`)."""
    from pathlib import Path

    result = analyse(path, scene)
    png = Path(path).with_suffix(".png")
    plot(result, png)
    broken = result["broken_tension"] + result["broken_shear"]
    print(f"peak {result['peak_stress'] / 1e6:.2f} MPa at nominal strain {result['peak_strain']:.3e}; "
          f"{int(broken[-1])} bonds broken; wrote {png}")
    return result
