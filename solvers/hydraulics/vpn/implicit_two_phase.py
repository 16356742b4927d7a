r"""Fully implicit two-phase virtual pore network (``hydraulics.vpn_implicit`` with two phases).

State per pore i: the liquid and gas masses :math:`m_{q,i}, m_{p,i}` [kg]; the pressure
:math:`P_i` and liquid fraction :math:`\alpha_i` follow from them at one pressure
(:func:`solvers.fluids.split_two_phase`, on the new volume :math:`V_i^{n+1} = V_i^n + \Delta t
\dot V_i` and the pore temperature T of the last exchange). Backward Euler on the paper's eq. 3
for each phase k, with the Newton unknowns :math:`y_i = (P_i, \alpha_i)` and
:math:`m_q = \alpha V \rho_q(P, T)`, :math:`m_p = (1 - \alpha) V \rho_p(P, T)`:

.. math::

    R_{k,i}(y) = m_{k,i}(y) - m_{k,i}^n + \Delta t \Big[\sum_{f \ni i} \pm F_{k,f}
                 + \sum_{b \ni i} F_{k,b} - \dot m_{k,i}^{in}\Big] = 0,\qquad
    F_{k,f} = \rho_k(P_u)\, k_k(\alpha_u, \mu_{q,u}, \mu_{p,u})\, (P_i - P_j),

all at the new state: :math:`k_k` are the two stratified layers' conductances of
:mod:`.channel_flow` (the cubic law at :math:`\alpha` = 0, 1), with the liquid fraction, densities
and viscosities of the upwind pore u (i if :math:`P_i \ge P_j`). A pressure-held face is a
half-channel (:func:`.network.boundary_half_channels`) to a reservoir of the face's pressure,
liquid fraction and temperature, upwind when fluid enters; a mass-flow face brings its phase in,
or takes out (rate < 0) the pore's mixture, :math:`-\dot m\, m_k / (m_q + m_p)`. The unknowns are
(P, alpha) rather than the masses because the masses' pressure, from the split, carries the
split's tolerance, which the fluxes multiply by :math:`\Delta t / \tau` (:math:`\tau` the pore's
relaxation time, ~3e-12 s on a packing mesh).

Newton (:mod:`.implicit_two_phase_newton`, :mod:`.implicit_two_phase_algebra`): each update solves
first the pressure system (the Jacobian without the upwind conductances' derivatives, reduced to
one volume balance per pore, :func:`.implicit_two_phase_algebra.pressure_newton_update`; its LU is
reused over iterations and steps as the preconditioner of a GMRES on the current matrix, followed by
a coarse correction on the network's connected parts (which fixes each closed part's mean pressure,
the mode a Laplacian barely regularised by capacitances leaves to the smallest change of the
matrix), and refactorised only when that does not converge in a few iterations,
:func:`.implicit_two_phase_pressure.solve_pressure_system`; the factorised matrix is part of the
saved state); if an iteration does not cut the residual tenfold, the rest of the step uses the
full Jacobian (2V x 2V, exact but for :math:`\partial\mu/\partial P`, assembled by a compiled
kernel on a fixed CSC pattern), solved by GMRES right-preconditioned with the pressure-system
update (the kept LU, no inner iteration) to 1e-3 of the current residual, or, if that does not
converge in 30 iterations, by its SuperLU factorisation, reused while the residual keeps falling
tenfold. The per-channel conductances, fluxes and (for a full Jacobian) their slopes are one compiled pass
(:mod:`.implicit_two_phase_kernels`); the split of the new masses is finished from the converged
iterate's densities without another EOS call, and a received temperature change starts the split
from its first-order pressure change (:mod:`.implicit_two_phase_state`); Newton starts from that
state plus the last step's flow change scaled to this step, whose error is O(dt^2) where the
old state's is O(dt), so that millisecond steps converge in one iteration
(:mod:`.implicit_two_phase_predictor`); each pressure-system update is linearised on the
upwind sides it predicts (the last step's first, recomputed if the update flips a channel's
sides), since near equilibrium a first update flips ~1/4 of the channels and the old sides'
linearisation then leaves a second iteration
(:meth:`.implicit_two_phase_newton.TwoPhaseNewton._piece_update`). An update that would carry a liquid fraction past 0 or 1 goes halfway to the bound
instead; an update that leaves the equations of state's domain (a gas at P <= 0) is halved, up
to 30 times, and one that does not lower the residual's norm up to 6 times (a backtracking line
search; then the best step tried is taken). Newton stops when every
:math:`|R_{k,i}|` is below ``newton_tolerance`` times the pore's fluid mass or, if larger, 100 ulps
of :math:`\Delta t \sum_f G_{k,f} |P|` over its channels: a flux :math:`G (P_i - P_j)` is known only to
an ulp of the pressures, and when :math:`\Delta t \gg \tau` that round-off, not Newton, sets the
smallest residual.

Conservation: after convergence the masses are set in flux form, :math:`m^{n+1} = m^n - \Delta t\,
\mathrm{out}(y^*)` with the fluxes of the converged iterate, so every channel flux leaves one pore
and enters the other: each phase's mass is conserved in every closed part to round-off. A
negative mass no larger than the Newton tolerance (the residual of a vanishing phase) is set to
zero and counted in ``clipped_mass``; a larger one raises ``StepFailed``. The state then comes from
these masses by the split, so :math:`\alpha \in [0, 1]`. The price of pore-by-pore conservation
is a pressure noise of up to ~100 ulps of P times :math:`\Delta t / \tau` (the accepted round-off
residual over the pore's capacitance): negligible in gas-rich pores, it shows in liquid-rich ones
at large steps (measured with liquid held at 1 MPa on the heat bar, pores cooled: liquid-rich
pores scatter by ~1e-5 about the held pressure at 0.01-0.1 s steps, ~1e-4 at 1 s, 3e-7 at 1e-3 s;
BENCHMARKS.md).

Stability: for frozen conductances the step's matrix :math:`C/\Delta t + \sum_k W_k \mathcal{L}_k`
has a positive diagonal, non-positive off-diagonals and is diagonally dominant (an M-matrix), and
implicit upwind transport of the fraction is monotone, for any :math:`\Delta t`: no CFL limit, so
``max_dt()`` is ``inf`` and the step is set by accuracy and by Newton converging (``StepFailed``
otherwise, the state unchanged, so that an adaptive coupler halves the step). Measured: steps of
1e-3 to 1 s on the heat bar's packing mesh (1e9 to 1e12 explicit limits) with 1-3 iterations
when closed, up to 12 in the first step of liquid flooding in at 1 MPa (BENCHMARKS.md). Iterations: ``newton_iterations`` in all, ``last_newton_iterations`` of the last
step.

Channels come from :func:`.channels.network_channels`, as for the other backends: the face
channels, then the contact channels (apertures h0 + opening, refreshed at every receive).
Published: the pore state, channel, contact-channel and boundary-face fluxes per phase (averages
over the steps since the first step after the last ``receive``; before any step, the fluxes of
the current state).
"""

from __future__ import annotations

import logging

import numpy as np

from cosim.component import StepFailed
from solvers.fluids import split_two_phase

from .component import WRITES as EXPLICIT_WRITES
from .component import VirtualPoreNetwork
from .implicit_two_phase_algebra import PressureFactor, PressurePattern
from .implicit_two_phase_kernels import JacobianPattern
from .implicit_two_phase_newton import TwoPhaseNewton, _interleave
from .implicit_two_phase_predictor import StepPredictor
from .implicit_two_phase_state import temperature_predicted_pressure
from .step_bounds import check_step_change, part_scale

log = logging.getLogger(__name__)

__all__ = ["ImplicitTwoPhaseNetwork", "mass_flow_faces"]

BOUNDARY_WRITES = frozenset({"boundary.mass_flux", "boundary.liquid_mass_flux", "boundary.gas_mass_flux"})
CONTACT_WRITES = frozenset({"contact_channel.mass_flux", "contact_channel.liquid_mass_flux",
                            "contact_channel.gas_mass_flux", "contact_channel.aperture"})
WRITES = EXPLICIT_WRITES | BOUNDARY_WRITES | CONTACT_WRITES


def mass_flow_faces(mesh, options) -> np.ndarray:
    """Boundary-face indices of the mass-flow faces, in the order of ``boundary_arrays``'s ``rate_*``."""
    fluid_boundary = np.flatnonzero(mesh.cell_vp[mesh.boundary_cell] >= 0)
    faces = [np.intersect1d(mesh.boundary_faces(tag), fluid_boundary)
             for tag, bc in options.boundary.items() if bc.kind == "mass_flow"]
    return np.concatenate(faces).astype(np.int64) if faces else np.zeros(0, dtype=np.int64)


class ImplicitTwoPhaseNetwork(TwoPhaseNewton, VirtualPoreNetwork):
    """Fully implicit two-phase VPN (module docstring); construction as :class:`.component.VirtualPoreNetwork`."""

    def __init__(self, options, liquid, gas, phases: str = "two_phase", read_temperature: bool = False,
                 n_particles: int | None = None, reference=None):
        if phases != "two_phase":
            raise ValueError(f"hydraulics: the implicit two-phase network needs phases = 'two_phase', got {phases!r}")
        #: Newton's predicted start (:mod:`.implicit_two_phase_predictor`); state. Set before the
        #: base class binds a mesh (which resets it).
        self._predictor = StepPredictor()
        #: whether Newton starts from the predictor (off: from the old masses' state, for comparison)
        self.use_predictor = True
        self.predictor_fallbacks = 0  #: steps whose Newton from the predictor failed and was redone
        super().__init__(options, liquid, gas, phases, read_temperature, n_particles, reference)
        self.writes = WRITES
        self.newton_iterations = 0  #: Newton iterations of all steps
        self.last_newton_iterations = 0  #: of the last step
        self.factorisations = 0  #: LU factorisations of the full Jacobian
        self.pressure_solves = 0  #: Newton updates from the pressure system
        self.krylov_solves = 0  #: full-Jacobian Newton updates by GMRES on the pressure preconditioner
        #: pressure-system updates recomputed on the upwind sides an update predicted (:meth:`_piece_update`)
        self.piece_relinearisations = 0
        self.steps = 0
        self.clipped_mass = 0.0  #: mass set to zero from residual-sized negative values [kg]
        self.pressure_factorisations = 0  #: LU factorisations of the pressure system
        self._reset_pending = False
        #: the pressure system's factorisation, reused (as GMRES preconditioner) over iterations and
        #: steps; state, since the next step's result depends on it in the last bits
        self._pressure_factor = None

    # --- geometry -------------------------------------------------------------------------------

    def _bind(self, mesh) -> None:
        super()._bind(mesh)
        self._predictor.reset()  # another network or new boundary data

    def impose(self, pressure=None, liquid_fraction=None) -> None:
        super().impose(pressure=pressure, liquid_fraction=liquid_fraction)
        self._predictor.reset()  # a state not reached by a step

    def _refresh_geometry(self) -> None:
        super()._refresh_geometry()  # the channel set (face, then contact channels) and the held half-channels
        self._i, self._j = self.channels.i, self.channels.j
        self._n_face_channels = self.channels.n_face
        self._rate_faces = mass_flow_faces(self.mesh, self.options)
        if not np.array_equal(self.mesh.cell_vp[self.mesh.boundary_cell[self._rate_faces]], self._rate_vp):
            raise RuntimeError("hydraulics: the mass-flow faces do not match boundary_arrays' rate_vp (order changed?)")

    def _pressure_pattern(self) -> PressurePattern:
        """The pressure matrix's sparsity for the current channels (rebuilt when they change)."""
        pattern = getattr(self, "_pattern", None)
        n = len(self.volume)
        if pattern is None or pattern.key != (n, self._i.tobytes(), self._j.tobytes()):
            pattern = self._pattern = PressurePattern(n, self._i, self._j, self.options.pressure_solver)
        return pattern

    def _jacobian_pattern(self) -> JacobianPattern:
        """The full Jacobian's sparsity for the current channels and faces (rebuilt when they change)."""
        pattern = getattr(self, "_jpattern", None)
        key = (len(self.volume), self._i.tobytes(), self._j.tobytes(), np.asarray(self._held_vp, np.int64).tobytes(),
               np.asarray(self._rate_vp, np.int64).tobytes())
        if pattern is None or pattern.key != key:
            pattern = self._jpattern = JacobianPattern(len(self.volume), self._i, self._j, self._held_vp, self._rate_vp)
        return pattern

    def _reset_average(self) -> None:
        c, nb = len(self._i), len(self.mesh.boundary_cell)
        self._sum_q, self._sum_p, self._sum_t = np.zeros(c), np.zeros(c), 0.0
        self._sum_bq, self._sum_bp = np.zeros(nb), np.zeros(nb)

    def max_dt(self) -> float:
        return np.inf


    def step(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"hydraulics: step must be positive, got {dt!r}")
        factor = self._pressure_factor
        try:
            self._step(dt)
        except StepFailed:
            self._pressure_factor = factor  # a refused step keeps the factorisation it started with
            raise

    def _step(self, dt: float) -> None:
        V = self.volume + dt * self.volume_rate
        if not np.all(V > 0.0):
            raise StepFailed(f"hydraulics: pore {int(np.flatnonzero(~(V > 0.0))[0])} collapses within the step of {dt:.3g} s")
        T = self.temperature
        x_old = _interleave(self.liquid_mass, self.gas_mass)
        tol = self.options.newton_tolerance
        pore_mass = np.repeat(self.liquid_mass + self.gas_mass, 2)
        shift = self._predictor.shift(dt, len(V)) if self.use_predictor else None
        start = self._starting_state(dt, V, T, x_old, state=shift is None)  # its pore state only if used
        predicted = None if shift is None else self._predicted_state(start[0], shift, V, T)
        if predicted is None and start[1] is None:
            start = (start[0], self._start_state(start[0], V, T))
        direction = self._predictor.direction(len(self._i)) if self.use_predictor else None
        try:
            st, out, flux, face_flux, iterations, up = self._newton(dt, V, T, x_old, pore_mass, predicted or start,
                                                                    direction)
        except StepFailed:
            if predicted is None and direction is None:
                raise
            self.predictor_fallbacks += 1  # the predicted start failed: from the unpredicted one
            if start[1] is None:
                start = (start[0], self._start_state(start[0], V, T))
            st, out, flux, face_flux, iterations, up = self._newton(dt, V, T, x_old, pore_mass, start)
        x_new, clipped, new_state = self._flux_form_masses(dt, V, T, x_old - dt * out, tol * pore_mass, st)
        if self.options.max_pressure_change is not None or self.options.max_fraction_change is not None:
            scale = part_scale(self.pressure, *self._parts())
            check_step_change(self.options, dt, self.pressure, new_state[0], self.liquid_fraction, new_state[1], scale)
        # commit (nothing above changed the state)
        if self._reset_pending:
            self._reset_average()
            self._reset_pending = False
        self.liquid_mass, self.gas_mass = x_new[0::2].copy(), x_new[1::2].copy()
        self.volume = V
        self.pressure, self.liquid_fraction, self.liquid_density, self.gas_density = new_state
        self._predictor.record(start[0], _interleave(st["P"], st["a"]), _interleave(self.pressure, self.liquid_fraction), dt,
                               up)
        self._accumulate("liquid", dt * flux[0], dt * face_flux[0])
        self._accumulate("gas", dt * flux[1], dt * face_flux[1])
        self._sum_t += dt
        self.time += dt
        self.clipped_mass += clipped
        self.steps += 1
        self.last_newton_iterations = iterations
        self.newton_iterations += iterations

    # --- exchange and state ---------------------------------------------------------------------

    def receive(self, fields) -> None:
        mesh = self.mesh
        rate = fields.get("cell.volume_rate")
        self.volume_rate = np.zeros(mesh.n_vp) if rate is None else np.asarray(rate, float)[mesh.fluid_cells].copy()
        if self.read_temperature and "cell.temperature" in fields:
            T = np.asarray(fields["cell.temperature"], float)[mesh.fluid_cells]
            if not np.array_equal(T, self.temperature):
                guess = temperature_predicted_pressure(self.liquid, self.gas, self.liquid_mass, self.gas_mass,
                                                       self.pressure, self.liquid_density, self.gas_density,
                                                       self.temperature, T)
                densities = (self.liquid_density, self.gas_density)
                self.temperature = T.copy()
                self._update_state(pressure_guess=guess, density_guess=densities)
        self._refresh_geometry()
        self._reset_pending = True

    def _update_state(self, pressure_guess=None, density_guess=None) -> None:
        """:meth:`.component.VirtualPoreNetwork._update_state`, the split's cubic roots found from the
        densities ``density_guess`` = (rho_q, rho_p) of a nearby state if given (the last state's,
        after a temperature change: :func:`solvers.fluids.split_two_phase`)."""
        if density_guess is None or np.shape(pressure_guess) != np.shape(self.volume):
            super()._update_state(pressure_guess)
            return
        self._cached_rates = None
        self.pressure, self.liquid_fraction, self.liquid_density, self.gas_density = split_two_phase(
            self.liquid, self.gas, self.liquid_mass, self.gas_mass, self.volume, self.temperature,
            pressure_guess=pressure_guess, density_guess=density_guess)
        if not np.all(np.isfinite(self.pressure)):
            bad = int(np.flatnonzero(~np.isfinite(self.pressure))[0])
            raise FloatingPointError(f"hydraulics: pore {bad} has a non-finite pressure")

    def phase_fluxes(self):
        """Channel (2, C) and boundary-face (2, NB) phase mass flow rates [kg/s]: averages since the
        first step after the last exchange, or those of the current state before any step."""
        if self._sum_t > 0.0:
            return (np.stack([self._sum_q, self._sum_p]) / self._sum_t,
                    np.stack([self._sum_bq, self._sum_bp]) / self._sum_t)
        st = self._pore_state(_interleave(self.pressure, self.liquid_fraction), self.volume, self.temperature)
        st["m"] = np.stack([self.liquid_mass, self.gas_mass])  # the state's own masses (mixture outflow)
        _, flux, face_flux, _, _ = self._fluxes(st, self.temperature, jacobian=False)
        return flux, face_flux

    def channel_fluxes(self):
        flux, _ = self.phase_fluxes()
        c = self._n_face_channels
        return flux[0][:c], flux[1][:c]

    def publish(self, fields) -> None:
        flux, face_flux = self.phase_fluxes()
        c = self._n_face_channels
        fields["vp.pressure"] = self.pressure
        fields["vp.liquid_fraction"] = self.liquid_fraction
        fields["vp.liquid_density"] = self.liquid_density
        fields["vp.gas_density"] = self.gas_density
        fields["channel.liquid_mass_flux"] = flux[0][:c]
        fields["channel.gas_mass_flux"] = flux[1][:c]
        fields["channel.mass_flux"] = flux[0][:c] + flux[1][:c]
        k = fields.size("contact_channel") or 0
        if len(flux[0]) - c != k:
            raise ValueError(f"hydraulics: the network has {len(flux[0]) - c} contact channels, the fields {k}")
        fields["contact_channel.liquid_mass_flux"] = flux[0][c:]
        fields["contact_channel.gas_mass_flux"] = flux[1][c:]
        fields["contact_channel.mass_flux"] = flux[0][c:] + flux[1][c:]
        fields["contact_channel.aperture"] = self._h[c:]
        fields["boundary.liquid_mass_flux"] = face_flux[0]
        fields["boundary.gas_mass_flux"] = face_flux[1]
        fields["boundary.mass_flux"] = face_flux[0] + face_flux[1]
        fields["particle.fluid_force"] = self.fluid_forces(fields.size("particle"))

    _AVERAGES = ("_sum_q", "_sum_p", "_sum_bq", "_sum_bp")

    def save_state(self) -> object:
        state = super().save_state()
        state.update({k: np.copy(getattr(self, k)) for k in self._AVERAGES})
        state.update(sum_t=self._sum_t, reset_pending=self._reset_pending)
        factor = self._pressure_factor
        state["pressure_factor"] = None if factor is None else factor.as_data()
        state.update(self._predictor.as_data())
        return state

    def restore_state(self, state) -> None:
        super().restore_state(state)
        for k in self._AVERAGES:
            setattr(self, k, np.copy(state[k]))
        self._sum_t, self._reset_pending = state["sum_t"], bool(state["reset_pending"])
        self._predictor.load(state)
        data = state.get("pressure_factor")
        current = self._pressure_factor
        if data is None or current is None or not _same_matrix(current.matrix, data):
            self._pressure_factor = PressureFactor.from_data(data)

    def on_remesh(self, remap) -> None:
        super().on_remesh(remap)
        self._reset_pending = False
        self._pressure_factor = None  # another network
        self._predictor.reset()


def _same_matrix(matrix, data) -> bool:
    """Whether the CSC ``matrix`` is the one saved as ``data`` (:meth:`PressureFactor.as_data`)."""
    return (matrix.shape[0] == int(data["n"]) and np.array_equal(matrix.indptr, data["indptr"])
            and np.array_equal(matrix.indices, data["indices"]) and np.array_equal(matrix.data, data["data"]))


