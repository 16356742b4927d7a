"""Effective permeability of the intact heat bar (porosity 0.10) against the contact channels'
residual aperture h0, and the figure docs/hydraulics_contacts_k.png.

Run:  python benchmarks/contact_permeability.py
"""

from __future__ import annotations

import time

import numpy as np

from cosim.build import build_specimen
from cosim.mesh import build_mesh
from cosim.scene import load_scene
from solvers.hydraulics.vpn.permeability import effective_permeability


def main():
    scene = load_scene("scenarios/heat_diffusion_bar.toml")
    spec = build_specimen(scene)
    t = time.perf_counter()
    mesh = build_mesh(spec, scene.mesh.resolution, seed=scene.specimen.seed)
    print(f"mesh {time.perf_counter() - t:.2f} s: {mesh.n_vp} pores, {mesh.n_channels} face channels, "
          f"{len(mesh.contact_channel_vp)} contact channels, {len(mesh.contact_sheets.pairs)} contacts")
    h0s = np.array([1e-8, 3e-8, 1e-7, 3e-7, 5e-7, 1e-6, 3e-6, 1e-5, 3e-5])
    ks = []
    print(f"{'h0 [m]':>10} {'k [m^2]':>12} {'k/h0^3 [1/m]':>14} {'sections spread':>16} {'solve [s]':>10}")
    for h0 in h0s:
        t = time.perf_counter()
        r = effective_permeability(mesh, "z", contact_aperture=h0)
        spread = np.ptp(r.sections) / r.permeability
        ks.append(r.permeability)
        print(f"{h0:10.1e} {r.permeability:12.4e} {r.permeability / h0**3:14.2f} {spread:16.1e} {time.perf_counter() - t:10.2f}")
    face = effective_permeability(mesh, "z", contact_channels=False).permeability
    print(f"face channels only: k = {face:.3e} m^2 (no through-path)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.loglog(h0s, ks, "o", label="network (face + contact channels)")
    ax.loglog(h0s, ks[5] / h0s[5] ** 3 * h0s**3, "-", label=r"$\propto h_0^3$")
    ax.axhspan(1e-18, 1e-16, color="0.9", label="concrete, measured")
    ax.axvline(5e-7, color="0.5", ls=":", label=r"default $h_0$")
    ax.set_xlabel(r"residual contact aperture $h_0$ [m]")
    ax.set_ylabel(r"effective permeability $k$ [m$^2$]")
    ax.set_title("intact heat bar, porosity 0.10")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig("docs/hydraulics_contacts_k.png", dpi=120)
    print("wrote docs/hydraulics_contacts_k.png")


if __name__ == "__main__":
    main()
