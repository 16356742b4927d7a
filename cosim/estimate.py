"""What a run will cost, known before its first step: sizes, sub-steps per macro step, wall time.

The wall time comes from a short probe: each component, initialised, takes two of its sub-steps
(the second is timed; the first pays for compilation and factorisations; a first one over
:data:`PROBE_BUDGET` stands alone only in a run of few such sub-steps) from a saved state that is
restored afterwards, so a run that probes gives the same results as one that does not (the
contract: ``restore_state`` then ``step`` is bit-identical to ``step``). The estimate is

    wall [s] ~ macro steps x sum over components of (sub-steps per macro step x wall per sub-step)

which leaves out output writing and mesh motion (a lower bound for coupled runs with a moving mesh).
An adaptive run's macro steps are counted on its growth schedule without refusals: steps start at
``coupling.dt`` and grow by ``growth`` per step up to ``dt_max`` (:func:`adaptive_schedule`), so the
count is a lower bound (each halving adds steps); each step's sub-steps are counted at its own size.
"""

from __future__ import annotations

import math
import resource
import sys
import time
from dataclasses import dataclass, field

from cosim.scene import SceneError

#: a run of more sub-steps than this is refused: at the fastest ~10 us per sub-step it takes over a day
MAX_TOTAL_SUBSTEPS = 1e10

#: the probe stops after the first sub-step of a component if that took longer than this [s] and the run
#: has fewer than :data:`PROBE_SHARE` sub-steps of that component
PROBE_BUDGET = 5.0
#: a run with at least this many sub-steps of a component is probed with a second sub-step even after a
#: long first one (which may be mostly compilation on a fresh cache): the second then costs at most
#: 1/PROBE_SHARE of the run's own time in that component
PROBE_SHARE = 20


@dataclass
class CostEstimate:
    cells: int
    pores: int
    channels: int
    particles: int
    macro_steps: int
    substeps: dict[str, int] = field(default_factory=dict)  #: per macro step, by component
    substep_wall: dict[str, float] = field(default_factory=dict)  #: [s] per sub-step, by component (probe)
    peak_memory_mb: float = 0.0
    #: sub-steps of the whole run, by component (macro steps x sub-steps when the step is fixed)
    run_substeps: dict[str, float] = field(default_factory=dict)
    adaptive: bool = False  #: macro steps counted on the adaptive growth schedule (a lower bound)

    @property
    def total_substeps(self) -> float:
        if self.run_substeps:
            return float(sum(self.run_substeps.values()))
        return float(self.macro_steps) * sum(self.substeps.values())

    def wall_time(self) -> float | None:
        """Estimated wall time of the whole run [s], or None without a probe."""
        if not self.substep_wall:
            return None
        totals = self.run_substeps or {c: self.macro_steps * n for c, n in self.substeps.items()}
        return sum(n * self.substep_wall.get(c, 0.0) for c, n in totals.items())

    def line(self) -> str:
        """The estimate in one line."""
        sizes = f"{self.cells:,} cells, {self.pores:,} pores, {self.particles:,} spheres"
        sub = ", ".join(f"{c} {n:,}" for c, n in self.substeps.items())
        wall = self.wall_time()
        when = f"; about {format_duration(wall)} wall time" if wall is not None else ""
        steps = f"at least {self.macro_steps:,} macro steps (adaptive)" if self.adaptive else f"{self.macro_steps:,} macro steps"
        return (f"estimate: {sizes}; {steps} x sub-steps ({sub}){when}; "
                f"peak memory so far {self.peak_memory_mb:,.0f} MB")


def format_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "forever"
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


def peak_memory_mb() -> float:
    """Peak resident memory of this process [MB] (ru_maxrss is kB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0**2 if sys.platform == "darwin" else 1024.0)


def substeps_per_macro_step(comp, dt: float, safety: float) -> int:
    """``ceil(dt / (safety max_dt))``, as the sequential coupler sub-cycles; SceneError if max_dt is not positive."""
    limit = comp.max_dt()
    if not limit > 0:
        raise SceneError(f"{comp.name}: no positive step is stable (max_dt() = {limit}); check its material and fluid values")
    if math.isinf(limit):
        return 1
    n = dt / (safety * limit)
    return max(1, math.ceil(n - 1e-12)) if n < 1e18 else int(1e18)


def adaptive_schedule(span: float, dt: float, dt_max: float, growth: float) -> list[tuple[float, int]]:
    """An adaptive run's macro steps without refusals, as ``(step size [s], how many)`` pairs.

    Steps start at ``dt`` and grow by ``growth`` per step, ``dt growth^k``, until ``dt_max``; the rest of
    ``span`` goes in steps of ``dt_max``, the last one shortened to end on ``span``.
    """
    out, t, h = [], 0.0, float(dt)
    while t < span * (1 - 1e-12) and h < dt_max and growth > 1:
        out.append((h, 1))
        t += h
        h = min(dt_max, h * growth)
    if t < span * (1 - 1e-12):
        out.append((min(h, dt_max), max(1, math.ceil((span - t) / min(h, dt_max) - 1e-9))))
    return out


def _step_key(scene, comp) -> str:
    """The scene key that chose ``comp``'s explicit step: ``<physics>.scheme`` where it has one, else its backend."""
    options = getattr(scene, comp.name, None)
    scheme = getattr(options, "scheme", None)
    if scheme is not None:
        return f"{comp.name}.scheme = {scheme!r}"
    return f"{comp.name}.backend = {getattr(options, 'backend', None)!r}"


def _check_substep_limit(scene, coupler, substeps: dict[str, int]) -> None:
    """SceneError if a component needs more sub-steps per macro step than ``coupling.max_substeps``.

    The run would refuse its first macro step (:meth:`couplers.base.Coupler.substeps`); an adaptive
    coupler halves the step down to ``coupling.dt_min`` first, so there the smallest step is checked:
    sub-steps needed at ``dt_min`` = ``n(dt) dt_min / dt``.
    """
    c = scene.coupling
    limit = getattr(coupler, "max_substeps", c.max_substeps)
    smallest = getattr(coupler, "dt_min", None) or 1e-6 * c.dt if c.adaptive else c.dt
    at = f"{smallest:.4g} s (coupling.dt_min)" if c.adaptive else f"{c.dt:.4g} s"
    for name, n in substeps.items():
        need = n * smallest / c.dt
        if need > limit:
            comp = next(x for x in coupler.components if x.name == name)
            advice = getattr(coupler, "alternatives", {}).get(name, "an implicit scheme")
            raise SceneError(f"{_step_key(scene, comp)}: {need:,.0f} sub-steps per macro step of {at}, over "
                             f"coupling.max_substeps = {limit:,.0f}; use {advice}")


def _probe(comp, fields, h: float, run_substeps: float = math.inf) -> float:
    """Wall time of one sub-step of ``h`` [s] of ``comp`` [s] (the second of two; the first alone when it
    took over :data:`PROBE_BUDGET` and the run has fewer than :data:`PROBE_SHARE` sub-steps of ``comp``);
    its state is restored afterwards. (On a fresh numba cache the first sub-step compiles the kernels:
    14 s against 0.08 s for the heat scene's second, which made the estimate 24 min for a 1.5 min run.)"""
    state = comp.save_state()
    try:
        comp.receive(fields)
        start = time.perf_counter()
        comp.step(h)
        first = time.perf_counter() - start
        if first > PROBE_BUDGET and run_substeps < PROBE_SHARE:
            return first
        start = time.perf_counter()
        comp.step(h)
        return time.perf_counter() - start
    finally:
        comp.restore_state(state)


def estimate_cost(scene, run, coupler, probe: bool = True) -> CostEstimate:
    """The cost of running ``coupler`` (built from ``scene`` and ``run``) to ``scene.time.end``.

    Initialises the coupler if it is not yet. SceneError if the run would take more than
    :data:`MAX_TOTAL_SUBSTEPS` sub-steps.
    """
    if not getattr(coupler, "_initialized", False):
        coupler.initialize()
    mesh = run.mesh
    dt, safety = scene.coupling.dt, scene.coupling.safety
    est = CostEstimate(
        cells=mesh.n_cells if mesh is not None else 0,
        pores=mesh.n_vp if mesh is not None else 0,
        channels=mesh.n_channels if mesh is not None else 0,
        particles=run.specimen.n_particles,
        macro_steps=round(scene.time.end / dt),
    )
    for comp in coupler.components:
        est.substeps[comp.name] = substeps_per_macro_step(comp, dt, safety)
    dt_max, growth = getattr(coupler, "dt_max", dt), getattr(coupler, "growth", 1.0)
    if scene.coupling.adaptive and dt_max > dt and growth > 1:
        schedule = adaptive_schedule(scene.time.end, dt, dt_max, growth)
        est.adaptive, est.macro_steps = True, sum(n for _, n in schedule)
        est.run_substeps = {comp.name: float(sum(n * substeps_per_macro_step(comp, h, safety) for h, n in schedule))
                            for comp in coupler.components}
    _check_substep_limit(scene, coupler, est.substeps)
    if est.total_substeps > MAX_TOTAL_SUBSTEPS:
        worst = max(est.substeps, key=est.substeps.get)
        raise SceneError(f"the run needs {est.total_substeps:.3g} sub-steps ({est.macro_steps:,} macro steps x "
                         f"{est.substeps[worst]:.3g} of {worst}); at most {MAX_TOTAL_SUBSTEPS:.0e}")
    if probe:
        for comp in coupler.components:
            total = est.run_substeps.get(comp.name, est.macro_steps * est.substeps[comp.name])
            est.substep_wall[comp.name] = _probe(comp, coupler.fields, dt / est.substeps[comp.name], total)
    est.peak_memory_mb = peak_memory_mb()
    return est
