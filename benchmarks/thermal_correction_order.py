"""Spatial order of thermal.fvm on the cooled bar of §3 (eq. 11–12) with and without the dissipative
cell weights of the non-orthogonal correction (solvers/thermal/dissipative_correction.py).

Two mesh families, nz = 10, 20, 40, 80 cells along the 0.1 m bar, 100 s:
- structured: the Kuhn-split bar of cubes (1 x 1 x nz), Crank–Nicolson, dt = 0.1 s (as
  tests/verification/test_thermal_convergence.py);
- skewed: 2 x 2 x nz cubes whose interior nodes are moved by up to ±0.2 h or ±0.4 h in each
  direction (uniform; seed 0 at ±0.2 h, seed 1 at ±0.4 h, where the smallest cell has 9% of the
  mean volume and some cells get a cell weight psi < 1; seed 0 at ±0.4 h has faces whose centroid
  normal distance is negative, a mesh no two-point flux can take), TR-BDF2, dt = 0.1 s.
Max-norm error against the Fourier series of the equivalent solid; order fitted by np.polyfit.

    python benchmarks/thermal_correction_order.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "verification"))

from thermal_helpers import COOLED_ENDS, DIFFUSIVITY, T_END, T_INITIAL, bar_mesh, run  # noqa: E402

import solvers.thermal.finite_volume_operator as fvo  # noqa: E402
from cosim.mesh import SharedMesh  # noqa: E402
from solvers.thermal import create_fvm  # noqa: E402
from solvers.thermal.fourier import bar_cooling_fourier_series  # noqa: E402

LENGTH, T_FINAL = 0.1, 100.0
NZ = (10, 20, 40, 80)


def skewed_bar(nz: int, amplitude: float = 0.2, seed: int = 0) -> SharedMesh:
    """2 x 2 x nz cubes of side h, interior nodes moved by up to ``amplitude`` h (uniform) per axis."""
    mesh = bar_mesh(nz, n_cross=2, length=LENGTH)
    h = LENGTH / nz
    lo, hi = np.asarray(mesh.box, dtype=np.float64)
    nodes = mesh.nodes.copy()
    inner = np.all((nodes > lo + 1e-12) & (nodes < hi - 1e-12), axis=1)
    nodes[inner] += np.random.default_rng(seed).uniform(-amplitude * h, amplitude * h, (int(inner.sum()), 3))
    return SharedMesh(nodes, mesh.cells, mesh.cell_kind, mesh.cell_particle, mesh.box)


def error(mesh, scheme, limiter, dt=0.1):
    comp = run(create_fvm, mesh, {"scheme": scheme, "initial_temperature": T_INITIAL, "boundary": COOLED_ENDS,
                                  "correction_limiter": limiter}, T_FINAL, dt)
    reference = bar_cooling_fourier_series(mesh.centroids[:, 2], T_FINAL, LENGTH, T_INITIAL, T_END, DIFFUSIVITY)
    return float(np.abs(comp.cell_temperature() - reference).max())


def limited_fraction(mesh):
    from solvers.thermal.options import parse_options

    kind, value = fvo.boundary_face_conditions(mesh, parse_options({"boundary": COOLED_ENDS}).boundary)
    return float(np.mean(fvo.conduction_parts(mesh, np.ones(mesh.n_cells), kind, value).cell_weight < 1.0))


def main():
    original = fvo.dissipative_cell_weights
    print("| mesh | limiter | cell weights | errors nz = 10, 20, 40, 80 [K] | fitted order | cells with psi < 1 |")
    print("|---|---|---|---|---|---|")
    for family, build, scheme in (("structured", lambda n: bar_mesh(n, n_cross=1, length=LENGTH), "crank_nicolson"),
                                  ("skewed ±0.2 h", skewed_bar, "tr_bdf2"),
                                  ("skewed ±0.4 h", lambda n: skewed_bar(n, 0.4, seed=1), "tr_bdf2")):
        meshes = [build(n) for n in NZ]
        fvo.dissipative_cell_weights = original
        fractions = ", ".join(f"{100 * limited_fraction(m):.1f}%" for m in meshes)
        for weights in ("dissipative", "none (former)"):
            fvo.dissipative_cell_weights = original if weights == "dissipative" else (lambda m, *a, **k: np.ones(m))
            for limiter in ("monotone", "none"):
                errs = [error(m, scheme, limiter) for m in meshes]
                order = np.polyfit(np.log(LENGTH / np.array(NZ)), np.log(errs), 1)[0]
                print(f"| {family} | {limiter} | {weights} | {', '.join(f'{e:.4g}' for e in errs)} | {order:.3f} | "
                      f"{fractions if weights == 'dissipative' else '-'} |", flush=True)
    fvo.dissipative_cell_weights = original


if __name__ == "__main__":
    main()
