"""Mutation testing of the physics: does the test suite notice a plausible bug?

Each mutant is one exact text replacement in one source file (a flipped sign, a wrong factor, the
wrong mean, a dropped term) and the tests that should catch it. For every mutant the repository is
copied to a temporary folder, the replacement applied there (the working tree is never touched),
and the tests run in the copy, with the copy's code first on the path and a fresh numba cache (so
no machine code compiled from the original can hide the mutant). Outcomes:

* ``caught``: the tests failed (what we want);
* ``survived``: they passed: no test pins that term;
* ``snippet not found`` / ``snippet ambiguous``: the original text is not in the file exactly once
  (the code has moved on: update the mutant);
* ``timeout``: the tests ran past ``--timeout`` (counted apart; a mutant that makes a loop diverge).

Usage (from the repository root)::

    python tools/mutate.py                 # every mutant, one at a time
    python tools/mutate.py --list          # the mutants and their tests
    python tools/mutate.py -k thermal      # mutants whose id contains "thermal" (-k repeatable)
    python tools/mutate.py --baseline      # also run each mutant's tests unmutated first
    python tools/mutate.py --markdown docs/mutation_table.md   # write the results table

Exit status 0 when every mutant run was caught, 1 otherwise. See docs/mutation.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
IGNORE = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", "*.h5", "*.xdmf", "*.png",
                                ".pytest_cache", "build", "dist")


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str  #: path relative to the repository root
    original: str  #: exact text, present once in the file
    replacement: str
    tests: tuple[str, ...]  #: pytest node ids / paths run against the mutant
    note: str = ""


T = "tests/verification/"
THERMAL = (T + "test_coupling_terms_thermal.py", T + "test_thermal_bar.py", T + "test_thermal_conservation.py",
           "tests/solvers/thermal/test_thermal_properties.py")
HYDRAULICS = (T + "test_coupling_terms_hydraulics.py", T + "test_coupling_terms_permeability.py",
              "tests/solvers/hydraulics/test_vpn_component.py", "tests/solvers/hydraulics/test_channel_flow.py",
              "tests/solvers/hydraulics/test_vpn_implicit.py")
FLUIDS = ("tests/solvers/fluids/",)
DEM = (T + "test_coupling_terms_dem.py", "tests/solvers/mechanics/test_dem_verification.py",
       "tests/solvers/mechanics/test_dem_component.py")
COUPLER = ("tests/couplers/test_sequential.py", T + "test_coupling_terms_coupler.py",
           "tests/solvers/hydraulics/test_vpn_coupling.py")
FVM, FEM, PROPS = "solvers/thermal/finite_volume_operator.py", "solvers/thermal/fem.py", "solvers/thermal/properties.py"
ADVECTION_KERNELS = "solvers/thermal/advection_kernels.py"
VPN, IMPLICIT, NETWORK = ("solvers/hydraulics/vpn/component.py", "solvers/hydraulics/vpn/implicit.py",
                          "solvers/hydraulics/vpn/network.py")
VPN_RATES, VPN_EXCHANGE = "solvers/hydraulics/vpn/rates.py", "solvers/hydraulics/vpn/exchange.py"
LAW, KERNELS = "solvers/mechanics/dem/contact_law.py", "solvers/mechanics/dem/kernels.py"
SCHEME, FCT, TVD = ("solvers/thermal/time_scheme.py", "solvers/thermal/limited_correction.py",
                    "solvers/thermal/tvd_advection.py")
APERTURES, TWO_PHASE = "solvers/hydraulics/apertures.py", "solvers/hydraulics/vpn/implicit_two_phase.py"
TWO_PHASE_KERNELS = "solvers/hydraulics/vpn/implicit_two_phase_kernels.py"
TWO_PHASE_NEWTON = "solvers/hydraulics/vpn/implicit_two_phase_newton.py"
BASE, ACCELERATION = "couplers/base.py", "couplers/acceleration.py"
MESH_FOLLOWING = "couplers/mesh_following.py"
TR_BDF2 = (T + "test_thermal_tr_bdf2.py",)
MONOTONE = (T + "test_thermal_monotone.py", T + "test_thermal_tr_bdf2.py::test_order_two_with_the_monotone_correction")
ADVECTION = (T + "test_thermal_advection_tvd.py", T + "test_thermal_open_bar.py")
CONTACTS = ("tests/solvers/hydraulics/test_contact_channels.py",)
TWO_PHASE_TESTS = ("tests/solvers/hydraulics/test_implicit_two_phase.py",)
BOUNDARY_FLUX = ("tests/solvers/hydraulics/test_boundary_flux.py", "tests/solvers/hydraulics/test_implicit_two_phase.py")
SCHEMES = ("tests/couplers/test_schemes.py", T + "test_coupler_relaxation_and_step_size.py")
ADAPTIVE = ("tests/couplers/test_adaptive.py", T + "test_coupler_relaxation_and_step_size.py")

M = Mutant
MUTANTS = [
    # --- thermal --------------------------------------------------------------------------------
    M("thermal.fvm.face_conductance_arithmetic", FVM, "return area / (d_a / lam_a + d_b / lam_b)",
      "return area * 0.5 * (lam_a + lam_b) / (d_a + d_b)", THERMAL, "the wrong mean at an interface"),
    M("thermal.fvm.flux_boundary_sign", FVM, "np.add.at(s, bc[flux], value[flux] * mesh.boundary_area[flux])",
      "np.add.at(s, bc[flux], -value[flux] * mesh.boundary_area[flux])", THERMAL),
    M("thermal.fvm.dirichlet_half_distance", FVM, "g_bnd = lam[cd] * mesh.boundary_area[dirichlet] / d_bnd[dirichlet]",
      "g_bnd = lam[cd] * mesh.boundary_area[dirichlet] / (2.0 * d_bnd[dirichlet])", THERMAL),
    M("thermal.fvm.correction_sign", FVM, "coef = -(g_face * dn)[:, None] * kvec",
      "coef = (g_face * dn)[:, None] * kvec", THERMAL, "non-orthogonal correction added the wrong way"),
    M("thermal.fvm.advection_downwind", ADVECTION_KERNELS, "if mdot >= 0:  # from a to b: b is downwind",
      "if mdot < 0:  # from a to b: b is downwind", THERMAL + ADVECTION + ("tests/solvers/thermal/test_advection_kernels.py",),
      "the upwind matrix takes the downwind cell (the upwind values' kernel, the phases' sum's)"),
    M("thermal.fvm.advection_downwind_one_phase", ADVECTION_KERNELS,
      "        if mdot >= 0:\n            gk = np.abs(mdot) * cp[cell_a[k]]",
      "        if mdot < 0:\n            gk = np.abs(mdot) * cp[cell_a[k]]", THERMAL + ADVECTION,
      "the upwind matrix takes the downwind cell (the one-phase operator's kernel)"),
    M("thermal.fem.flux_load_factor_3", FEM, "value[flux] * mesh.boundary_area[flux] / 3.0, 3)",
      "value[flux] * mesh.boundary_area[flux], 3)", THERMAL),
    M("thermal.fem.lumped_capacity_thirds", FEM, "np.asarray(cell_capacity) / 4.0, 4)",
      "np.asarray(cell_capacity) / 3.0, 4)", THERMAL),
    M("thermal.theta.explicit_part_dropped", SCHEME,
      "rhs = rhs - (1.0 - theta) * (self._product(\"high\") @ u)", "rhs = rhs - 0.0 * (self._product(\"high\") @ u)", THERMAL,
      "Crank-Nicolson loses its explicit half"),
    M("thermal.fluid_conductivity_fraction", PROPS, "lam = al * liquid_conductivity + ag * gas_conductivity",
      "lam = al * liquid_conductivity + al * gas_conductivity", THERMAL),
    M("thermal.solid_heat_capacity_no_density", PROPS, "[mat.density * mat.heat_capacity for mat in materials]",
      "[mat.heat_capacity for mat in materials]", THERMAL),
    # --- mesh -----------------------------------------------------------------------------------
    M("mesh.volume_rate_sign", "cosim/mesh/geometry.py", "rate[m] = (out[m] - old[m]) / dt",
      "rate[m] = (old[m] - out[m]) / dt", HYDRAULICS + COUPLER),
    M("mesh.channel_gap_factor", "cosim/mesh/geometry.py", "gap = np.where(longest > 0, 2.0 * area_perp",
      "gap = np.where(longest > 0, 1.0 * area_perp", HYDRAULICS),
    # --- hydraulics -----------------------------------------------------------------------------
    M("hydraulics.vpn.volume_rate_sign", VPN, "self.volume = self.volume + h * self.volume_rate",
      "self.volume = self.volume - h * self.volume_rate", HYDRAULICS),
    M("hydraulics.vpn_implicit.volume_rate_sign", IMPLICIT, "V_new = self.volume + dt * self.volume_rate",
      "V_new = self.volume - dt * self.volume_rate", HYDRAULICS),
    M("hydraulics.vpn.wall_shear_sign", NETWORK, "            c = n_face + k\n            s = (P[i[c]] - P[j[c]]) * h[c] * b[c]",
      "            c = n_face + k\n            s = (P[j[c]] - P[i[c]]) * h[c] * b[c]", HYDRAULICS,
      "a contact channel's wall shear pushes against its flow"),
    M("hydraulics.vpn.wall_shear_half", NETWORK, "                c = sel[e]\n                s = (P[i[c]] - P[j[c]]) * h[c] * b[c]",
      "                c = sel[e]\n                s = 0.5 * (P[i[c]] - P[j[c]]) * h[c] * b[c]", HYDRAULICS,
      "a face channel's shear on one wall only"),
    M("hydraulics.pressure_force_sign", NETWORK, "p = excess_pressure[vp[e]] * sign[e]",
      "p = -excess_pressure[vp[e]] * sign[e]", HYDRAULICS, "the face law's pore pressure pulls the spheres in"),
    M("hydraulics.volume_work_force_sign", NETWORK, "tmp[o, 0] += excess[c] * g0", "tmp[o, 0] -= excess[c] * g0",
      HYDRAULICS, "the volume-work force's x component the wrong way"),
    M("hydraulics.cubic_law_12_to_6", "solvers/hydraulics/vpn/channel_flow.py", "(12.0 * np.asarray(viscosity)",
      "(6.0 * np.asarray(viscosity)", HYDRAULICS),
    M("hydraulics.boundary_half_length", NETWORK, "return mesh.cell_vp[cells], 0.5 * length, h, b",
      "return mesh.cell_vp[cells], length, h, b", HYDRAULICS, "held face at the ghost pore, not the face"),
    M("hydraulics.gap_width_doubled", APERTURES, "return gamma * gap, width", "return gamma * gap, 2.0 * width",
      HYDRAULICS + ("tests/solvers/hydraulics/test_vpn_permeability.py",)),
    M("hydraulics.vpn.drain_limit_dropped", VPN_RATES, "limit = min(limit, 0.5 * float(np.min(V[shrinking]",
      "limit = min(limit, 1e300 * float(np.min(V[shrinking]", HYDRAULICS, "no step limit from shrinking pores"),
    # --- fluids ---------------------------------------------------------------------------------
    M("fluids.peneloux_srk_sign", "solvers/fluids/peng_robinson.py", "0.40768 * (0.29441 - z_ra)",
      "0.40768 * (0.29441 + z_ra)", FLUIDS),
    M("fluids.pr_repulsion_factor", "solvers/fluids/peng_robinson.py", "P = GAS_CONSTANT * T / (v - b) - a_alpha",
      "P = GAS_CONSTANT * T / (v - 0.5 * b) - a_alpha", FLUIDS),
    M("fluids.linear_expansion_sign", "solvers/fluids/linear.py", "                                  - c.thermal_expansion",
      "                                  + c.thermal_expansion", FLUIDS),
    # --- mechanics (bonded DEM) -----------------------------------------------------------------
    M("dem.normal_stiffness_half", LAW, "return 2.0 * young_a * radius_a * young_b * radius_b",
      "return 1.0 * young_a * radius_a * young_b * radius_b", DEM),
    M("dem.tensile_strength_radius", LAW, "return tensile_stress * radius_min * radius_min",
      "return tensile_stress * radius_min * radius_min * 0.5", DEM),
    M("dem.friction_sign", LAW, "return cohesion * radius_min * radius_min + friction_coefficient * normal_force",
      "return cohesion * radius_min * radius_min - friction_coefficient * normal_force", DEM),
    M("dem.thermal_radius_sign", LAW, "(1.0 + np.asarray(expansion) * (np.asarray(temperature)",
      "(1.0 - np.asarray(expansion) * (np.asarray(temperature)", DEM),
    M("dem.inertia_factor", LAW, "return 0.4 * np.asarray(mass) * np.asarray(radius) ** 2",
      "return 0.5 * np.asarray(mass) * np.asarray(radius) ** 2", DEM, "hollow-ish sphere"),
    M("dem.damping_sign", KERNELS, "        return acc * (1.0 - alpha)\n", "        return acc * (1.0 + alpha)\n", DEM),
    M("dem.shear_stiffness_dropped", KERNELS, "        ks = props[k, STIFFNESS_RATIO] * kn\n        # carry",
      "        ks = 0.0 * kn\n        # carry", DEM),
    # --- coupler --------------------------------------------------------------------------------
    M("coupler.volume_rate_sign", MESH_FOLLOWING, 'self.fields["cell.volume_rate"] = self.mesh.move_nodes(',
      'self.fields["cell.volume_rate"] = -self.mesh.move_nodes(', COUPLER),
    M("coupler.substep_size", BASE, "        h = dt / n\n", "        h = dt / (n + 1)\n", COUPLER),
    M("coupler.substep_count_floor", BASE, "return max(1, math.ceil(need - 1e-12))",
      "return max(1, math.floor(need - 1e-12))", COUPLER, "a sub-step beyond max_dt"),
    # --- added with the code since the first list (TR-BDF2, FCT, TVD, inflow, contacts, two-phase
    # implicit, boundary fluxes, acceleration, adaptive steps) -------------------------------------
    M("thermal.tr_bdf2.weight_b_not_squared", SCHEME, "TR_BDF2_B = (1.0 - GAMMA) ** 2 / (GAMMA * (2.0 - GAMMA))",
      "TR_BDF2_B = (1.0 - GAMMA) / (GAMMA * (2.0 - GAMMA))", TR_BDF2, "the BDF2 stage's weight of u^n"),
    M("thermal.tr_bdf2.trapezoid_source_once", SCHEME, "- self._product(\"high\") @ u + 2.0 * self.source",
      "- self._product(\"high\") @ u + self.source", TR_BDF2, "the trapezoidal stage takes the source once, not twice"),
    M("thermal.fct.bounds_of_high_order", FCT, "lower, upper = self.local_bounds(x_low)",
      "lower, upper = self.local_bounds(x_high)", MONOTONE, "bounds from the corrected (overshooting) step"),
    M("thermal.fct.gain_loss_factor_swapped", FCT, "side_a = np.where(-d_a > 0, r_plus[cells_a], r_minus[cells_a])",
      "side_a = np.where(-d_a > 0, r_minus[cells_a], r_plus[cells_a])", MONOTONE, "the array form (the kernel's reference)"),
    M("thermal.fct.bounds_of_high_order_kernel", FCT, "vertex_bounds_of_both(self.cells, x_low, x_old,",
      "vertex_bounds_of_both(self.cells, x_high, x_old,", MONOTONE, "the compiled path's bounds from the corrected step"),
    M("thermal.fct.gain_loss_factor_swapped_kernel", "solvers/thermal/limiter_kernels.py",
      "            one += 1\n        side_a = cell[a, R_PLUS] if -((1.0 - 0.0) * da) > 0 else cell[a, R_MINUS]",
      "            one += 1\n        side_a = cell[a, R_MINUS] if -((1.0 - 0.0) * da) > 0 else cell[a, R_PLUS]", MONOTONE,
      "the compiled combination's first pass takes the wrong factor of a face's upwind side"),
    M("thermal.tvd.ratio_factor", TVD, "r = np.where(flat, 1.0, 2.0 * np.einsum(",
      "r = np.where(flat, 1.0, 1.0 * np.einsum(", ADVECTION, "the ratio of Darwish & Moukalled without its 2"),
    M("thermal.tvd.correction_sign", TVD, "phi = 0.5 * g * flux_limiter(r, self.limiter) * delta",
      "phi = -0.5 * g * flux_limiter(r, self.limiter) * delta", ADVECTION, "anti-diffusion turned diffusion"),
    M("thermal.tvd.van_leer_denominator", TVD, "return (r + np.abs(r)) / (1.0 + np.abs(r))",
      "return (r + np.abs(r)) / (2.0 + np.abs(r))", ADVECTION),
    M("thermal.inflow_enthalpy_outflow_faces", ADVECTION_KERNELS,
      "if q < 0 and np.isfinite(held[j]):\n                c = boundary_cell[j]\n                gb = -q * cp[c]\n                values[",
      "if q > 0 and np.isfinite(held[j]):\n                c = boundary_cell[j]\n                gb = -q * cp[c]\n                values[",
      ADVECTION + ("tests/solvers/thermal/test_advection_kernels.py",),
      "held enthalpy where fluid leaves (the upwind values' kernel, the phases' sum's; the kernel test holds the one-phase kernel to it)"),
    M("thermal.inflow_enthalpy_outflow_faces_one_phase", ADVECTION_KERNELS,
      "if q < 0 and np.isfinite(held[j]):\n                c = boundary_cell[j]\n                gb = -q * cp[c]\n                boundary_values[",
      "if q > 0 and np.isfinite(held[j]):\n                c = boundary_cell[j]\n                gb = -q * cp[c]\n                boundary_values[",
      ADVECTION, "held enthalpy where fluid leaves (the one-phase operator's kernel)"),
    M("hydraulics.contact.h0_dropped", APERTURES, "return residual_aperture + np.maximum(0.0, np.asarray(opening",
      "return 0.0 * residual_aperture + np.maximum(0.0, np.asarray(opening", CONTACTS),
    M("hydraulics.contact.opening_sign", APERTURES, "out[k] = max(0.0, u0[k] - overlap)",
      "out[k] = max(0.0, overlap - u0[k])", CONTACTS, "opens when pressed together"),
    M("hydraulics.two_phase.downwind_channels", TWO_PHASE_KERNELS, "forward = d >= 0.0 if direction[c] == 0",
      "forward = d < 0.0 if direction[c] == 0",
      TWO_PHASE_TESTS, "phase conductances of the downwind pore"),
    M("hydraulics.two_phase.held_face_downwind", TWO_PHASE_NEWTON, "out_b = dpb >= 0.0", "out_b = dpb < 0.0",
      TWO_PHASE_TESTS, "the reservoir's state on outflow, the pore's on inflow"),
    M("hydraulics.vpn.boundary_mass_flux_sign", VPN_EXCHANGE, 'fields["boundary.mass_flux"] = B\n',
      'fields["boundary.mass_flux"] = -B\n', BOUNDARY_FLUX, "published positive into the specimen"),
    M("hydraulics.two_phase.boundary_mass_flux_sign", TWO_PHASE,
      'fields["boundary.mass_flux"] = face_flux[0] + face_flux[1]',
      'fields["boundary.mass_flux"] = -(face_flux[0] + face_flux[1])', BOUNDARY_FLUX),
    M("coupler.aitken_omega_sign", ACCELERATION, "self.omega = -self.omega * float((self.previous * weight) @ dr)",
      "self.omega = self.omega * float((self.previous * weight) @ dr)", SCHEMES),
    M("coupler.aitken_first_relaxation", ACCELERATION, "np.copysign(min(self.initial, abs(self.omega)), self.omega)",
      "np.copysign(max(self.initial, abs(self.omega)), self.omega)", SCHEMES, "preCICE's cap on the first omega"),
    M("coupler.iqn_ils_update_sign", ACCELERATION, "return h + np.column_stack(self.W) @ c",
      "return h - np.column_stack(self.W) @ c", SCHEMES),
    M("coupler.adaptive_not_halved", BASE, "h, retries, nominal = h / 2, retries + 1, True",
      "h, retries, nominal = h / 1.5, retries + 1, True", ADAPTIVE),
    M("coupler.adaptive_step_not_kept", BASE, "self.dt = h if retries else min(self.dt_max, h * self.growth)",
      "self.dt = self.dt if retries else min(self.dt_max, h * self.growth)", ADAPTIVE,
      "the halved step is not carried to the next macro step"),
    # --- the strengthened assertions of existing tests, each on its own ---------------------------
    M("hydraulics.vpn.volume_rate_sign.component_test", VPN, "self.volume = self.volume + h * self.volume_rate",
      "self.volume = self.volume - h * self.volume_rate",
      ("tests/solvers/hydraulics/test_vpn_component.py::test_volume_rate_raises_pressure_and_keeps_mass",)),
    M("mesh.pore_gap_radius_slip.moving_gap_test", "cosim/mesh/geometry.py", "d = max(dc - radii[c], 0.0)",
      "d = max(dc - 1.001 * radii[c], 0.0)",
      ("tests/solvers/hydraulics/test_vpn_coupling.py::test_gap_apertures_follow_the_moving_spheres",),
      "a 0.1 % radius slip in the gap"),
    M("fluids.peneloux_srk_sign.thermo_test", "solvers/fluids/peng_robinson.py", "0.40768 * (0.29441 - z_ra)",
      "0.40768 * (0.29441 + z_ra)", ("tests/solvers/fluids/test_backends.py::test_thermo_backend_equals_peng_robinson",)),
    M("dem.normal_stiffness_half.bar_test", LAW, "return 2.0 * young_a * radius_a * young_b * radius_b",
      "return 1.0 * young_a * radius_a * young_b * radius_b",
      ("tests/solvers/mechanics/test_dem_bar.py::test_softens_after_peak_with_broken_bonds",)),
    # --- test infrastructure ----------------------------------------------------------------------
    M("tests.numba_cache_not_fresh", "tests/conftest.py", 'os.environ["NUMBA_CACHE_DIR"] = NUMBA_CACHE_DIR  #',
      'NUMBA_CACHE_DIR = os.environ.get("NUMBA_CACHE_DIR", "")  #', ("tests/infrastructure/test_fresh_caches.py",),
      "the run compiles into a cache it did not create"),
]
del M


def copy_repo(dest: str) -> str:
    root = os.path.join(dest, "repo")
    shutil.copytree(REPO, root, ignore=IGNORE)
    return root


def apply(root: str, mutant: Mutant) -> str | None:
    """Apply ``mutant`` in the copy at ``root``; None when applied, else the outcome that stops it."""
    path = os.path.join(root, mutant.file)
    if not os.path.exists(path):
        return "snippet not found"
    with open(path, encoding="utf-8") as f:
        text = f.read()
    count = text.count(mutant.original)
    if count == 0:
        return "snippet not found"
    if count > 1:
        return "snippet ambiguous"
    with open(path, "w", encoding="utf-8") as f:
        f.write(text.replace(mutant.original, mutant.replacement))
    return None


def run_tests(root: str, tests, timeout: float) -> tuple[str, float, str]:
    """Run ``tests`` in the copy; ("passed" | "failed" | "timeout", seconds, last output line)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")  # the copy's code, not an installed one
    env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="numba-", dir=os.path.dirname(root))
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("NUMBA_NUM_THREADS", "1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests]
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - start, ""
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    last = lines[-1] if lines else proc.stderr.strip().splitlines()[-1:] or [""]
    last = last if isinstance(last, str) else last[0]
    return ("passed" if proc.returncode == 0 else "failed"), time.perf_counter() - start, last


def check_imports_from(root: str) -> None:
    """Refuse to run when the copy's packages would not be the ones imported (an install shadowing them)."""
    env = dict(os.environ, PYTHONPATH=root)
    out = subprocess.run([sys.executable, "-c", "import cosim, solvers, couplers; print(cosim.__file__); "
                          "print(solvers.__file__); print(couplers.__file__)"],
                         cwd=root, env=env, capture_output=True, text=True, check=True).stdout.split()
    bad = [p for p in out if not os.path.abspath(p).startswith(os.path.abspath(root))]
    if bad:
        raise SystemExit(f"tools/mutate.py: the copy's packages are shadowed by {bad}; run from a clean environment")


def run_mutant(mutant: Mutant, timeout: float, baseline: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix="thmcosim-mutant-") as tmp:
        root = copy_repo(tmp)
        check_imports_from(root)
        if baseline:
            status, seconds, last = run_tests(root, mutant.tests, timeout)
            if status != "passed":
                return dict(outcome=f"baseline {status}", seconds=seconds, detail=last)
        stop = apply(root, mutant)
        if stop is not None:
            return dict(outcome=stop, seconds=0.0, detail="")
        status, seconds, last = run_tests(root, mutant.tests, timeout)
        outcome = {"failed": "caught", "passed": "survived", "timeout": "timeout"}[status]
        return dict(outcome=outcome, seconds=seconds, detail=last)


def markdown(results) -> str:
    rows = ["| mutant | file | change | outcome | tests | s |", "|---|---|---|---|---|---|"]
    for mutant, r in results:
        change = f"`{mutant.original.strip()[:60]}` → `{mutant.replacement.strip()[:60]}`"
        change = change.replace("|", "\\|").replace("\n", "\\n")  # one table row per mutant
        tests = ", ".join(t.split("/")[-1] for t in mutant.tests)
        rows.append(f"| {mutant.id} | {mutant.file} | {change} | {r['outcome']} | {tests} | {r['seconds']:.0f} |")
    counts = {}
    for _, r in results:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    summary = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    return "\n".join(rows) + f"\n\n{len(results)} mutants: {summary}.\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-k", action="append", default=[],
                        help="run only mutants whose id contains this text (repeat for several)")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--check", action="store_true", help="only check that every snippet is found once")
    parser.add_argument("--baseline", action="store_true", help="run each mutant's tests unmutated first")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per test run (default 900)")
    parser.add_argument("--markdown", help="write the results table to this file")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.k or any(k in m.id for k in args.k)]
    if args.list:
        for m in chosen:
            print(f"{m.id:40s} {m.file}  [{', '.join(m.tests)}]")
        return 0
    if args.check:
        bad = 0
        for m in chosen:
            path = os.path.join(REPO, m.file)
            text = open(path, encoding="utf-8").read() if os.path.exists(path) else ""
            status = {0: "snippet not found", 1: "ok"}.get(text.count(m.original), "snippet ambiguous")
            bad += status != "ok"
            print(f"{m.id:45s} {status}")
        return 1 if bad else 0
    results = []
    for n, mutant in enumerate(chosen, 1):
        r = run_mutant(mutant, args.timeout, args.baseline)
        results.append((mutant, r))
        print(f"[{n:2d}/{len(chosen)}] {mutant.id:40s} {r['outcome']:18s} {r['seconds']:6.1f} s  {r['detail']}", flush=True)
    table = markdown(results)
    print()
    print(table)
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as f:
            f.write(table)
    return 0 if all(r["outcome"] == "caught" for _, r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
