r"""Mass per phase and energy balances of a whole coupled run, from the components' states.

A :class:`BalanceMonitor` is attached to a built coupler before the run (``execute(...,
progress=monitor.on_step)``); it books every macro step and every thermal sub-step, and
:meth:`BalanceMonitor.result` gives both balances.

**Mass per phase k (liquid, gas) of the whole pore network** [kg]:

.. math:: M_k(t) - M_k(0) = -\sum_n \Delta t_n \sum_{j} \dot m_{k,j}^n

with :math:`M_k = \sum_i m_{k,i}` the pore masses of the hydraulics state and :math:`\dot m_{k,j}^n`
the ``boundary.<k>_mass_flux`` of face j published for macro step n (its mean over the step's
sub-steps, positive out of the specimen) [kg/s].

**Energy of the whole specimen** [J], from 0 K, :math:`E = \sum_c C_c T_c` with
:math:`C_c = \rho_c c_{p,c} V_c` the heat capacity of cell c with the pore water it holds then:

.. math:: E(t) - E(0) = \sum_n \Delta t_n \,\big(Q^n_{cond} + H^n_{in} - H^n_{out}\big)

- :math:`Q_{cond}` [W]: conduction into the specimen through its boundary faces, the thermal
  scheme's own face fluxes (two-point plus the non-orthogonal correction at the held faces;
  heat flux q A on flux faces) at the states of the step the scheme publishes
  (``TimeScheme.last_step``: backward Euler the step's end state, Crank-Nicolson the mean of start
  and end, TR-BDF2 its three states; with the monotone limiter those of the high-order step, since
  its repair moves heat through interior faces only; when flux-corrected transport takes the step,
  whose temperatures are the low-order step's plus limited face fluxes, those of the two-point step
  less the heat its limited fluxes take out through the held faces, ``last_step["limited_out"]``);
- :math:`H_{in} = \sum_{j:\dot m_j<0} |\dot m_j| c_p T_{f,j}` the enthalpy of the water entering
  through held faces, :math:`H_{out} = \sum_{j:\dot m_j>0} \dot m_j c_p T_c` that of the water
  leaving at its cell's temperature [W] (the boundary mass fluxes the thermal step used); after
  flux-corrected transport :math:`H_{out}` also holds the net outflow of its limited advection share
  (the boundary columns of the advection operator in the flux form).

Each step's stored change is E after it minus E after the previous step (E(0): that of the first
step's start). The thermal step's conservative form (:mod:`solvers.thermal.time_scheme`) goes from
the capacities its temperatures are at (the pore water of the previous step's end) to those of the
water the network holds at its end, and makes :math:`\sum_c C^{n+1}_c T^{n+1}_c - \sum_c C^n_c T^n_c`
equal the boundary terms above to the round-off of the linear solves, the heat of the mass the
network moved into each pore included. The residual is split into two parts: ``step``,
:math:`\sum_c (C^{n+1}_c T^{n+1}_c - C^n_c T^n_c) - \Delta t \sum_k w_k \mathbf 1^T (s - K' v_k)`
with the operator of the step (round-off; checks the fluxes booked above are the scheme's), and
``outside_steps``, the change of E between the end of one step and the start of the next
(:math:`\sum_c (C^{n+1}_c - C^n_c) T^n_c` for a step in the temperature form, which starts from the
new capacities; zero for the conservative one). Steps taken by flux-corrected transport are counted
in ``limited_steps``; their boundary heat is the one their temperatures imply, as above (booking the
high-order step's instead left 2.6e-6 relative on the shrunk §4 bar with advection and held ends,
tests/solvers/thermal/test_advected_limiter_fallback.py; 4.7e-13 now).

**A source of the model, booked beside the boundary** (``Balance.sources``): with
``thermal.advection = false`` and the pore water from the network, thermal's capacities follow the
network's masses but the mass it moves carries no heat (the temperature form keeps each pore's
temperature), so :math:`E` changes by ``unadvected_mass``
:math:`= \sum_n \sum_i \sum_k c_{p,k} (m^{n}_{k,i} - m^{n-1}_{k,i}) T^n_i`, booked from the network's
pore masses at each thermal step and the temperatures the step starts from. It is that exactly with
``heat_capacity_average = "mass"``, for which a pore's capacity is :math:`\sum_k c_{p,k} m_{k,i}`
(measured 1e-14 relative); with ``"volume"`` the capacity also changes at fixed mass as the liquid
fraction does (not booked: it shows in ``outside_steps``). Not booked in the conservative form (advection
on: the moved heat is advected) nor across a remesh (the first pore state after it keeps the fluid's
heat as a whole). ``Balance.residual`` is the stored change minus the boundary terms and the sources.

**A moving, remeshed, two-phase run** (the §4 scene, tests/scenarios/test_thermal_contraction_balance.py,
8 x 8 x 16 mm, 10 ms, thermal advection off and on, each with held and flux ends; the figures here are
advection off's, the test file's are both): a move of the mesh keeps each sphere's heat and each pore's
fluid heat (:mod:`solvers.thermal.move`), so it adds round-off to ``outside_steps`` (per step
:math:`|outside - unadvected| \le 2.3\cdot10^{-13}` J); the whole balance closes to 5.7e-12 (held ends,
stored change -9.99 J, source -2.75e-3 J) and 3.6e-13 relative (flux ends, -0.119 J, source -1.10e-5 J).
With ``thermal.advection = true`` the source is zero and the held-end run closes to 5.7e-12. With a
remesh at every bond break (``mesh.remesh.on_bond_break = true``; on this version 11 remeshes in the
11 steps of 10 ms, 4 of the steps taken by flux-corrected transport) the held-end run closes to
2.5e-14 relative (stored -10.94 J; part ``step`` -1.9e-13 J, ``outside_steps`` 4.5e-13 J): through each
remesh ~1e-13 J (:mod:`solvers.thermal.remesh`). (An earlier version, 41 remeshes among refused and
halved steps, closed to 1.1e-5 only: -6.1e-5 J of it a limited step's boundary heat booked from the
high-order step, and -8.3e-5 J in ``outside_steps`` from a few of those steps, not located and not
seen in this run.)

E(0) is booked with the pore water thermal's initial temperatures are at; part
``initial_exchange`` is the energy by which it misses the water the network holds after the
initial exchange (zero when the network is initialised at thermal's initial temperatures, see
:func:`couplers.base.initialisation_order`).

Only the finite-volume thermal backend is booked (the finite-element one's unknowns are nodes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PHASES = ("liquid", "gas")


@dataclass
class Balance:
    """One balance: stored change, what crossed the boundary, their difference and its relative size."""

    stored: float  #: change of the stored amount [kg or J]
    boundary: float  #: integral of the boundary terms [kg or J]
    #: the size the residual is measured against: max(|stored|, sum of |terms| and |sources|), or for a
    #: closed network's mass (nothing crossed its boundary) the mass it held at the start [kg or J]
    scale: float
    parts: dict = field(default_factory=dict)  #: named parts of the residual [kg or J]
    #: named sources of the model (stored without crossing the boundary), booked beside it [kg or J]
    sources: dict = field(default_factory=dict)

    @property
    def residual(self) -> float:
        return self.stored - self.boundary - sum(self.sources.values())

    @property
    def relative(self) -> float:
        return abs(self.residual) / self.scale if self.scale > 0 else 0.0

    def line(self, name: str) -> str:
        parts = "".join(f", {k} {v:.3e}" for k, v in self.parts.items())
        sources = "".join(f", source {k} {v:.6e}" for k, v in self.sources.items())
        return (f"{name}: stored change {self.stored:.6e}, through the boundary {self.boundary:.6e}{sources}, "
                f"residual {self.residual:.3e} ({self.relative:.2e} relative{parts})")


def _by_name(coupler, name):
    return next((c for c in coupler.components if c.name == name), None)


def _network_mass(hydraulics):
    """Total pore mass per phase [kg] of a hydraulics component's state (0 for an absent phase)."""
    return {k: float(np.sum(getattr(hydraulics, f"{k}_mass", None) if getattr(hydraulics, f"{k}_mass", None) is not None
                            else 0.0)) for k in PHASES}


class BalanceMonitor:
    """Books mass and energy over a coupled run (module docstring); attach before the run starts."""

    def __init__(self, coupler):
        self.coupler = coupler
        self.hydraulics = _by_name(coupler, "hydraulics")
        self.thermal = _by_name(coupler, "thermal")
        self._mass0 = None
        self.mass_out = {k: 0.0 for k in PHASES}  # integral of the boundary outflow [kg]
        self.mass_abs = {k: 0.0 for k in PHASES}
        self._pending = []  # thermal sub-steps of the macro step under way (dropped on a rollback)
        self.energy = {"stored": 0.0, "conduction": 0.0, "enthalpy_in": 0.0, "enthalpy_out": 0.0,
                       "step": 0.0, "outside_steps": 0.0, "abs": 0.0, "initial_exchange": 0.0,
                       "unadvected_mass": 0.0}
        self._energy = None  # E = sum C T after the last step booked [J] (None: before the first)
        # (mesh, liquid and gas mass per pore) the last step booked was taken with (the unadvected mass)
        self._pore_masses = None
        self.limited_steps = 0  #: thermal steps taken by flux-corrected transport (their boundary heat: the limited one)
        self._parts_key = None
        if self.thermal is not None:
            self._wrap_thermal()

    # --- thermal sub-steps -----------------------------------------------------------------

    def _wrap_thermal(self):
        comp = self.thermal
        if getattr(comp, "backend", "") != "fvm":
            raise ValueError(f"energy balance: thermal.backend = {comp.backend!r}; only 'fvm' is booked")
        step, restore = comp.step, comp.restore_state

        def booked_step(dt):
            step(dt)
            self._pending.append(self._book(dt))

        def booked_restore(state):
            self._pending.clear()
            restore(state)

        comp.step, comp.restore_state = booked_step, booked_restore

    def _conduction_parts(self):
        from solvers.thermal.finite_volume_operator import boundary_face_conditions, conduction_parts

        comp = self.thermal
        # the conduction operator depends on the mesh, its node positions and the cell conductivities
        key = (id(comp.mesh), comp.mesh.nodes.tobytes(), comp.lam.tobytes())
        if key != self._parts_key:
            kind, value = boundary_face_conditions(comp.mesh, comp.options.boundary)
            self._parts = (conduction_parts(comp.mesh, comp.lam, kind, value, comp.options.nonorthogonal_correction),
                           np.where(kind == 1, value, np.nan))
            self._parts_key = key
        return self._parts

    def _conduction_in(self, parts, v, corrected: bool) -> float:
        """Heat entering through the boundary faces [W] at temperatures v (the scheme's face fluxes,
        ``corrected``: with the non-orthogonal correction)."""
        out = parts.boundary_conductance * (parts.select @ v - parts.held)
        if corrected and parts.correction_bnd is not None:
            h_b, c_b = parts.correction_bnd
            out = out + h_b @ v + c_b
        return float(parts.flux_source.sum() - out.sum())

    def _book(self, dt) -> dict:
        comp, scheme = self.thermal, self.thermal._scheme
        last = scheme.last_step
        u, c_old, states = last["start"], last["start_capacity"], last["states"]
        x, c_new = comp.u, scheme.capacity
        parts, held = self._conduction_parts()
        q_cond = sum(w * self._conduction_in(parts, v, last["corrected"]) for w, v in states)
        k_op, s_op = scheme.step_operator(last["operator"])
        total = sum(w * float(np.sum(s_op - k_op @ v)) for w, v in states)  # 1^T (s - K' v)
        # flux-corrected transport: its limited face fluxes out through the held faces and the advection's boundary
        limited_cond, limited_adv = last["limited_out"] or (0.0, 0.0)
        q_cond -= limited_cond
        total -= limited_cond + limited_adv
        h_in = h_out = 0.0
        for phase in comp.advected_phases() if comp.advection else []:  # each phase with its own c_p
            bflux = phase.boundary
            if bflux is None or not np.any(bflux):
                continue
            cells = comp.mesh.boundary_cell
            cp = phase.specific_heat[cells]
            inflow, outflow = bflux < 0, bflux > 0
            for w, v in states:  # entering at the held temperature where there is one, else at its cell's
                t_in = np.where(np.isnan(held[inflow]), v[cells[inflow]], held[inflow])
                h_in += w * float(np.sum(-bflux[inflow] * cp[inflow] * t_in))
                h_out += w * float(np.sum(bflux[outflow] * cp[outflow] * v[cells[outflow]]))
        h_out += limited_adv  # its net outflow (in the flux form, the boundary columns of the advection operator)
        start = float(np.dot(c_old, u))  # the energy the scheme started from
        before = self._pending[-1]["energy"] if self._pending else self._energy
        before = start if before is None else before  # E(0): that of the first step's start
        energy = float(np.dot(c_new, x))
        masses = self._pending[-1]["masses"] if self._pending else self._pore_masses
        masses, unadvected = self._unadvected_mass(masses, u)
        return {"stored": energy - before, "energy": energy, "outside": start - before - unadvected,
                "closure": energy - start - dt * total, "conduction": dt * q_cond,
                "enthalpy_in": dt * h_in, "enthalpy_out": dt * h_out, "limited": last["limited_out"] is not None,
                "unadvected": unadvected, "masses": masses}

    def _unadvected_mass(self, before, u):
        r"""((mesh, liquid, gas masses per pore) of this step, the heat [J] of the mass the network moved
        since ``before`` (the masses of the step booked last) where thermal advection does not carry it).

        Thermal's capacities follow the network's water, in the temperature form each pore at its own
        temperature: mass :math:`\Delta m_{k,i}` moved into pore i (out: negative) changes
        :math:`\sum C T` by :math:`\sum_i \sum_k c_{p,k} \Delta m_{k,i} T_i` with no heat leaving the
        pore it came from (a source of the model; with ``heat_capacity_average = "mass"`` the pore's
        capacity is :math:`\sum_k c_{p,k} m_{k,i}` exactly). Zero in the conservative form (advection
        on: the moved heat is the advected one), without the network's water, and across a remesh
        (the first state after it keeps the pore fluid's heat as a whole)."""
        comp, h = self.thermal, self.hydraulics
        if (h is None or not comp.fluid_from_hydraulics or comp.conservative or comp.options.heat_capacity_average != "mass"
                or getattr(h, "liquid_mass", None) is None):
            return before, 0.0
        now = (comp.mesh, np.array(h.liquid_mass, dtype=np.float64),
               np.zeros(len(h.liquid_mass)) if getattr(h, "gas_mass", None) is None else np.array(h.gas_mass, dtype=np.float64))
        if before is None or before[0] is not comp.mesh or len(before[1]) != len(now[1]):
            return now, 0.0
        f = comp.options.fluid
        moved = f.heat_capacity * (now[1] - before[1]) + f.gas_heat_capacity * (now[2] - before[2])
        return now, float(np.dot(moved, u[comp.mesh.fluid_cells]))

    # --- macro steps -----------------------------------------------------------------------

    def _start(self):
        if self.hydraulics is not None:
            self._mass0 = _network_mass(self.hydraulics)
        if self.thermal is not None:
            self.energy["initial_exchange"] = self._settled_capacity_change()
            self._pore_masses = self._unadvected_mass(None, None)[0]

    def _settled_capacity_change(self) -> float:
        """Energy [J] by which the pore water thermal's initial temperatures are at misses the water
        the network holds after the initial exchange (it would if the network published an initial
        state at another temperature than thermal's first ones and settled at these later); E(0) is
        booked with the network's water."""
        from solvers.thermal.properties import homogenised_fluid

        comp, h = self.thermal, self.hydraulics
        stale = comp._fluid_state
        if h is None or stale is None or getattr(h, "liquid_density", None) is None:
            return 0.0
        f, opt = comp.options.fluid, comp.options
        gas = h.gas_density if getattr(h, "gas_density", None) is not None else stale[2]

        def rho_cp(fraction, rho_l, rho_g):
            rho, _, cp = homogenised_fluid(fraction, rho_l, rho_g, f.thermal_conductivity, f.gas_thermal_conductivity,
                                           f.heat_capacity, f.gas_heat_capacity, opt.heat_capacity_average)
            return rho * cp

        fluid = comp.mesh.fluid_cells
        change = (rho_cp(h.liquid_fraction, h.liquid_density, gas) - rho_cp(*stale)) * comp.mesh.volumes[fluid]
        return float(np.dot(change, comp.u[fluid]))

    def on_step(self, coupler, record) -> None:
        """The ``progress`` callback of :func:`cosim.run.execute`: books the macro step just taken."""
        if self.hydraulics is not None:
            f = coupler.fields
            for k in PHASES:
                name = f"boundary.{k}_mass_flux"
                if name in f:
                    flux = np.asarray(f[name], dtype=np.float64)
                    self.mass_out[k] += record.dt * float(flux.sum())
                    self.mass_abs[k] += record.dt * float(np.abs(flux).sum())
        e = self.energy
        for s in self._pending:
            for k in ("stored", "conduction", "enthalpy_in", "enthalpy_out"):
                e[k] += s[k]
            e["step"] += s["closure"]
            e["outside_steps"] += s["outside"]
            self._energy, self._pore_masses = s["energy"], s["masses"]
            e["unadvected_mass"] += s["unadvected"]
            e["abs"] += abs(s["conduction"]) + abs(s["enthalpy_in"]) + abs(s["enthalpy_out"]) + abs(s["unadvected"])
            self.limited_steps += s["limited"]
        self._pending.clear()

    def attach(self):
        """Call after ``coupler.initialize()`` and before the first step: the initial masses and E(0)."""
        self._start()
        return self

    def result(self) -> dict[str, Balance]:
        """``{"liquid": Balance, "gas": Balance, "energy": Balance}`` (the ones the run has)."""
        out = {}
        if self.hydraulics is not None and self._mass0 is not None:
            now = _network_mass(self.hydraulics)
            for k in PHASES:
                stored = now[k] - self._mass0[k]
                # a closed network (nothing crossed): against the mass it holds
                scale = max(abs(stored), self.mass_abs[k]) if self.mass_abs[k] > 0 else self._mass0[k]
                out[k] = Balance(stored, -self.mass_out[k], scale)
        if self.thermal is not None:
            e = self.energy
            boundary = e["conduction"] + e["enthalpy_in"] - e["enthalpy_out"]
            out["energy"] = Balance(e["stored"], boundary, max(abs(e["stored"]), e["abs"]),
                                    {k: e[k] for k in ("step", "outside_steps", "initial_exchange")},
                                    {"unadvected_mass": e["unadvected_mass"]})
        return out
