"""The paper's §3 validation: a bonded bar of spheres with water-filled pores, initially 323.16 K,
both z ends held at 293.16 K, cooled for 100 s, against the Fourier series of eq. 11–12.

**Properties.** The equivalent solid of the paper has, by the volume averages of eq. 14,
:math:`\\lambda_{eff} = 3.357` W/(m K), :math:`c_{p,eff} = 929.51` J/(kg K),
:math:`\\rho_{eff} = 2422.74` kg/m³ (so :math:`\\alpha_{eqv} = 1.4907\\cdot10^{-6}` m²/s, eq. 13). The
water is fixed at :math:`\\rho_w = 1000` kg/m³ (the paper reports 1000.02–1014.28), :math:`\\lambda_w = 0.6`
W/(m K), :math:`c_{p,w} = 4180` J/(kg K); the solid then follows from the porosity :math:`\\phi`
(the FLUID volume fraction of the mesh) by inverting eq. 14,
:math:`x_s = (x_{eff} - \\phi x_w)/(1 - \\phi)`:

=====  ===============  ===============  ===============
 phi    lambda_s         c_p,s            rho_s
=====  ===============  ===============  ===============
0.05    3.502            758.4            2497.6
0.10    3.663            568.3            2580.8
0.15    3.844            355.9            2673.8
0.20    4.046            116.9            2778.4
=====  ===============  ===============  ===============

Porosity 0.3 (the jamming limit of our packings at overlap 0.4) is impossible: water alone carries
:math:`\\phi c_{p,w} = 1254 > 929.51` J/(kg K), so eq. 14 needs :math:`\\phi < 929.51/4180 = 0.222`,
and only :math:`\\phi \\lesssim 0.1` leaves a rock-like solid (:math:`c_{p,s}` of quartz ≈ 740,
granite ≈ 790 J/(kg K)). The paper's "very low porosity like concrete" fits: we recommend
:math:`\\phi \\approx 0.05` (quartz-like solid), at most 0.10. :func:`paper_solid` computes the solid
for the actual mesh and refuses an impossible porosity with that explanation.

Two modelling facts make the mesoscale bar deviate from the Fourier series even on a perfect mesh
(the paper reports 0.98 K): the arithmetic mean of eq. 14 is the upper (Wiener) bound of the
composite's conductivity, and :math:`\\rho_{eff} c_{p,eff}` of eq. 14 differs from the volume mean of
:math:`\\rho c_p` that the cells store, by :math:`\\phi(\\rho_{eff} - \\rho_w)(c_{p,w} - c_{p,eff})`
(2.8% at φ = 0.05). Both vanish as φ → 0. The report therefore also measures the mesh's own
effective conductivity (:func:`effective_conductivity`: a steady solve between the two held faces,
like the pore network's permeability) and compares the transient with the series of that
conductivity over the volume mean of :math:`\\rho c_p` (:func:`mesh_diffusivity`); on the scene's
packing it is 3.14–3.23 W/(m K) with the finite volumes and 3.31–3.26 with P1 elements at resolutions
12–48 (rising and falling with the resolution; 3.29–3.30 and 3.25–3.26 at 96), against eq. 14's 3.357
(:func:`conductivity_study`, ``docs/thermal.md``).

**Bar size.** The paper does not give it. The cooling front after 100 s is
:math:`\\sqrt{\\alpha t} = 12.2` mm. We recommend a 10 × 10 × 50 mm bar (z the long axis) of spheres
with radii 1.2–1.8 mm: the front spans ~4 grain diameters and ~20 cells of ~0.6 mm, the two fronts
meet at the centre (314.3 K there after 100 s, so the whole series is tested, not just its erfc
limit), and ~4 grains across the section give a mesoscale mix along the centre line.

:func:`run_heat_diffusion_bar` runs the scene file on a given mesh through its coupler, as ``cosim run``
does on the scene's own mesh; :func:`analyse` compares a run file with the series for both.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.materials import Material
from cosim.mesh import FLUID
from cosim.mesh.remap import locate_points
from solvers.thermal.fourier import bar_cooling_fourier_series
from solvers.thermal.properties import EffectiveProperties, solid_for_targets, volume_averages

log = logging.getLogger(__name__)

#: the paper's equivalent solid (§3, eq. 14)
PAPER_EFFECTIVE = EffectiveProperties(thermal_conductivity=3.357, heat_capacity=929.51, density=2422.74)
#: pore water [kg/m^3, W/(m K), J/(kg K)] (constant, single phase, at rest)
WATER = {"density": 1000.0, "thermal_conductivity": 0.6, "heat_capacity": 4180.0}
T_INITIAL, T_ENDS, DURATION = 323.16, 293.16, 100.0  # eq. 9-10 [K], [s]
#: recommended specimen (see the module docstring) [m]
BAR_SIZE = (0.010, 0.010, 0.050)
RADIUS_RANGE = (1.2e-3, 1.8e-3)
PAPER_MAX_DEVIATION = 0.98  # [K], §3


def mesh_porosity(mesh) -> float:
    """FLUID volume fraction of the mesh."""
    return float(mesh.volumes[mesh.cell_kind == FLUID].sum() / mesh.volumes.sum())


def paper_solid(porosity: float, water=WATER, target: EffectiveProperties = PAPER_EFFECTIVE) -> Material:
    """The solid whose eq.-14 averages with ``water`` at ``porosity`` are the paper's values."""
    lam, cp, rho = solid_for_targets(porosity, target, water["thermal_conductivity"], water["heat_capacity"],
                                     water["density"])
    return Material(thermal_conductivity=lam, heat_capacity=cp, density=rho)


@dataclass
class BarResult:
    """What :func:`run_heat_diffusion_bar` computed."""

    z: np.ndarray  #: positions along the vertical centre line [m], from zmin
    temperature: np.ndarray  #: computed temperature there [K]
    reference: np.ndarray  #: Fourier series (eq. 11-12) there [K]
    max_deviation: float  #: max |temperature - reference| [K]
    porosity: float
    solid: Material
    effective: EffectiveProperties  #: eq. 14 volume averages over the mesh cells
    component: object = field(default=None, repr=False)
    png: Path | None = None
    backend: str = "fvm"
    reference_consistent: np.ndarray | None = None  #: Fourier series with mean(lambda) / mean(rho c_p) [K]
    consistent_diffusivity: float = float("nan")  #: that diffusivity [m^2/s]
    max_deviation_consistent: float = float("nan")  #: max |temperature - reference_consistent| [K]
    own: "MeshDiffusivity | None" = None  #: the mesh's own effective conductivity and mean rho c_p
    reference_own: np.ndarray | None = None  #: Fourier series with the mesh's own diffusivity [K]
    max_deviation_own: float = float("nan")  #: max |temperature - reference_own| [K]
    time: float | None = None  #: the compared frame's time [s]
    n_cells: int = 0  #: cells of the mesh


def bar_scene(mesh, *, solid: Material | None = None, water=WATER, backend: str = "fvm", scheme: str | None = None,
              dt: float = 1.0, duration: float = DURATION, options: dict | None = None):
    """``scenarios/heat_diffusion_bar.toml`` for the bar ``mesh``: its box, ``solid`` (default
    :func:`paper_solid` at the mesh's porosity), ``water``, ``backend``, ``scheme`` (default: the
    scene file's), ``duration`` [s] in whole macro steps of at most ``dt`` [s], extra thermal ``options``."""
    from scenarios.runner import scenario_scene

    solid = paper_solid(mesh_porosity(mesh), water) if solid is None else solid
    n_steps = max(1, int(np.ceil(duration / dt - 1e-9)))
    lo, hi = np.asarray(mesh.box, dtype=np.float64)
    thermal = {"backend": backend, "fluid": dict(water), **(options or {})}
    if scheme is not None:
        thermal["scheme"] = scheme
    return scenario_scene("heat_diffusion_bar", {
        "specimen": {"size": (hi - lo).tolist()},
        "materials": {"solid": solid.model_dump()},
        "thermal": thermal,
        "coupling": {"dt": duration / n_steps},
        "time": {"end": duration},
        "output": {"every": n_steps},
    })


def run_heat_diffusion_bar(mesh, *, solid: Material | None = None, water=WATER, backend: str = "fvm",
                           scheme: str | None = None, dt: float = 1.0, duration: float = DURATION,
                           specimen=None, n_line: int = 201, png=None, options: dict | None = None,
                           out=None) -> BarResult:
    """Cool the bar ``mesh`` (z the long axis) from 323.16 K with both z faces at 293.16 K for
    ``duration`` [s] and compare the centre line with the Fourier series of eq. 11–12.

    The scene is ``scenarios/heat_diffusion_bar.toml`` on this mesh (:func:`bar_scene`; ``scheme``
    defaults to the scene file's), run by its coupler into the run file ``out`` (default: a
    temporary one) and compared by :func:`analyse`, as ``cosim run`` and :func:`report` do.
    ``solid`` defaults to :func:`paper_solid` at the mesh's porosity; every particle uses it.
    The reference diffusivity is eq. 13 with the eq.-14 volume averages over the mesh's cells
    (the paper's values when ``solid`` is the default). ``png``: where to write the plot.
    """
    from scenarios.runner import run_file, run_scene

    scene = bar_scene(mesh, solid=solid, water=water, backend=backend, scheme=scheme, dt=dt, duration=duration,
                      options=options)
    with run_file(out) as path:
        ran = run_scene(scene, path, mesh=mesh, specimen=specimen)
        result = analyse(path, scene, mesh, n_line)
    result.component = ran.component("thermal")
    if png is not None:
        result.png = plot_centre_line(result, png, result.time)
    return result


def analyse(path, scene, mesh=None, n_line: int = 201) -> BarResult:
    """The last frame of the run file ``path`` of ``scene`` against the Fourier series
    (:func:`centre_line_comparison`), on ``mesh`` (default: the run file's last mesh, in the scene's box)."""
    from cosim.io import read_run
    from cosim.mesh import SharedMesh

    data = read_run(path)
    if mesh is None:
        m = data["mesh"][int(data["frame_epoch"][-1])]
        box = [[0.0, 0.0, 0.0], list(scene.specimen.size)]
        mesh = SharedMesh(m["nodes"], m["cells"], m["cell_kind"], m["cell_particle"], box)
    cell_t = data["fields"]["cell.temperature"][-1, : mesh.n_cells]
    solid = next(iter(scene.materials.values()))
    fluid = scene.thermal.options().get("fluid", {})
    water = {k: fluid.get(k, WATER[k]) for k in WATER}
    time = float(data["time"][-1])
    result = centre_line_comparison(mesh, cell_t, solid, water, time, scene.thermal.backend, n_line)
    result.time, result.n_cells = time, mesh.n_cells
    return result


def centre_line_comparison(mesh, cell_temperature, solid, water, duration, backend="fvm", n_line=201) -> BarResult:
    """Temperature along the vertical centre line of ``mesh`` against the Fourier series (eq. 11-12)
    with the eq.-14 volume averages of the mesh's cells as the equivalent solid."""
    porosity = mesh_porosity(mesh)
    fluid = mesh.cell_kind == FLUID
    effective = volume_averages(
        mesh.volumes,
        np.where(fluid, water["thermal_conductivity"], solid.thermal_conductivity),
        np.where(fluid, water["heat_capacity"], solid.heat_capacity),
        np.where(fluid, water["density"], solid.density),
    )
    lo, hi = mesh.box
    length = hi[2] - lo[2]
    z = np.linspace(0.0, length, n_line)
    centre = 0.5 * (lo + hi)
    points = np.column_stack([np.full(n_line, centre[0]), np.full(n_line, centre[1]),
                              lo[2] + np.clip(z, 1e-9 * length, length * (1 - 1e-9))])
    cells = locate_points(mesh, points)
    temperature = np.asarray(cell_temperature)[cells]
    # a cell value is compared with the series at the cell's centroid (not at the sample point):
    # near the held ends a cell average a millimetre inside is not the face temperature
    z = mesh.centroids[cells, 2] - lo[2]
    reference = bar_cooling_fourier_series(z, duration, length, T_INITIAL, T_ENDS, effective.diffusivity)
    deviation = float(np.abs(temperature - reference).max())
    # the energy-consistent equivalent solid: mean conductivity over the mean of rho c_p that the
    # cells actually store (eq. 14's rho_eff c_p,eff differs from it by phi (1-phi) (rho_s-rho_w)(c_s-c_w))
    rho_c = np.where(fluid, water["density"] * water["heat_capacity"], solid.density * solid.heat_capacity)
    consistent = effective.thermal_conductivity / float(np.dot(mesh.volumes, rho_c) / mesh.volumes.sum())
    reference_consistent = bar_cooling_fourier_series(z, duration, length, T_INITIAL, T_ENDS, consistent)
    deviation_consistent = float(np.abs(temperature - reference_consistent).max())
    # the mesh's own effective diffusivity: steady-state conductivity of the discrete operator over mean rho c_p
    own = mesh_diffusivity(mesh, solid, water, backend)
    reference_own = bar_cooling_fourier_series(z, duration, length, T_INITIAL, T_ENDS, own.diffusivity)
    log.info("heat_diffusion_bar: porosity %.4f, max deviation %.3f K (paper: %.2f K)", porosity, deviation, PAPER_MAX_DEVIATION)
    return BarResult(z, temperature, reference, deviation, porosity, solid, effective, backend=backend,
                     reference_consistent=reference_consistent, consistent_diffusivity=consistent,
                     max_deviation_consistent=deviation_consistent, own=own, reference_own=reference_own,
                     max_deviation_own=float(np.abs(temperature - reference_own).max()))


def effective_conductivity(mesh, cell_conductivity, backend: str = "fvm") -> float:
    """The mesh's own effective conductivity [W/(m K)] along z: the steady heat flow Q [W] between the
    zmin face held 1 K above the zmax face (adiabatic sides) of the discrete operator,
    :math:`\\lambda_{mesh} = Q L / (A \\, \\Delta T)` (like the hydraulic permeability of the pore network).

    ``fvm``: the finite volumes with the (linear) non-orthogonal correction, Q through the zmin faces;
    ``fem``: P1 elements, Q the reaction at the zmin nodes. Between the harmonic and the arithmetic
    (eq. 14) mean of ``cell_conductivity`` (the Wiener bounds) for any arrangement of the phases.
    """
    import scipy.sparse.linalg as spla

    from solvers.thermal.finite_volume_operator import TEMPERATURE, boundary_face_conditions, conduction_parts
    from solvers.thermal.options import parse_options

    # 1 K across (any absolute level: the steady flow depends on the difference only)
    held = parse_options({"boundary": {"zmin": {"kind": "temperature", "value": 2.0},
                                       "zmax": {"kind": "temperature", "value": 1.0}}}).boundary
    kind, value = boundary_face_conditions(mesh, held)
    lam = np.asarray(cell_conductivity, dtype=np.float64)
    lo, hi = mesh.box
    length, area = hi[2] - lo[2], (hi[0] - lo[0]) * (hi[1] - lo[1])
    zmin = mesh.boundary_faces("zmin")
    if backend == "fvm":
        parts = conduction_parts(mesh, lam, kind, value, correction=True)
        k_mat, s = parts.linear_matrix()
        t = spla.splu(k_mat.tocsc()).solve(s)
        h_b, c_b = parts.correction_bnd
        into = parts.boundary_conductance * (parts.held - parts.select @ t) - (h_b @ t + c_b)
        flow = float(into[np.isin(parts.dirichlet, zmin)].sum())
    elif backend == "fem":
        from solvers.thermal.fem import p1_conduction_matrix

        k_full = p1_conduction_matrix(mesh.nodes, mesh.cells, lam)
        fixed = np.full(len(mesh.nodes), np.nan)
        fixed[mesh.boundary_nodes[kind == TEMPERATURE].ravel()] = np.repeat(value[kind == TEMPERATURE], 3)
        is_fixed = np.isfinite(fixed)
        free = np.flatnonzero(~is_fixed)
        t = np.where(is_fixed, fixed, 0.0)
        t[free] = spla.splu(k_full[free][:, free].tocsc()).solve(-(k_full[free][:, is_fixed] @ fixed[is_fixed]))
        hot = np.zeros(len(mesh.nodes), dtype=bool)
        hot[mesh.boundary_nodes[zmin].ravel()] = True
        flow = float((k_full @ t)[hot].sum())
    else:
        raise ValueError(f"backend must be 'fvm' or 'fem', got {backend!r}")
    return flow * length / area


@dataclass
class MeshDiffusivity:
    """What :func:`mesh_diffusivity` measured."""

    conductivity: float  #: the mesh's own lambda (steady solve) [W/(m K)]
    arithmetic: float  #: eq. 14 volume mean of lambda (upper Wiener bound) [W/(m K)]
    harmonic: float  #: volume harmonic mean (lower Wiener bound) [W/(m K)]
    heat_capacity: float  #: volume mean of rho c_p that the cells store [J/(m^3 K)]

    @property
    def diffusivity(self) -> float:
        """:math:`\\lambda_{mesh} / \\overline{\\rho c_p}` [m^2/s]."""
        return self.conductivity / self.heat_capacity


def mesh_diffusivity(mesh, solid: Material, water=WATER, backend: str = "fvm") -> MeshDiffusivity:
    """The mesh's own effective diffusivity: :func:`effective_conductivity` over the volume mean of rho c_p."""
    fluid = mesh.cell_kind == FLUID
    lam = np.where(fluid, water["thermal_conductivity"], solid.thermal_conductivity)
    rho_c = np.where(fluid, water["density"] * water["heat_capacity"], solid.density * solid.heat_capacity)
    v = mesh.volumes / mesh.volumes.sum()
    return MeshDiffusivity(effective_conductivity(mesh, lam, backend), float(v @ lam), float(1.0 / (v @ (1.0 / lam))),
                           float(v @ rho_c))


def plot_centre_line(result: BarResult, path, duration: float = DURATION) -> Path:
    """PNG of the centre-line temperature against the Fourier series (matplotlib, Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(result.z * 1e3, result.reference, "k-", label=f"Fourier series, eq. 11–12 (α = {result.effective.diffusivity:.4g} m²/s)")
    if result.reference_consistent is not None:
        ax.plot(result.z * 1e3, result.reference_consistent, "k--", lw=1,
                label=f"Fourier series, α = mean λ / mean ρc_p = {result.consistent_diffusivity:.4g} m²/s")
    if result.reference_own is not None:
        ax.plot(result.z * 1e3, result.reference_own, "C0:", lw=1.2,
                label=f"Fourier series, the mesh's own α = λ_mesh / mean ρc_p = {result.own.diffusivity:.4g} m²/s")
    ax.plot(result.z * 1e3, result.temperature, "C3.", ms=3, label=f"mesoscale model ({result.backend})")
    ax.set_xlabel("position along the vertical centre line z [mm]")
    ax.set_ylabel("temperature [K]")
    ax.set_title(f"Bar cooling, t = {duration:g} s: max deviation {result.max_deviation:.2f} K "
                 f"(paper {PAPER_MAX_DEVIATION} K)", fontsize=10)
    ax.legend(fontsize=8, loc="lower center")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    return path


def report(path, scene) -> BarResult:
    """After ``cosim run scenarios/heat_diffusion_bar.toml``: the centre-line temperature of the last
    frame against the Fourier series of eq. 11–12, its largest deviation, and a PNG beside the run file.

    The reference diffusivity (eq. 13) is that of the eq.-14 volume averages over the mesh's cells,
    i.e. the paper's values when the scene's solid matches the mesh's porosity.
    """
    result = analyse(path, scene)
    result.png = plot_centre_line(result, Path(path).with_suffix(".png"), result.time)
    print(f"porosity {result.porosity:.4f}, {result.n_cells} cells; largest deviation from the Fourier series "
          f"with eq. 13-14: {result.max_deviation:.3f} K (paper: {PAPER_MAX_DEVIATION} K); with the energy-consistent "
          f"diffusivity mean(lambda)/mean(rho c_p): {result.max_deviation_consistent:.3f} K; with the mesh's own "
          f"conductivity (steady solve) {result.own.conductivity:.4f} W/(m K) (eq. 14 mean {result.own.arithmetic:.4f}, "
          f"harmonic bound {result.own.harmonic:.4f}): {result.max_deviation_own:.3f} K; plot: {result.png}")
    print("why the eq. 13-14 series differs: eq. 14's arithmetic mean of lambda is the upper (Wiener) bound of the "
          "composite's conductivity (reached only by layers along the heat flow), and the cells store the volume mean "
          "of rho c_p, not rho_eff c_p,eff. The mesh's own conductivity is lower: P1 elements' falls with the "
          "resolution towards about 3.25 W/(m K) on this packing (eq. 14: 3.357), the finite volumes' rises "
          "(3.14-3.23 at resolutions 12-48, 3.29-3.30 at 96). Against the series of that diffusivity the centre line "
          "deviates by 0.2-0.8 K over packings and resolutions 12-96, the mesoscale mix of solid and water along "
          "it (docs/thermal.md).")
    return result


def conductivity_study(resolutions=(12, 24, 36, 48), seeds=(1, 2, 3), porosity=0.10, size=BAR_SIZE):
    """§3 explained: the mesh's own effective conductivity (fvm and fem steady solves) against the
    eq.-14 arithmetic mean and the harmonic bound, by mesh resolution (seed 1) and by packing (at the
    scene's resolution 24). Prints a table; ``python -m scenarios.heat_diffusion_bar --study``."""
    import time

    from cosim.mesh import build_mesh
    from cosim.specimen import random_packing

    print(f"{'seed':>4} {'res':>4} {'cells':>8} {'phi':>6} {'lam fvm':>8} {'lam fem':>8} {'eq.14':>7} {'harm.':>7} "
          f"{'TPFA':>7} {'s':>5}")
    runs = [(seeds[0], r) for r in resolutions] + [(s, 24) for s in seeds[1:]]
    for seed, resolution in runs:
        t0 = time.perf_counter()
        spec = random_packing(list(size), RADIUS_RANGE, porosity=porosity, overlap=0.6, cut=True, seed=seed)
        mesh = build_mesh(spec, resolution, seed=seed)
        phi = mesh_porosity(mesh)
        solid = paper_solid(phi)
        own = {b: mesh_diffusivity(mesh, solid, WATER, b) for b in ("fvm", "fem")}
        fluid = mesh.cell_kind == FLUID
        lam = np.where(fluid, WATER["thermal_conductivity"], solid.thermal_conductivity)
        tpfa = _two_point_conductivity(mesh, lam)
        print(f"{seed:>4} {resolution:>4} {mesh.n_cells:>8} {phi:>6.4f} {own['fvm'].conductivity:>8.4f} "
              f"{own['fem'].conductivity:>8.4f} {own['fvm'].arithmetic:>7.4f} {own['fvm'].harmonic:>7.4f} {tpfa:>7.4f} "
              f"{time.perf_counter() - t0:>5.0f}", flush=True)


def _two_point_conductivity(mesh, lam) -> float:
    """:func:`effective_conductivity` of the plain two-point flux (no correction), for comparison."""
    import scipy.sparse.linalg as spla

    from solvers.thermal.finite_volume_operator import boundary_face_conditions, conduction_parts
    from solvers.thermal.options import parse_options

    # 1 K across (any absolute level: the steady flow depends on the difference only)
    held = parse_options({"boundary": {"zmin": {"kind": "temperature", "value": 2.0},
                                       "zmax": {"kind": "temperature", "value": 1.0}}}).boundary
    kind, value = boundary_face_conditions(mesh, held)
    parts = conduction_parts(mesh, lam, kind, value, correction=False)
    k_mat, s = parts.linear_matrix()
    t = spla.splu(k_mat.tocsc()).solve(s)
    into = parts.boundary_conductance * (parts.held - parts.select @ t)
    lo, hi = mesh.box
    flow = float(into[np.isin(parts.dirichlet, mesh.boundary_faces("zmin"))].sum())
    return flow * (hi[2] - lo[2]) / ((hi[0] - lo[0]) * (hi[1] - lo[1]))


if __name__ == "__main__":
    import sys

    if "--study" in sys.argv:
        conductivity_study()
