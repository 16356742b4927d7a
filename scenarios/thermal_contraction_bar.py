r"""The paper's thermal contraction test (Krzaczek & Tejchman, §4): a bonded bar with fixed ends cooled until it cracks.

The scene (scenarios/thermal_contraction_bar.toml, where the conditions are derived) is the §3 bar
with 80% water / 20% air in its pores, both end layers of spheres fixed (no translation, no
rotation), cooled from both ends; the spheres shrink as :math:`r = r_0 (1 + \beta (T - T_{ref}))`
with :math:`\beta = 8.3 \cdot 10^{-4}` 1/K, the fixed ends keep the bar from shortening and its
bonds go into tension. The ends lose heat at a given flux (the reading of the paper's Fig. 7 the
TOML explains; the held-ends reading is its commented alternative). A fixed-end chain cracks when its mean cooling reaches
:math:`\Delta T = T R / (E_c \beta d_0)` over its centre distance d0 (tests/solvers/mechanics; the bonds'
rest overlap expands with the spheres), here 26 MPa / (11 GPa x 8.3e-4) x R / d0 = 1.9 K at the
packing's median overlap: the crack timing tests the thermal field.

:func:`report` reads the run file and computes, next to the paper's values:

- **broken bonds** in tension and in shear over time (``assembly.broken_bonds_*``);
- **broken bonds by end layer**: both spheres in a fixed end layer, one of them, neither (fixed
  spheres shrink in place and cannot contract laterally: their bonds break first in any reading);
- **the macro-crack**: broken bonds between spheres neither of which is in a fixed end layer, binned
  along z in windows of one median diameter; the crack is the window with most of them, its
  **time** the first frame at which that window holds half of its final count, its **position**
  the distance of the window centre from the nearer end (paper: one tensile crack near the top edge);
- **the crack opening**: where the bar opened, the plane z at which the spheres within one median
  diameter above it have moved (along z, since the start) farther from those within one diameter
  below it than anywhere else (the pieces on either side of a crack between fixed ends contract
  towards their ends), the opening at the end (the bar's whole restrained contraction is
  beta dT L = 1.6 mm) and the first frame at which it was half of that; a crack's surface is rough,
  so this finds it where the count of broken bonds per window need not;
- **d50**: twice the median sphere radius at the start and at the end (paper 6.032 -> 5.837 mm,
  3.2%; the initial temperature is inferred from it in the TOML, so its change is not a
  prediction) and the diameter reduction per sphere along the bar (paper: smallest mid-bar);
- **temperature**: the highest sphere temperature at the end and its z (paper 333.44 K near the
  crack edge), the centre line (spheres within one d50 of the axis) and the mid-section (spheres
  within d50/2 of the plane x = centre);
- **pore pressure** in the damaged zone: the pores of the last mesh within d50/2 of the opened
  crack, their volume-mean pressure at the end and its drop from the initial 0.1 MPa (paper:
  0.0116 MPa, 0.0884 below the initial); the same, and the lowest, in the densest window.

PNGs: ``<run>_diameter.png``, ``<run>_temperature.png``, ``<run>_broken_bonds.png``, ``<run>_pressure.png``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

PAPER = {"d50_initial": 6.032e-3, "d50_final": 5.837e-3, "max_temperature": 333.44, "crack_pressure": 0.0116e6,
         "pressure_drop": 0.0884e6}


def end_layer_spheres(z, radius, z_min, z_max) -> np.ndarray:
    """Spheres reaching into the layer of one largest radius at either end (the DEM's fixed groups)."""
    thickness = float(np.max(radius))
    return (z - radius <= z_min + thickness) | (z + radius >= z_max - thickness)


def macro_crack(bonds, positions0, radius0, states, times, box) -> dict:
    """The window of one median diameter along z holding the most broken bonds not within the fixed ends.

    ``bonds`` (B, 2), ``positions0`` (P, 3) and ``radius0`` (P,) of the initial packing, ``states``
    (F, B) bond states per frame (0 intact, 1 tension, 2 shear), ``times`` (F,). Returns its
    centre z [m], distance from the nearer end [m], time [s] and the broken counts in it.
    """
    z_min, z_max = box[0][2], box[1][2]
    ends = end_layer_spheres(positions0[:, 2], radius0, z_min, z_max)
    # bonds touching a fixed sphere are left out: fixed spheres shrink in place and cannot contract
    # laterally, so their bonds break first whatever the bar does (counted apart: fixed_end_bonds)
    free = ~(ends[bonds[:, 0]] | ends[bonds[:, 1]])
    mid = 0.5 * (positions0[bonds[:, 0], 2] + positions0[bonds[:, 1], 2])
    width = 2.0 * float(np.median(radius0))
    final = (states[-1] != 0) & free
    centres = np.linspace(z_min + width / 2, z_max - width / 2, 200)
    counts = np.array([np.count_nonzero(final & (np.abs(mid - c) <= width / 2)) for c in centres])
    k = int(np.argmax(counts))
    zc = float(centres[k])
    inside = free & (np.abs(mid - zc) <= width / 2)
    per_frame = np.count_nonzero((states != 0) & inside[None, :], axis=1)
    half = np.flatnonzero(per_frame >= max(1, per_frame[-1] / 2))
    return dict(z=zc, from_end=min(zc - z_min, z_max - zc), width=width,
                time=float(times[half[0]]) if len(half) and per_frame[-1] else float("nan"),
                tension=int(np.count_nonzero(inside & (states[-1] == 1))),
                shear=int(np.count_nonzero(inside & (states[-1] == 2))),
                free_broken=int(np.count_nonzero(final)), mid=mid, free=free)


def crack_opening(positions, times, box, width) -> dict:
    """Where the bar opened: the plane z at which the mean axial displacement of the spheres within
    ``width`` above it exceeds that of the spheres within ``width`` below it by the most at the last
    frame (a crack between fixed ends takes the contraction of the pieces on either side: they move
    apart), tried every ``width / 20`` between the ends. ``positions`` (F, P, 3) per frame. Returns its
    z [m], distance from the nearer end [m], the opening [m] and the first time [s] at which the
    opening there reached half its final value."""
    z_min, z_max = box[0][2], box[1][2]
    z0 = positions[0][:, 2]
    planes = np.arange(z_min + width, z_max - width + width / 40, width / 20)

    def jumps(frame, at):
        dz = positions[frame][:, 2] - z0
        out = np.full(len(at), -np.inf)
        for k, c in enumerate(at):
            above, below = (z0 > c) & (z0 <= c + width), (z0 < c) & (z0 >= c - width)
            if np.any(above) and np.any(below):
                out[k] = dz[above].mean() - dz[below].mean()
        return out

    last = jumps(-1, planes)
    k = int(np.argmax(last))
    zc, opening = float(planes[k]), float(last[k])
    history = np.array([jumps(f, planes[k:k + 1])[0] for f in range(len(times))])
    half = np.flatnonzero(history >= opening / 2)
    return dict(z=zc, from_end=min(zc - z_min, z_max - zc), opening=opening,
                time=float(times[half[0]]) if len(half) and opening > 0 else float("nan"))


def fixed_end_bonds(bonds, positions0, radius0, states, box) -> np.ndarray:
    """Broken bonds per frame (F, 3): both spheres in a fixed end layer, one of them, neither."""
    ends = end_layer_spheres(positions0[:, 2], radius0, box[0][2], box[1][2])
    fixed = ends[bonds[:, 0]].astype(int) + ends[bonds[:, 1]]
    broken = states != 0
    return np.stack([np.count_nonzero(broken & (fixed == k)[None, :], axis=1) for k in (2, 1, 0)], axis=1)


def last_mesh_pores(data):
    """Centroids (n_vp, 3) [m] and volumes (n_vp,) [m^3] of the fluid cells of the last frame's mesh."""
    epoch = int(data["frame_epoch"][-1])
    mesh = data["mesh"][epoch]
    fluid = mesh["cell_kind"] == 0
    p = mesh["nodes"][mesh["cells"][fluid]]
    vol = np.abs(np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))) / 6.0
    return p.mean(axis=1), vol


def analyse(data: dict, bonds: np.ndarray, box) -> dict:
    """The §4 numbers from a run file read by :func:`cosim.io.read_run` (see the module docstring)."""
    f = data["fields"]
    t = data["time"]
    x0, x1 = f["particle.position"][0], f["particle.position"][-1]
    r0, r1 = f["particle.radius"][0], f["particle.radius"][-1]
    temp = f["particle.temperature"][-1]
    crack = macro_crack(bonds, x0, r0, f["bond.state"], t, box)
    d50 = 2.0 * float(np.median(r0))
    centre = 0.5 * (np.asarray(box[0]) + np.asarray(box[1]))
    axis = np.hypot(x1[:, 0] - centre[0], x1[:, 1] - centre[1]) <= d50
    k = int(np.argmax(temp))
    pressure = f["vp.pressure"][-1]
    pores, volumes = last_mesh_pores(data)
    n_vp = len(volumes)
    pressure = pressure[:n_vp]
    zone = np.abs(pores[:, 2] - crack["z"]) <= crack["width"] / 2
    p_initial = float(np.nanmean(f["vp.pressure"][0]))
    zone_mean = float(np.average(pressure[zone], weights=volumes[zone])) if np.any(zone) else float("nan")
    cut = crack_opening(f["particle.position"], t, box, crack["width"])
    cut_zone = np.abs(pores[:, 2] - cut["z"]) <= crack["width"] / 2
    cut["mean_pressure"] = float(np.average(pressure[cut_zone], weights=volumes[cut_zone])) if np.any(cut_zone) else float("nan")
    return dict(
        time=t, broken_tension=f["assembly.broken_bonds_tension"].ravel(), broken_shear=f["assembly.broken_bonds_shear"].ravel(),
        crack=crack, opened=cut, d50_initial=d50, d50_final=2.0 * float(np.median(r1)),
        reduction=1.0 - r1 / r0, z=x1[:, 2] - box[0][2], x=x1, temperature=temp,
        max_temperature=float(temp[k]), max_temperature_z=float(x1[k, 2] - box[0][2]),
        centre_line=(x1[axis, 2] - box[0][2], temp[axis]), mid_section=np.abs(x1[:, 0] - centre[0]) <= d50 / 2,
        pores=pores, pressure=pressure, zone=zone, initial_pressure=p_initial,
        zone_min_pressure=float(np.min(pressure[zone])) if np.any(zone) else float("nan"), zone_mean_pressure=zone_mean,
        min_pressure_over_time=np.nanmin(f["vp.pressure"], axis=1),
        by_fixed=fixed_end_bonds(bonds, x0, r0, f["bond.state"], box),
        reduction_mid_ends=reduction_mid_ends(x0[:, 2] - box[0][2], 1.0 - r1 / r0, box[1][2] - box[0][2]),
        advective_bound=advective_heat_bound(f))


def reduction_mid_ends(z, reduction, length) -> tuple[float, float]:
    """Mean diameter reduction [-] of the spheres in the middle fifth of the bar and in its two end fifths."""
    mid = np.abs(z - length / 2) <= length / 10
    ends = (z <= length / 5) | (z >= 4 * length / 5)
    return float(np.mean(reduction[mid])), float(np.mean(reduction[ends]))


def advective_heat_bound(fields, heat_capacity: float = 4182.0, temperature_span: float = 38.95) -> float:
    """Largest over frames of ``sum |M| c_l dT`` [W]: every channel's mass flux carrying water across the
    whole cooling ``dT``: a loose upper bound of the heat the pore flow carries (what thermal advection moves
    when on, what the scene would leave out with it off; most of these fluxes join pores at nearly one
    temperature)."""
    total = 0.0
    for name in ("channel.mass_flux", "contact_channel.mass_flux"):
        if name in fields:
            total = total + np.nansum(np.abs(fields[name]), axis=1)
    return float(np.max(total * heat_capacity * temperature_span)) if np.ndim(total) else 0.0


def table(result: dict) -> str:
    c, cut = result["crack"], result["opened"]
    rows = [
        ("densest window of broken free bonds: from the nearer end [mm]", "near the top edge", f"{c['from_end'] * 1e3:.1f} (z = {c['z'] * 1e3:.1f})"),
        ("densest window: time half its bonds were broken [s]", "-", f"{c['time']:.4g}"),
        ("broken bonds in the densest window, tension / shear", "tension", f"{c['tension']} / {c['shear']}"),
        ("opened crack: distance from the nearer end [mm]", "near the top edge",
         f"{cut['from_end'] * 1e3:.1f} (z = {cut['z'] * 1e3:.1f})"),
        ("opened crack: opening at the end [mm]", "-", f"{cut['opening'] * 1e3:.3f}"),
        ("opened crack: time it was half open [s]", "-", f"{cut['time']:.4g}"),
        ("mean pore pressure at the opened crack [MPa]", "0.0116", f"{cut['mean_pressure'] / 1e6:.4f}"),
        ("drop at the opened crack from the initial [MPa]", "0.0884",
         f"{(result['initial_pressure'] - cut['mean_pressure']) / 1e6:.4f}"),
        ("broken bonds in all, tension / shear", "-", f"{int(result['broken_tension'][-1])} / {int(result['broken_shear'][-1])}"),
        ("broken bonds: both spheres fixed / one fixed / none", "-", " / ".join(str(int(k)) for k in result["by_fixed"][-1])),
        ("d50 initial [mm] (the §3 packing)", "6.032", f"{result['d50_initial'] * 1e3:.3f}"),
        ("d50 final [mm]", "5.837", f"{result['d50_final'] * 1e3:.3f}"),
        ("d50 relative reduction [%]", f"{(1 - 5.837 / 6.032) * 100:.2f}",
         f"{(1 - result['d50_final'] / result['d50_initial']) * 100:.2f}"),
        ("diameter reduction, middle fifth / end fifths [%]", "smallest mid-bar",
         f"{result['reduction_mid_ends'][0] * 100:.3f} / {result['reduction_mid_ends'][1] * 100:.3f}"),
        ("highest sphere temperature at the end [K]", "333.44", f"{result['max_temperature']:.2f} (z = {result['max_temperature_z'] * 1e3:.1f} mm)"),
        ("lowest pore pressure in the densest window [MPa]", "-", f"{result['zone_min_pressure'] / 1e6:.4f}"),
        ("mean pore pressure in the densest window [MPa]", "-", f"{result['zone_mean_pressure'] / 1e6:.4f}"),
        ("drop of the densest window's mean from the initial [MPa]", "-", f"{(result['initial_pressure'] - result['zone_mean_pressure']) / 1e6:.4f}"),
        ("loose bound of the heat the flow carries, sum |M| c_l 39 K [W]", "-", f"{result['advective_bound']:.3g}"),
    ]
    w = max(len(r[0]) for r in rows)
    lines = [f"{'quantity':<{w}}  {'paper':>18}  here"]
    lines += [f"{a:<{w}}  {b:>18}  {c_}" for a, b, c_ in rows]
    return "\n".join(lines)


def plot(result: dict, stem: Path) -> list[Path]:
    """The four PNGs of the module docstring."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    zc, zo = result["crack"]["z"] * 1e3, result["opened"]["z"] * 1e3

    def save(fig, name):
        path = stem.with_name(f"{stem.name}_{name}.png")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    fig, ax = plt.subplots(figsize=(6, 4))
    sc = ax.scatter(result["reduction"] * 100, result["z"] * 1e3, c=result["x"][:, 0] * 1e3, s=10, cmap="viridis")
    ax.axhline(zc, color="C3", lw=0.8, ls="--", label="densest window of broken free bonds")
    ax.axhline(zo, color="C1", lw=1.0, ls="-", label="opened crack")
    ax.set_xlabel("diameter reduction 1 - d/d0 [%]")
    ax.set_ylabel("z [mm]")
    fig.colorbar(sc, ax=ax, label="x [mm]")
    ax.legend(loc="best", fontsize=8)
    save(fig, "diameter")

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4.5))
    mid = result["mid_section"]
    sc = a1.scatter(result["x"][mid, 1] * 1e3, result["z"][mid] * 1e3, c=result["temperature"][mid], s=25, cmap="inferno")
    fig.colorbar(sc, ax=a1, label="sphere temperature [K]")
    a1.set_xlabel("y [mm]")
    a1.set_ylabel("z [mm]")
    a1.set_title("mid-section (|x - x_c| < d50/2)")
    z, temp = result["centre_line"]
    order = np.argsort(z)
    a2.plot(temp[order], z[order] * 1e3, "o-", ms=3)
    a2.axhline(zc, color="C3", lw=0.8, ls="--")
    a2.axhline(zo, color="C1", lw=1.0, ls="-")
    a2.set_xlabel("sphere temperature [K]")
    a2.set_ylabel("z [mm]")
    a2.set_title("centre line (spheres within d50 of the axis)")
    save(fig, "temperature")

    fig, ax = plt.subplots(figsize=(6, 4))
    t = np.maximum(result["time"], 1e-6)
    ax.semilogx(t, result["broken_tension"], label="tension")
    ax.semilogx(t, result["broken_shear"], label="shear")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("broken bonds")
    ax.legend()
    save(fig, "broken_bonds")

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4))
    a1.scatter(result["pressure"] / 1e6, result["pores"][:, 2] * 1e3 - 0.0, s=2, alpha=0.5)
    a1.axhline(zc, color="C3", lw=0.8, ls="--")
    a1.axhline(zo, color="C1", lw=1.0, ls="-")
    a1.set_xlabel("pore pressure at the end [MPa]")
    a1.set_ylabel("z [mm]")
    a2.semilogx(t, result["min_pressure_over_time"] / 1e6)
    a2.set_xlabel("time [s]")
    a2.set_ylabel("lowest pore pressure [MPa]")
    save(fig, "pressure")
    return paths


def report(path, scene) -> dict:
    """After ``cosim run scenarios/thermal_contraction_bar.toml``: the table next to the paper and the PNGs."""
    from cosim.build import build_specimen
    from cosim.io import read_run

    data = read_run(path)
    specimen = build_specimen(scene)  # deterministic: the run's bonds and box
    result = analyse(data, np.asarray(specimen.bonds, dtype=np.int64), specimen.box)
    result["pngs"] = plot(result, Path(path).with_suffix(""))
    print(table(result))
    print("wrote " + ", ".join(str(p) for p in result["pngs"]))
    return result


def run_coupled(scene_path, overrides=(), on_step=None, on_start=None):
    """Build ``scene_path`` with ``overrides`` (``key=value``) and run it to its end in memory; returns the coupler.

    ``on_start(coupler)`` after the initial exchange, ``on_step(coupler, record)`` after every macro step."""
    from cosim.run import build
    from cosim.scene import load_scene

    scene = load_scene(scene_path, list(overrides))
    _, coupler = build(scene)
    coupler.initialize()
    if on_start is not None:
        on_start(coupler)
    coupler.run(float(scene.time.end), on_step)
    return coupler


def main(argv=None) -> None:
    """``python -m scenarios.thermal_contraction_bar --end 0.15``: quasi-static against dynamic on a shortened
    run (:mod:`scenarios.thermal_contraction_modes`)."""
    from scenarios.thermal_contraction_modes import main as compare

    compare(argv)


if __name__ == "__main__":
    main()
