"""The paper's §4 pore state on the heat bar's packing mesh, its ends cooled fast: the set-up shared by
test_implicit_two_phase_predictor.py and test_implicit_two_phase_pieces.py.

80% water and 20% air (PR + Péneloux water, PR air) at 0.1 MPa, closed; the ends cooled 40 K in
0.5 s by a prescribed cell.temperature (34 times faster than the §4 benchmark's 17 s, so that the
pressure differences that cost Newton iterations build within a short test).
"""

import numpy as np

from cosim.fields import FieldStore
from solvers.hydraulics import create_vpn_implicit

T0, COOLING, DURATION = 323.16, 40.0, 0.5  # 40 K in 0.5 s at the ends
DT, STEPS = 1e-3, 80
TOL = 1e-10  # newton_tolerance (the option's default, set explicitly)


def cooled_temperature(mesh, t):
    """T0 - 40 K (t / 0.5 s) (2 z / Lz - 1)^2 [K]: the ends cooled, the centre unchanged."""
    z = (mesh.centroids[:, 2] - mesh.box[0][2]) / (mesh.box[1][2] - mesh.box[0][2])
    return T0 - COOLING * (t / DURATION) * (2.0 * z - 1.0) ** 2


def cooled_network(mesh):
    """The two-phase implicit network of the §4 pore state, initialised at t = 0: ``(component, fields)``."""
    comp = create_vpn_implicit({"initial_liquid_fraction": 0.8, "initial_pressure": 1e5, "initial_temperature": T0,
                                "read_temperature": True, "newton_tolerance": TOL})
    fields = FieldStore(mesh.entity_sizes())
    fields.set_size("particle", int(mesh.cell_particle.max()) + 1)
    fields["cell.temperature"] = cooled_temperature(mesh, 0.0)
    comp.initialize(mesh, fields)
    return comp, fields


def advance(comp, fields, mesh, steps):
    """Lie steps of DT (temperature received, then the step): Newton iterations per step and the
    largest relative change of each phase's total mass in one step."""
    iterations, drift = [], 0.0
    for _ in range(steps):
        before = np.array(comp.total_masses())
        fields["cell.temperature"] = cooled_temperature(mesh, comp.time + DT)
        comp.receive(fields)
        comp.step(DT)
        iterations.append(comp.last_newton_iterations)
        drift = max(drift, float(np.max(np.abs(np.array(comp.total_masses()) - before) / before)))
    return np.array(iterations), drift
