"""Time the virtual pore network: cost per channel-step, per step at YADE-FlowEngine sizes, and
explicit vs implicit at equal accuracy.

Run:  python benchmarks/bench_vpn.py [--channels 1e4 1e5 1e6] [--steps 20] [--two-phase-parts] [--implicit]

Meshes are all-fluid structured boxes (every cell a pore, ~2 channels per pore), the network shape
of a pore-dense specimen; the step cost depends only on the pore and channel counts. "step" is
``comp.step(comp.max_dt())`` (the flux and stability limit are evaluated once per step and shared).
Peer: YADE FlowEngine, 8 ms per step at 2,000 spheres (~12,000 pores) and 61 ms at 9,000 spheres
(~56,000 pores), single-threaded, on this machine class (DESIGN.md §4).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cosim.fields import FieldStore
from cosim.mesh import SharedMesh
from solvers.hydraulics import create_vpn, create_vpn_implicit

CASES = {
    "liquid, linear EOS": {"liquid": {"backend": "linear", "fluid": "water"}},
    "liquid, PR water": {},
    "two-phase, PR water+air": {"initial_liquid_fraction": 0.8},
}


def box_mesh(n_hex):
    """A cube of ~``n_hex`` Kuhn-split hexahedra (6 pores each), 1 mm cells."""
    k = max(1, round(n_hex ** (1 / 3)))
    return SharedMesh.structured_box([[0, 0, 0], [k * 1e-3] * 3], (k, k, k), solid=False)


def time_steps(mesh, options, steps, implicit=False):
    """Best-of-3 wall time [s] per step after a warm-up step."""
    factory = create_vpn_implicit if implicit else create_vpn
    comp = factory(dict(options, boundary={"xmin": {"kind": "pressure", "value": 2e5}}, gamma=0.2))
    comp.initialize(mesh, FieldStore())
    dt = None if not implicit else 1e-9
    comp.step(dt or comp.max_dt())
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(steps):
            comp.step(dt or comp.max_dt())
        best = min(best, (time.perf_counter() - start) / steps)
    return best


def channel_step_table(channel_counts, steps):
    print("\nVPN explicit step, cost per channel-step (structured all-fluid box)")
    print(f"{'case':<26}{'pores':>10}{'channels':>11}{'ms/step':>10}{'ns/channel-step':>17}")
    for target in channel_counts:
        mesh = box_mesh(target / 11.0)  # ~11 channels per hexahedron
        for label, options in CASES.items():
            seconds = time_steps(mesh, options, steps)
            print(f"{label:<26}{mesh.n_vp:>10}{mesh.n_channels:>11}{1e3 * seconds:>10.2f}{1e9 * seconds / mesh.n_channels:>17.1f}")


def peer_table(steps):
    print("\nVPN per step at YADE FlowEngine sizes (YADE: 8 ms at ~12,000 pores, 61 ms at ~56,000 pores)")
    print(f"{'case':<34}{'pores':>10}{'channels':>11}{'ms/step':>10}{'YADE ms':>9}")
    for n_hex, yade in ((2000, 8.0), (9300, 61.0)):
        mesh = box_mesh(n_hex)
        for label, options in CASES.items():
            seconds = time_steps(mesh, options, steps)
            print(f"{'explicit, ' + label:<34}{mesh.n_vp:>10}{mesh.n_channels:>11}{1e3 * seconds:>10.2f}{yade:>9.0f}")
        seconds = time_steps(mesh, CASES["liquid, linear EOS"], steps, implicit=True)
        print(f"{'implicit, liquid, linear EOS':<34}{mesh.n_vp:>10}{mesh.n_channels:>11}{1e3 * seconds:>10.2f}{yade:>9.0f}")


def implicit_table(steps, sizes=(2000, 9300)):
    """vpn_implicit per step, as a coupler takes them: single phase at 1 s steps of a pressure step
    held at zmin; two phases (80% water, 20% air, PR) at 1e-3 s and 0.1 s steps with liquid held at
    0.2 MPa on zmin (flowing in) and 0.1 MPa on zmax. ms/step (CPU time of this process, which a
    shared machine's load disturbs less than wall time), Newton iterations and LU factorisations
    per step (two phases: of the pressure system + of the full Jacobian)."""
    print("\nvpn_implicit per step (YADE FlowEngine, single phase: 8 ms at ~12,000 pores, 61 ms at ~56,000)")
    print(f"{'case':<34}{'dt [s]':>7}{'pores':>8}{'channels':>10}{'ms/step':>9}{'Newton/step':>13}{'LU/step':>9}")
    held = {"zmin": {"kind": "pressure", "value": 2e5}, "zmax": {"kind": "pressure", "value": 1e5}}
    held2 = {"zmin": {"kind": "pressure", "value": 2e5, "liquid_fraction": 1.0},
             "zmax": {"kind": "pressure", "value": 1e5}}
    cases = (("linear water", CASES["liquid, linear EOS"] | {"boundary": held}, 1.0),
             ("PR water", {"boundary": held}, 1.0),
             ("two-phase, PR water+air", {"boundary": held2, "initial_liquid_fraction": 0.8}, 1e-3),
             ("two-phase, PR water+air", {"boundary": held2, "initial_liquid_fraction": 0.8}, 0.1))
    for n_hex in sizes:
        mesh = box_mesh(n_hex)
        for label, options, dt in cases:
            comp = create_vpn_implicit(options | {"initial_pressure": 1e5})
            comp.initialize(mesh, FieldStore())
            comp.step(dt)  # warm-up: first factorisation, numba
            lu = lambda: comp.factorisations + getattr(comp, "pressure_factorisations", 0)  # noqa: E731
            n0, f0 = comp.newton_iterations, lu()
            start = time.process_time()
            for _ in range(steps):
                comp.step(dt)
            seconds = (time.process_time() - start) / steps
            print(f"{label:<34}{dt:>7g}{mesh.n_vp:>8}{mesh.n_channels:>10}{1e3 * seconds:>9.2f}"
                  f"{(comp.newton_iterations - n0) / steps:>13.2f}{(lu() - f0) / steps:>9.2f}", flush=True)


def two_phase_parts_table(steps):
    """What each part of the two-phase speed-up gives, in one run: the compiled Peng–Robinson split
    and the one-step pressure predictor switched off in turn (the compiled flux pass stays on)."""
    import solvers.fluids.two_phase as two_phase
    from solvers.hydraulics.vpn.component import VirtualPoreNetwork

    compiled, predictor = two_phase._both_peng_robinson, VirtualPoreNetwork._predicted_pressure
    print("\nVPN two-phase step, parts of the split (YADE: 8 ms at ~12,000 pores, 61 ms at ~56,000 pores)")
    print(f"{'split':<32}{'pores':>10}{'ms/step':>10}")
    try:
        for n_hex in (2000, 9300):
            mesh = box_mesh(n_hex)
            for label, use_compiled, use_predictor in (("compiled + predictor (default)", True, True),
                                                       ("compiled, previous pressures", True, False),
                                                       ("vectorised, previous pressures", False, False)):
                two_phase._both_peng_robinson = compiled if use_compiled else (lambda *models: False)
                VirtualPoreNetwork._predicted_pressure = predictor if use_predictor else (lambda self, c2: None)
                seconds = time_steps(mesh, CASES["two-phase, PR water+air"], steps)
                print(f"{label:<32}{mesh.n_vp:>10}{1e3 * seconds:>10.2f}", flush=True)
    finally:
        two_phase._both_peng_robinson, VirtualPoreNetwork._predicted_pressure = compiled, predictor


def equal_accuracy_table():
    from scenarios import pressure_diffusion_bar

    print("\nPressure diffusion bar (20 cells, to D t / L^2 = 0.5): explicit vs implicit at equal accuracy")
    print(f"{'backend':<14}{'steps/tau':>10}{'steps':>8}{'wall [s]':>10}{'max error, tau 0.05 / 0.5':>28}")
    for backend, per_tau in (("vpn", None), ("vpn_implicit", 200), ("vpn_implicit", 1000)):
        r = pressure_diffusion_bar.run(20, backend, implicit_steps_per_tau=per_tau or 1000)
        per = f"{per_tau}" if per_tau else "0.9max_dt"  # explicit: the coupler's sub-steps (safety 0.9)
        print(f"{backend:<14}{per:>10}{r['steps']:>8}{r['wall']:>10.3f}"
              f"{100 * r['max_error'][0]:>19.2f} % / {100 * r['max_error'][-1]:.2f} %")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--channels", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--two-phase-parts", action="store_true", help="only the table of the two-phase split's parts")
    parser.add_argument("--implicit", action="store_true", help="only the single-phase implicit table")
    args = parser.parse_args(argv)
    if args.implicit:
        implicit_table(args.steps)
        return
    if args.two_phase_parts:
        two_phase_parts_table(args.steps)
        return
    channel_step_table([int(c) for c in args.channels], args.steps)
    peer_table(args.steps)
    equal_accuracy_table()


if __name__ == "__main__":
    main()
