"""Error metrics of the shipped scenes, read from their HDF5 run files, for ``cosim study``.

Each scene's :class:`cosim.study.SceneMetrics` is registered by scene name in the entry-point group
``cosim.metrics`` (pyproject.toml). ``summarise`` returns named values and a small profile;
``compare`` measures a run's profile against a reference run's.

- ``heat_diffusion_bar``: the largest deviation of the centre-line temperature at the last frame
  from the Fourier series of eq. 11-12 (:func:`scenarios.heat_diffusion_bar.centre_line_comparison`)
  [K]; against a reference run, the largest difference of the two centre lines sampled at the same
  201 points [K].
- ``pressure_diffusion_bar``: the largest deviation of the pore pressures from the series of
  Carslaw & Jaeger §3.3 over the written frames, and at the last frame, as a fraction of the
  pressure step [-]; against a reference run, the largest difference at the last frame, the
  reference profile interpolated linearly along x [-].
- ``advection_cooling_bar`` (no analytic solution with the flow): the heat bar's centre line at the
  last frame; its ``max_deviation_K`` is then the distance from the *diffusion-only* series (how
  much the flow changes the bar); against a reference run, the largest difference of the two
  centre lines [K].
- ``uniaxial_tension_bar`` (no analytic solution): the peak of the zz Love-Weber stress [Pa], the
  nominal strain there, the modulus (least-squares slope of stress over nominal strain through
  the origin, over the frames before the peak below 40% of it) [Pa] and the broken bonds; against
  a reference run, the relative differences of peak stress and modulus [-].
"""

from __future__ import annotations

import numpy as np

from cosim.study import SceneMetrics

#: centre-line samples of the heat bar (the same points in every run, so two meshes compare)
HEAT_LINE_POINTS = 201
#: the modulus is fitted below this fraction of the peak stress (the pre-peak, nearly linear part)
MODULUS_STRESS_FRACTION = 0.4


def _check_same_time(profile, reference) -> None:
    t, t_ref = float(profile["time"]), float(reference["time"])
    if abs(t - t_ref) > 1e-9 * max(abs(t_ref), 1e-300):
        raise ValueError(f"the run ends at t = {t:.6g} s but the reference at {t_ref:.6g} s")


# --- heat_diffusion_bar ---------------------------------------------------------------------------

def heat_summarise(path, scene):
    """Centre line at the last frame against the Fourier series (eq. 11-12) [K]."""
    from scenarios.heat_diffusion_bar import analyse

    res = analyse(path, scene, n_line=HEAT_LINE_POINTS)
    values = {"max_deviation_K": res.max_deviation, "max_deviation_consistent_K": res.max_deviation_consistent,
              "porosity": res.porosity, "cells": res.n_cells}
    return values, {"time": res.time, "temperature": np.asarray(res.temperature, dtype=float)}


def heat_compare(profile, reference):
    """Largest difference of two centre lines sampled at the same points [K]."""
    _check_same_time(profile, reference)
    return {"max_difference_K": float(np.max(np.abs(profile["temperature"] - reference["temperature"])))}


# --- pressure_diffusion_bar ---------------------------------------------------------------------

def pressure_summarise(path, scene):
    """Pore pressures of every written frame (t > 0) against the series, fraction of the step [-]."""
    from cosim.fields import FieldStore
    from cosim.io import read_run
    from cosim.mesh import SharedMesh
    from scenarios.pressure_diffusion_bar import LINEAR_WATER, effective_permeability, pressure_diffusivity, series_solution
    from solvers.hydraulics import create_vpn

    data = read_run(path)
    options = scene.hydraulics.options()
    p_low = float(options["initial_pressure"])
    p_high = float(options["boundary"]["xmin"]["value"])
    length = float(scene.specimen.size[0])
    # the scene's own mesh (its cross-section is the specimen's, whatever the cell count along x)
    mesh = SharedMesh.structured_box([[0.0, 0.0, 0.0], list(scene.specimen.size)], scene.mesh.structured, solid=False)
    k = effective_permeability(mesh, p_low, p_high, gamma=float(options.get("gamma", 1.0)))
    comp = create_vpn({"liquid": options.get("liquid", LINEAR_WATER), "initial_pressure": p_low})
    comp.initialize(mesh, FieldStore())
    diffusivity = pressure_diffusivity(comp, k, p_low)
    x = mesh.centroids[mesh.fluid_cells, 0]
    frames = np.flatnonzero(data["time"] > 0)
    if frames.size == 0:
        raise ValueError("the run file has no frame after t = 0")
    times = data["time"][frames]
    pressure = data["fields"]["vp.pressure"][frames][:, : x.size]
    series = np.array([series_solution(x, t, diffusivity, length, p_low, p_high) for t in times])
    error = np.max(np.abs(pressure - series), axis=1) / (p_high - p_low)
    values = {"max_error": float(error.max()), "final_error": float(error[-1]), "diffusivity_m2_s": diffusivity}
    order = np.argsort(x)
    return values, {"time": float(times[-1]), "x": x[order] / length, "pressure": pressure[-1][order],
                    "step": p_high - p_low}


def pressure_compare(profile, reference):
    """Largest difference at the last frame, the reference interpolated along x, fraction of the step [-]."""
    _check_same_time(profile, reference)
    ref = np.interp(profile["x"], reference["x"], reference["pressure"])
    return {"max_difference": float(np.max(np.abs(profile["pressure"] - ref)) / reference["step"])}


# --- uniaxial_tension_bar -----------------------------------------------------------------------

def tension_curve(path, scene):
    """Nominal strain [-] and zz stress [Pa] per frame, and the broken-bond count at the end."""
    from cosim.io import read_run

    data = read_run(path)
    t = data["time"]
    stress = data["fields"]["assembly.stress"][:, 2, 2]
    vz = [b["velocity"][2] for b in scene.mechanics.options()["boundaries"]]
    strain = (max(vz) - min(vz)) * t / scene.specimen.size[2]
    broken = data["fields"]["assembly.broken_bonds_tension"] + data["fields"]["assembly.broken_bonds_shear"]
    return strain, stress, int(np.ravel(broken[-1])[0])  # (frames, 1): one assembly


def secant_modulus(strain, stress, fraction=MODULUS_STRESS_FRACTION) -> float:
    """Least-squares slope through the origin, sum(e s) / sum(e^2), over the frames before the
    peak with 0 < stress <= fraction * peak [Pa]; NaN if there is no such frame."""
    k = int(np.argmax(stress))
    e, s = strain[: k + 1], stress[: k + 1]
    use = (e > 0) & (s > 0) & (s <= fraction * stress[k])
    if not use.any():
        return float("nan")
    return float(np.dot(e[use], s[use]) / np.dot(e[use], e[use]))


def tension_summarise(path, scene):
    strain, stress, broken = tension_curve(path, scene)
    k = int(np.argmax(stress))
    values = {"peak_stress_Pa": float(stress[k]), "peak_strain": float(strain[k]),
              "modulus_Pa": secant_modulus(strain, stress), "broken_bonds": broken}
    return values, {"peak_stress": values["peak_stress_Pa"], "modulus": values["modulus_Pa"]}


def tension_compare(profile, reference):
    """Relative differences of peak stress and modulus against the reference run [-]."""
    return {"peak_stress_rel_error": abs(profile["peak_stress"] / reference["peak_stress"] - 1.0),
            "modulus_rel_error": abs(profile["modulus"] / reference["modulus"] - 1.0)}


heat_diffusion_bar = SceneMetrics(heat_summarise, heat_compare, "max_deviation_K", "max_difference_K")
pressure_diffusion_bar = SceneMetrics(pressure_summarise, pressure_compare, "max_error", "max_difference")
uniaxial_tension_bar = SceneMetrics(tension_summarise, tension_compare, None, "peak_stress_rel_error")
advection_cooling_bar = SceneMetrics(heat_summarise, heat_compare, None, "max_difference_K")
