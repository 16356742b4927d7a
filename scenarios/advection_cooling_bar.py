r"""The paper's advection test: the §3 bar cooled from both ends while 0.9 MPa drives water up through it.

Krzaczek & Tejchman ("Effect of advection on cooling of bar specimen") report, after 100 s: the
largest centre-line temperature difference between diffusion only and diffusion + advection
1.09 K, a maximum Péclet number of 24 in the fluid, a fluid velocity that "did not exceed"
8.92e-9 m/s, a pressure varying about linearly from bottom to top, fluid densities 995.7–1012.5
kg/m³ and 0.008 K across the mid cross-section. :func:`report` runs the diffusion-only twin of the
scene (the same scene with ``thermal.advection = false``), and computes ours:

- **centre-line difference**: the cell temperatures along the vertical centre line of both runs
  at the last frame, the largest absolute difference [K];
- **fluid velocity** of a channel: its volume flux over its cross-section,
  :math:`v = |M| / (\rho\, h\, w)` [m/s] (M the channel mass flux, h the hydraulic aperture, w its width),
  the mean velocity of the plane Poiseuille flow in it; and the Darcy velocity of the bar,
  :math:`u = \dot m_{in} / (\rho A)` (the inflow through the bottom face over the bar's section);
- **Péclet number** of a channel: :math:`Pe = v L / \alpha_w` with L the channel length and
  :math:`\alpha_w = \lambda_w / (\rho_w c_{p,w})` the water's diffusivity (the local, cell-scale
  Péclet number of the fluid); and the bar's :math:`Pe_L = \rho_w c_{p,w} u L_{bar} / \lambda_{eff}`;
- **pressure profile**: pore pressures binned along z, with the coefficient of determination of a
  straight line through them (1 = linear);
- **density range** of the pore water; the **mid cross-section difference**: the largest minus the
  smallest temperature of the cells cut by the plane z = L/2.

The paper's numbers cannot all hold at once: a velocity of 8.92e-9 m/s carries the water 0.9 µm in
100 s and, on a 50 mm bar, gives a Péclet number of 0.003 (not 24), an advective heat flux
:math:`\rho_w c_w u \Delta T` of 1.1 W/m² against ~8e3 W/m² of conduction at the fronts, and no visible change of
the temperature. The report therefore calibrates the one free hydraulic parameter, the residual
contact aperture h0, to the paper's headline result (1.09 K), and reports the velocity that this
needs next to the paper's 8.92e-9 m/s.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

PAPER = {"centre_line_difference": 1.09, "max_peclet": 24.0, "max_velocity": 8.92e-9,
         "density_min": 995.7, "density_max": 1012.5, "mid_section_difference": 0.008}


@dataclass
class AdvectionResult:
    z: np.ndarray  # [m] centre-line sample positions
    with_advection: np.ndarray  # [K]
    diffusion_only: np.ndarray  # [K]
    centre_line_difference: float  # [K]
    max_velocity: float  # [m/s] largest channel velocity
    darcy_velocity: float  # [m/s]
    max_peclet: float  # channel Péclet number
    bar_peclet: float
    pressure_z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pressure_profile: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pressure_linearity: float = float("nan")
    density_range: tuple[float, float] = (float("nan"), float("nan"))
    mid_section_difference: float = float("nan")
    pngs: list = field(default_factory=list)

    def table(self) -> str:
        rows = [
            ("centre-line difference, advection - diffusion only [K]", PAPER["centre_line_difference"], self.centre_line_difference),
            ("largest channel velocity |M|/(rho h w) [m/s]", PAPER["max_velocity"], self.max_velocity),
            ("Darcy velocity of the bar [m/s]", None, self.darcy_velocity),
            ("largest channel Peclet number v L / alpha_w", PAPER["max_peclet"], self.max_peclet),
            ("bar Peclet number rho_w c_w u L / lambda_eff", None, self.bar_peclet),
            ("pressure profile: R^2 of a straight line", None, self.pressure_linearity),
            ("pore water density min [kg/m^3]", PAPER["density_min"], self.density_range[0]),
            ("pore water density max [kg/m^3]", PAPER["density_max"], self.density_range[1]),
            ("mid cross-section temperature difference [K]", PAPER["mid_section_difference"], self.mid_section_difference),
        ]
        width = max(len(r[0]) for r in rows)
        lines = [f"{'quantity':<{width}}  {'paper':>10}  {'here':>10}"]
        for name, paper, ours in rows:
            p = "-" if paper is None else f"{paper:.4g}"
            lines.append(f"{name:<{width}}  {p:>10}  {ours:>10.4g}")
        return "\n".join(lines)


def centre_line_cells(mesh, n_line: int = 201):
    """Cells along the vertical centre line of the bar and the z of their centroids [m]."""
    from cosim.mesh.remap import locate_points

    lo, hi = mesh.box
    length = hi[2] - lo[2]
    z = lo[2] + np.linspace(1e-9, 1 - 1e-9, n_line) * length
    centre = 0.5 * (lo + hi)
    points = np.column_stack([np.full(n_line, centre[0]), np.full(n_line, centre[1]), z])
    cells = locate_points(mesh, points)
    return cells, mesh.centroids[cells, 2] - lo[2]


def channel_velocities(mesh, fields: dict, frame: int, gamma: float = 1.0):
    """Mean velocity [m/s], length [m] and mid-point of every face and contact channel at ``frame``."""
    rho = fields["vp.liquid_density"][frame]
    face_flux = fields["channel.mass_flux"][frame]
    i, j = mesh.channel_vp[:, 0], mesh.channel_vp[:, 1]
    up = np.where(face_flux >= 0, i, j)
    area = gamma * mesh.channel_aperture * mesh.channel_width
    v = [np.abs(face_flux) / (rho[up] * np.maximum(area, 1e-300))]
    length = [mesh.channel_length]
    pores = [mesh.channel_vp]
    if "contact_channel.mass_flux" in fields and len(mesh.contact_channel_vp):
        flux = fields["contact_channel.mass_flux"][frame]
        h = fields["contact_channel.aperture"][frame]
        ci, cj = mesh.contact_channel_vp[:, 0], mesh.contact_channel_vp[:, 1]
        up = np.where(flux >= 0, ci, cj)
        v.append(np.abs(flux) / (rho[up] * np.maximum(h * mesh.contact_channel_width, 1e-300)))
        length.append(mesh.contact_channel_length)
        pores.append(mesh.contact_channel_vp)
    centres = mesh.centroids[mesh.fluid_cells]
    pores = np.concatenate(pores)
    direction = centres[pores[:, 1]] - centres[pores[:, 0]]
    return np.concatenate(v), np.concatenate(length), 0.5 * (centres[pores[:, 0]] + centres[pores[:, 1]]), direction, pores


def analyse(mesh, fields: dict, twin_temperature, scene, frame: int = -1) -> AdvectionResult:
    """The paper's quantities from the fields of the advection run and the twin's cell temperatures."""
    t_adv = fields["cell.temperature"][frame]
    cells, z = centre_line_cells(mesh)
    difference = float(np.abs(t_adv[cells] - twin_temperature[cells]).max())
    water = scene.thermal.options().get("fluid", {})
    rho_w, c_w, lam_w = water.get("density", 1000.0), water.get("heat_capacity", 4180.0), water.get("thermal_conductivity", 0.6)
    gamma = scene.hydraulics.options().get("gamma", 1.0)
    v, length, _, _, _ = channel_velocities(mesh, fields, frame, gamma)
    alpha_w = lam_w / (rho_w * c_w)
    peclet = v * length / alpha_w
    lo, hi = mesh.box
    section = (hi[0] - lo[0]) * (hi[1] - lo[1])
    bottom = mesh.boundary_faces("zmin")
    inflow = -float(fields["boundary.mass_flux"][frame][bottom].sum())  # positive out of the specimen
    rho = fields["vp.liquid_density"][frame]
    darcy = inflow / (float(np.median(rho)) * section)
    # eq. 14's effective conductivity of the bar (volume mean), for the bar's Péclet number
    fluid = mesh.cell_kind == 0
    solid = next(iter(scene.materials.values()))
    lam = np.where(fluid, lam_w, solid.thermal_conductivity)
    lam_eff = float(np.dot(mesh.volumes, lam) / mesh.volumes.sum())
    bar_peclet = rho_w * c_w * darcy * (hi[2] - lo[2]) / lam_eff
    # pressure along the bar
    pressure = fields["vp.pressure"][frame]
    pz = mesh.centroids[mesh.fluid_cells, 2] - lo[2]
    edges = np.linspace(0.0, hi[2] - lo[2], 26)
    which = np.clip(np.digitize(pz, edges) - 1, 0, len(edges) - 2)
    weights = mesh.volumes[mesh.fluid_cells]
    total = np.bincount(which, weights=weights, minlength=len(edges) - 1)
    mean_p = np.bincount(which, weights=weights * pressure, minlength=len(edges) - 1) / np.maximum(total, 1e-300)
    mids = 0.5 * (edges[1:] + edges[:-1])
    ok = total > 0
    fit = np.polyfit(mids[ok], mean_p[ok], 1)
    residual = mean_p[ok] - np.polyval(fit, mids[ok])
    r2 = 1.0 - float(residual @ residual) / float(((mean_p[ok] - mean_p[ok].mean()) ** 2).sum())
    # mid cross-section: cells whose z-range contains the mid-plane
    zmid = 0.5 * (lo[2] + hi[2])
    zs = mesh.nodes[mesh.cells, 2]
    cut = (zs.min(axis=1) <= zmid) & (zs.max(axis=1) >= zmid)
    return AdvectionResult(z, t_adv[cells], twin_temperature[cells], difference, float(v.max()), darcy,
                           float(peclet.max()), bar_peclet, mids[ok], mean_p[ok], r2,
                           (float(rho.min()), float(rho.max())), float(np.ptp(t_adv[cut])))


def _figure(size=(6.4, 4.2)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=120)
    FigureCanvasAgg(fig)
    return fig


def plot(result: AdvectionResult, mesh, fields: dict, gamma: float, stem: Path) -> list[Path]:
    """Three PNGs: centre line with and without advection, pressure along the bar, mid-plane velocities."""
    paths = []
    fig = _figure()
    ax = fig.add_subplot()
    ax.plot(result.z * 1e3, result.diffusion_only, "C0.", ms=3, label="diffusion only")
    ax.plot(result.z * 1e3, result.with_advection, "C3.", ms=3, label="diffusion + advection")
    ax.set_xlabel("position along the vertical centre line z [mm] (inflow at z = 0)")
    ax.set_ylabel("temperature [K]")
    ax.set_title(f"t = 100 s: largest difference {result.centre_line_difference:.2f} K (paper 1.09 K)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(stem.with_name(stem.name + ".centre_line.png"))
    fig.savefig(paths[-1])

    fig = _figure()
    ax = fig.add_subplot()
    ax.plot(result.pressure_z * 1e3, result.pressure_profile / 1e6, "C2o-", ms=3)
    ax.set_xlabel("z [mm]")
    ax.set_ylabel("pore pressure, volume mean per slice [MPa]")
    ax.set_title(f"pressure along the bar (R² of a line {result.pressure_linearity:.4f})", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(stem.with_name(stem.name + ".pressure.png"))
    fig.savefig(paths[-1])

    v, _, mid, direction, _ = channel_velocities(mesh, fields, -1, gamma)
    lo, hi = mesh.box
    ymid = 0.5 * (lo[1] + hi[1])
    slab = np.abs(mid[:, 1] - ymid) < 0.05 * (hi[1] - lo[1])
    unit = direction / np.maximum(np.linalg.norm(direction, axis=1), 1e-300)[:, None]
    flux = np.concatenate([fields["channel.mass_flux"][-1], fields.get("contact_channel.mass_flux", np.zeros((1, 0)))[-1]])
    # arrows of one length (the direction of the flow), coloured by log10 of the speed: the speeds span
    # many decades, so arrows scaled by speed show only the fastest channels
    moving = slab & (v > 0)
    vec = np.sign(flux)[:, None] * unit
    fig = _figure((4.0, 7.0))
    ax = fig.add_subplot()
    q = ax.quiver(mid[moving, 0] * 1e3, mid[moving, 2] * 1e3, vec[moving, 0], vec[moving, 2], np.log10(v[moving]),
                  cmap="viridis", angles="xy", scale_units="xy", scale=1.0, width=0.006)
    fig.colorbar(q, ax=ax, label="log10 channel velocity [m/s]")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_aspect("equal")
    ax.set_title("flow direction in the mid-plane y = 5 mm\n(arrows 1 mm long)", fontsize=9)
    fig.tight_layout()
    paths.append(stem.with_name(stem.name + ".velocity.png"))
    fig.savefig(paths[-1])
    return paths


def diffusion_twin(scene):
    """The same scene with thermal advection off (the paper's blue curve). The pore network still
    runs, so that both runs see the same pore water (density, hence heat capacity): only the
    advection differs."""
    from cosim.scene import scene_from_dict

    data = scene.model_dump(mode="json")
    data = {k: v for k, v in data.items() if v is not None}
    if "fluids" not in scene.model_fields_set:  # the dump writes the defaults; the scene chose its liquid in hydraulics
        data.pop("fluids", None)
    data["thermal"]["advection"] = False
    data["output"] = {"every": data["output"].get("every", 1), "fields": ["cell.temperature"], "particles": False}
    return scene_from_dict(data)


def run_twin(scene, out: Path):
    """Run ``scene``'s diffusion-only twin through its coupler into ``out``; its
    :class:`scenarios.runner.ScenarioRun` (the built run, its mesh, the run file)."""
    from scenarios.runner import run_scene

    return run_scene(diffusion_twin(scene), out)


def report(path, scene) -> AdvectionResult:
    """After ``cosim run scenarios/advection_cooling_bar.toml``: run the diffusion-only twin beside the
    run file (``<stem>.diffusion.h5``), print the paper's numbers next to ours, write three PNGs."""
    from cosim.io import read_run

    path = Path(path)
    stem = path.with_suffix("")
    twin = run_twin(scene, stem.with_name(stem.name + ".diffusion.h5"))
    twin_temperature = read_run(twin.path)["fields"]["cell.temperature"][-1]
    mesh = twin.run.mesh  # the scene's own deterministic mesh (the twin differs only in thermal.advection)
    data = read_run(path)
    fields = data["fields"]
    result = analyse(mesh, fields, twin_temperature, scene)
    result.pngs = plot(result, mesh, fields, scene.hydraulics.options().get("gamma", 1.0), stem)
    h0 = scene.hydraulics.options().get("contact_aperture")
    print(f"advection_cooling_bar (contact aperture h0 = {h0} m):\n{result.table()}\nplots: "
          + ", ".join(str(p) for p in result.pngs))
    return result
