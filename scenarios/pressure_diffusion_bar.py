r"""Transient pore-pressure diffusion in a bar of fluid (hydraulics only), against its Fourier series.

A bar of length L (all-fluid structured mesh of ``nx`` Kuhn-split cubes along x) holds a
compressible liquid at ``p_low``; at t = 0 the pressure on its xmin face steps to ``p_high``, all
other faces are impervious. Linearised, the VPN pressure obeys :math:`P_t = D P_{xx}` with

.. math:: D = \frac{\partial P}{\partial \rho}\, \rho\, \frac{k_{eff}}{\mu},\qquad
          P(x, t) = P_1 - (P_1 - P_0) \sum_{n \ge 0} \frac{4}{(2n+1)\pi}
          \sin\frac{(2n+1)\pi x}{2L}\, e^{-((2n+1)\pi/2L)^2 D t}

(Carslaw & Jaeger §3.3), where the effective permeability :math:`k_{eff} = Q \mu L / (A \Delta P)`
of the same mesh is measured from its steady state with both end faces held (one large
backward-Euler step of ``vpn_implicit`` reaches it). :func:`run` runs the scene file for the
chosen backend through its coupler and samples the profile at the dimensionless times
:math:`\tau = D t / L^2` (:func:`analyse`, also the report of ``cosim run``); :func:`plot` writes the
profiles against the series as a PNG.

    python -m scenarios.pressure_diffusion_bar [--backend vpn] [--nx 20] [--out pressure_diffusion_bar.png]
"""

from __future__ import annotations

import argparse
import logging

import numpy as np

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn

log = logging.getLogger(__name__)

LINEAR_WATER = {"backend": "linear", "fluid": "water"}


def series_solution(x, t, diffusivity, length, p_low, p_high, terms=400):
    """P(x, t) [Pa] for P(x, 0) = p_low, P(0, t) = p_high, P_x(length, t) = 0 (module docstring)."""
    x = np.asarray(x, dtype=np.float64)
    total = np.zeros_like(x)
    for n in range(terms):
        lam = (2 * n + 1) * np.pi / (2 * length)
        total += 4 / ((2 * n + 1) * np.pi) * np.sin(lam * x) * np.exp(-lam * lam * diffusivity * t)
    return p_high - (p_high - p_low) * total


def bar_mesh(length, nx):
    dx = length / nx
    return SharedMesh.structured_box([[0, 0, 0], [length, dx, dx]], (nx, 1, 1), solid=False)


def effective_permeability(mesh, p_low, p_high, gamma=1.0):
    """k_eff [m^2] of the bar from its steady state with xmin at p_high and xmax at p_low
    (:func:`solvers.hydraulics.vpn.permeability.effective_permeability`)."""
    from solvers.hydraulics.vpn.permeability import effective_permeability as steady_permeability

    return steady_permeability(mesh, "x", gamma=gamma, p_high=p_high, p_low=p_low).permeability


def pressure_diffusivity(comp, permeability, p_low):
    """D = (dP/drho) rho k / mu [m^2/s] of the component's liquid at its initial state (module docstring)."""
    T = comp.options.initial_temperature
    rho = float(comp.liquid_density.mean())
    return float(comp.liquid.dpressure_ddensity(rho, T)) * rho * permeability / float(comp.liquid.dynamic_viscosity(p_low, T))


def bar_scene(nx=20, backend="vpn", *, length=1e-2, p_low=1e5, p_high=2e5, gamma=1.0, changes=None):
    """``scenarios/pressure_diffusion_bar.toml`` for a bar of ``nx`` cells along ``length`` [m], the
    ``backend``, the pressures [Pa] and ``gamma``; ``changes`` merged last (a dict shaped like the TOML)."""
    from scenarios.runner import merge, scenario_scene

    dx = length / nx
    return scenario_scene("pressure_diffusion_bar", merge({
        "specimen": {"size": [length, dx, dx]},
        "mesh": {"structured": [nx, 1, 1]},
        "hydraulics": {"backend": backend, "gamma": gamma, "initial_pressure": p_low,
                       "boundary": {"xmin": {"kind": "pressure", "value": p_high}}},
    }, changes or {}))


def scene_diffusivity(scene):
    """``(D [m^2/s], k_eff [m^2], mesh)`` of the pressure bar ``scene`` (module docstring)."""
    options = scene.hydraulics.options()
    p_low = float(options["initial_pressure"])
    p_high = float(options["boundary"]["xmin"]["value"])
    mesh = bar_mesh(float(scene.specimen.size[0]), scene.mesh.structured[0])
    k = effective_permeability(mesh, p_low, p_high, gamma=float(options.get("gamma", 1.0)))
    comp = create_vpn({"liquid": options.get("liquid", LINEAR_WATER), "initial_pressure": p_low})
    comp.initialize(mesh, FieldStore())
    return pressure_diffusivity(comp, k, p_low), k, mesh


def run(nx=20, backend="vpn", *, length=1e-2, p_low=1e5, p_high=2e5, taus=(0.05, 0.1, 0.2, 0.5), gamma=1.0,
        implicit_steps_per_tau=1000, out=None):
    """Run the diffusion case: the scene file for this bar (:func:`bar_scene`) with macro steps of
    ``L^2 / (D implicit_steps_per_tau)`` (the explicit VPN sub-cycles inside them) to the last of
    ``taus``, through its coupler into the run file ``out`` (default: a temporary one), analysed by
    :func:`analyse`. Returns its dict plus ``steps`` (the backend's sub-steps) and ``wall`` [s]."""
    from scenarios.runner import run_file, run_scene

    base = bar_scene(nx, backend, length=length, p_low=p_low, p_high=p_high, gamma=gamma)
    diffusivity, _, _ = scene_diffusivity(base)
    steps = np.asarray(taus, dtype=np.float64) * implicit_steps_per_tau
    if not np.allclose(steps, np.round(steps), rtol=0, atol=1e-9):
        raise ValueError(f"taus = {tuple(taus)}: each tau times implicit_steps_per_tau = {implicit_steps_per_tau} "
                         "must be a whole number of macro steps")
    dt = length**2 / diffusivity / implicit_steps_per_tau
    steps = np.round(steps).astype(np.int64)
    every = int(np.gcd.reduce(steps))  # a frame at each of the taus (and at the steps between them)
    scene = bar_scene(nx, backend, length=length, p_low=p_low, p_high=p_high, gamma=gamma, changes={
        "coupling": {"dt": dt}, "time": {"end": float(steps.max()) * dt},
        "output": {"every": every, "fields": ["vp.pressure"]}})
    with run_file(out) as path:
        ran = run_scene(scene, path)
        result = analyse(path, scene, taus)
    result.update(steps=ran.substeps("hydraulics"), wall=float(sum(ran.summary.wall.values())))
    log.info("pressure diffusion bar (%s, nx=%d): %d steps, %.3g s, max error %s", backend, nx, result["steps"],
             result["wall"], result["max_error"])
    return result


def plot(result, path) -> None:
    """Pore pressures (dots) against the series (lines) at each sampled time, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    L = result["length"]
    xs = np.linspace(0, L, 400)
    order = np.argsort(result["x"])
    for k, (tau, t) in enumerate(zip(result["taus"], result["times"])):
        ax.plot(xs / L, series_solution(xs, t, result["diffusivity"], L, result["p_low"], result["p_high"]) / 1e6,
                color=f"C{k}", lw=1, label=f"series, Dt/L² = {tau:g}")
        ax.plot(result["x"][order] / L, result["pressure"][k][order] / 1e6, ".", color=f"C{k}", ms=3,
                label=f"VPN, max err {100 * result['max_error'][k]:.2f} %")
    ax.set_xlabel("x / L")
    ax.set_ylabel("pressure [MPa]")
    ax.set_title(f"pressure diffusion, {result['backend']}, {result['nx']} cells")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="transient pressure diffusion in a fluid bar vs the Fourier series")
    parser.add_argument("--backend", default="vpn", choices=["vpn", "vpn_implicit"])
    parser.add_argument("--nx", type=int, default=20)
    parser.add_argument("--out", default="pressure_diffusion_bar.png")
    args = parser.parse_args(argv)
    result = run(args.nx, args.backend)
    plot(result, args.out)
    print(f"{args.backend}, nx={args.nx}: {result['steps']} steps in {result['wall']:.3g} s; max error "
          + ", ".join(f"{100 * e:.2f} % at tau {t:g}" for e, t in zip(result["max_error"], result["taus"])) + f"; wrote {args.out}")


if __name__ == "__main__":
    main()


def analyse(path, scene, taus=(0.05, 0.1, 0.2, 0.5)) -> dict:
    """The run file ``path`` of ``scene`` against the series: the frames at (or first after) the
    dimensionless times ``taus``, as a dict with ``x`` [m], ``times`` [s], ``taus``, ``pressure``
    (len, V) [Pa], ``series`` (same shape), ``max_error`` per time (fraction of the pressure step),
    ``diffusivity`` [m^2/s], ``permeability`` [m^2] and the bar's parameters."""
    from cosim.io import read_run

    data = read_run(path)
    options = scene.hydraulics.options()
    p_low = float(options["initial_pressure"])
    p_high = float(options["boundary"]["xmin"]["value"])
    length = float(scene.specimen.size[0])
    diffusivity, k, mesh = scene_diffusivity(scene)
    x = mesh.centroids[mesh.fluid_cells, 0]
    frames = np.flatnonzero(data["time"] > 0)
    times = data["time"][frames]
    pressure = data["fields"]["vp.pressure"][frames]
    series = np.array([series_solution(x, t, diffusivity, length, p_low, p_high) for t in times])
    max_error = np.max(np.abs(pressure - series), axis=1) / (p_high - p_low)
    targets = np.asarray(taus, dtype=np.float64) * length**2 / diffusivity
    pick = np.unique(np.searchsorted(times, targets * (1 - 1e-9)))
    pick = pick[pick < len(times)]
    return dict(x=x, times=times[pick], taus=times[pick] * diffusivity / length**2, pressure=pressure[pick],
                series=series[pick], max_error=max_error[pick], diffusivity=diffusivity, permeability=k,
                length=length, backend=scene.hydraulics.backend, nx=scene.mesh.structured[0], p_low=p_low, p_high=p_high)


def report(path, scene) -> dict:
    """After ``cosim run scenarios/pressure_diffusion_bar.toml``: every written frame against the
    series, the largest error at Dt/L^2 = 0.05, 0.1, 0.2, 0.5 (fraction of the pressure step) and a
    PNG of the profiles."""
    from pathlib import Path

    result = analyse(path, scene)
    png = Path(path).with_suffix(".png")
    plot(result, png)
    print(f"{result['backend']}: max error vs the series " + ", ".join(
        f"{100 * e:.2f} % at Dt/L^2 = {t:.3g}" for e, t in zip(result["max_error"], result["taus"])) + f"; wrote {png}")
    return result
