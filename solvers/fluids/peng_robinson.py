r"""Peng–Robinson (1976) equation of state with Péneloux volume translation, vectorised.

Equation of state (molar volume v_e [m^3/mol] of the untranslated EOS):

.. math::

    P = \frac{R T}{v_e - b} - \frac{a \alpha(T)}{v_e^2 + 2 b v_e - b^2},\qquad
    a = \Omega_a \frac{R^2 T_c^2}{P_c},\quad b = \Omega_b \frac{R T_c}{P_c},

    \alpha = \left[1 + \kappa (1 - \sqrt{T/T_c})\right]^2,\quad
    \kappa = 0.37464 + 1.54226\,\omega - 0.26992\,\omega^2,

with :math:`\Omega_a = 0.45723552892...`, :math:`\Omega_b = 0.07779607390...` (the exact roots of
the critical conditions, which Peng & Robinson rounded to 0.45724 and 0.07780; thermo uses the
exact ones and so do we). In compressibility form, with A = a alpha P / (R T)^2 and B = b P / (R T),

.. math:: Z^3 - (1 - B) Z^2 + (A - 3B^2 - 2B) Z - (A B - B^2 - B^3) = 0 .

The cubic is solved in closed form for every point (a numba loop in ``cubic_roots``; Cardano
when one real root, the trigonometric form when three), each candidate root polished by two
Newton steps, and when three real roots exist the one with the lowest Gibbs energy is taken
(the smallest reduced residual Gibbs energy ln phi, below), so liquid, vapour and supercritical
states all get the right root:

.. math:: \ln\varphi = Z - 1 - \ln(Z - B) - \frac{A}{2\sqrt2 B}
          \ln\frac{Z + (1+\sqrt2) B}{Z + (1-\sqrt2) B}.

Péneloux translation: the corrected molar volume is v = v_e − c (the paper's
"V_corr = V_a + s" with s = −c; c > 0 for water shrinks the liquid volume). The shift is a
constant, so it moves ln phi of every root of a pure fluid by the same c P / (R T) and does not
change the root choice.
Two correlations for c are in use, with the Rackett compressibility estimated from omega,
Z_RA = 0.29056 − 0.08775 omega:

- SRK form (Péneloux, Rauzy & Fréze 1982): c = 0.40768 (0.29441 − Z_RA) R Tc / Pc
- PR form (the correlation refitted to PR): c = 0.50033 (0.25969 − Z_RA) R Tc / Pc

Which one the paper used — measured (CoolProp 8 as reference, tests/solvers/fluids). Water vs
IAPWS-95 at 293.15–323.15 K and 0.1–10 MPa, relative density error
(rho_PR − rho_IAPWS) / rho_IAPWS:

==========  =====================  ==================================================
shift       c [m^3/mol]            water error, 293.15–323.15 K, 0.1–10 MPa
==========  =====================  ==================================================
SRK form    +3.386e-6              −0.14 % … +1.54 %  (max at 293.15 K, 0.1 MPa)
PR form     −8.0e-8                −16.1 % … −15.0 %
none        0                      −15.8 % … −14.7 %
==========  =====================  ==================================================

Only the SRK form reproduces the paper's "slightly overestimated, less than 1.3 %" (its maximum
overestimate is 1.54 % at 293.15 K, 1.44 % at 295 K, 1.27 % at 298.15 K, 0.77 % at 308.15 K;
the paper's densities 1000.02–1014.28 kg/m^3 fit SRK-form values, 1013.6–1015.0 kg/m^3 at
293.15 K and 0.1–10 MPa; unshifted PR gives ~852). The PR form
barely shifts water because omega-based Z_RA = 0.2603 is close to 0.25969 (water's true Z_RA is
0.2338). So water defaults to ``peneloux="srk"``; over its whole liquid range 273.16–373.15 K,
0.1–70 MPa it stays within −2.9 % … +2.9 % of IAPWS-95.

For air the SRK form makes PR worse (c = +8.1e-7 m^3/mol; error +0.02 % … +14.1 % vs Lemmon et
al. 2000 over 250–400 K, 0.1–70 MPa, max at 250 K, 70 MPa) and the PR form better
(c = −4.07e-6 m^3/mol; −0.78 % … +2.34 %; unshifted PR: +0.01 % … +12.0 %), so air defaults
to ``peneloux="pr"``. Both are a field of ``PengRobinsonConstants`` and can be overridden.

Units: P [Pa], T [K], rho [kg/m^3], molar volumes [m^3/mol], R [J/(mol K)].
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .cubic_roots import (GAS_CONSTANT, OMEGA_A, OMEGA_B, compressibility_kernel,
                          density_kernel, dpressure_ddensity_kernel, near_density_kernel)
from .model import TransportDelegation, make_transport

__all__ = [
    "GAS_CONSTANT",
    "PengRobinsonConstants",
    "PENG_ROBINSON_CONSTANTS",
    "PengRobinsonFluid",
    "rackett_compressibility",
    "peneloux_shift_srk_form",
    "peneloux_shift_pr_form",
    "peng_robinson_attraction_covolume",
    "peng_robinson_pressure_from_molar_volume",
    "peng_robinson_compressibility",
    "peng_robinson_density",
    "peng_robinson_density_near",
    "peng_robinson_pressure",
    "peng_robinson_dpressure_ddensity",
]


@dataclass(frozen=True, kw_only=True)
class PengRobinsonConstants:
    """Pure-fluid constants of the Peng–Robinson EOS.

    Attributes
    ----------
    critical_temperature : float
        Tc [K].
    critical_pressure : float
        Pc [Pa].
    acentric_factor : float
        omega [-].
    molar_mass : float
        M [kg/mol].
    volume_shift : float or None
        Péneloux shift c [m^3/mol] subtracted from the PR molar volume; None takes it from the
        correlation named by ``peneloux`` ("srk", "pr" or "none").
    peneloux : str
        Which correlation gives the shift when ``volume_shift`` is None.
    """

    critical_temperature: float
    critical_pressure: float
    acentric_factor: float
    molar_mass: float
    volume_shift: float | None = None
    peneloux: str = "srk"

    def __post_init__(self):
        for key in ("critical_temperature", "critical_pressure", "molar_mass"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{key} must be positive and finite, got {value!r}")
        if self.peneloux not in ("srk", "pr", "none"):
            raise ValueError(f"peneloux must be 'srk', 'pr' or 'none', got {self.peneloux!r}")

    @property
    def shift(self) -> float:
        """The Péneloux shift c [m^3/mol] in use."""
        if self.volume_shift is not None:
            return float(self.volume_shift)
        args = (self.critical_temperature, self.critical_pressure, self.acentric_factor)
        if self.peneloux == "srk":
            return peneloux_shift_srk_form(*args)
        if self.peneloux == "pr":
            return peneloux_shift_pr_form(*args)
        return 0.0


#: Built-in constants. Water: IAPWS-95 critical point (Wagner & Pruss 2002), omega from the
#: IAPWS-95 saturation pressure at Tr = 0.7 (CoolProp: 0.34429). Air: pseudo-pure air of
#: Lemmon et al. (2000) as tabulated by CoolProp (its maxcondentherm/critical point 132.5306 K,
#: 3.786 MPa, omega 0.0335, M 28.96546 g/mol). Péneloux forms per fluid: see the module docstring.
PENG_ROBINSON_CONSTANTS = {
    "water": PengRobinsonConstants(critical_temperature=647.096, critical_pressure=22.064e6,
                                   acentric_factor=0.3443, molar_mass=0.018015268),
    "air": PengRobinsonConstants(critical_temperature=132.5306, critical_pressure=3.786e6,
                                 acentric_factor=0.0335, molar_mass=0.02896546, peneloux="pr"),
}


def rackett_compressibility(acentric_factor):
    """Rackett compressibility estimated from omega: Z_RA = 0.29056 − 0.08775 omega [-]."""
    return 0.29056 - 0.08775 * np.asarray(acentric_factor, float)


def peneloux_shift_srk_form(critical_temperature, critical_pressure, acentric_factor):
    """Péneloux shift, SRK form: c = 0.40768 (0.29441 − Z_RA) R Tc / Pc [m^3/mol]."""
    z_ra = rackett_compressibility(acentric_factor)
    return float(0.40768 * (0.29441 - z_ra) * GAS_CONSTANT * critical_temperature
                 / critical_pressure)


def peneloux_shift_pr_form(critical_temperature, critical_pressure, acentric_factor):
    """Péneloux shift, PR form: c = 0.50033 (0.25969 − Z_RA) R Tc / Pc [m^3/mol]."""
    z_ra = rackett_compressibility(acentric_factor)
    return float(0.50033 * (0.25969 - z_ra) * GAS_CONSTANT * critical_temperature
                 / critical_pressure)


def peng_robinson_attraction_covolume(T, critical_temperature, critical_pressure,
                                      acentric_factor):
    """a alpha(T) [Pa m^6/mol^2] and b [m^3/mol] of PR (1976), formulas in the module docstring."""
    Tc, Pc, omega = critical_temperature, critical_pressure, acentric_factor
    kappa = 0.37464 + 1.54226 * omega - 0.26992 * omega * omega
    a = OMEGA_A * (GAS_CONSTANT * Tc) ** 2 / Pc
    b = OMEGA_B * GAS_CONSTANT * Tc / Pc
    root_alpha = 1.0 + kappa * (1.0 - np.sqrt(np.asarray(T, float) / Tc))
    return a * root_alpha * root_alpha, b


def peng_robinson_pressure_from_molar_volume(molar_volume, T, a_alpha, b):
    """P = R T / (v − b) − a alpha / (v^2 + 2 b v − b^2) [Pa], v the untranslated volume.

    Volumes v <= b (beyond the co-volume) give NaN.
    """
    v = np.asarray(molar_volume, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        P = GAS_CONSTANT * T / (v - b) - a_alpha / (v * (v + b) + b * (v - b))
    return np.where(v > b, P, np.nan)


_ROOT_CODES = {"stable": 0, "liquid": 1, "vapour": 2}


def peng_robinson_compressibility(A, B, root="stable"):
    """Compressibility factor Z [-] solving the PR cubic for arrays A, B (closed form).

    Cardano's formula where the discriminant (q/2)^2 + (p/3)^3 of the depressed cubic is
    positive (one real root), else the trigonometric form t_k = 2 sqrt(-p/3) cos((phi - 2 pi k)/3);
    each root polished by two Newton steps. ``root``: "stable" picks the lowest-Gibbs-energy
    root (smallest ln phi) when three real roots exist; "liquid" the smallest root above B,
    "vapour" the largest. Where the cubic has one real root all choices return it. The loop
    over points is a numba kernel (compiled on first call, cached on disk).
    """
    if root not in _ROOT_CODES:
        raise ValueError(f"root must be 'stable', 'liquid' or 'vapour', got {root!r}")
    A, B = np.broadcast_arrays(np.asarray(A, float), np.asarray(B, float))
    shape = A.shape
    A = np.ascontiguousarray(A).ravel()
    B = np.ascontiguousarray(B).ravel()
    Z = np.empty_like(A)
    compressibility_kernel(A, B, _ROOT_CODES[root], Z)
    return Z.reshape(shape)


def peng_robinson_density(P, T, constants: PengRobinsonConstants, root="stable"):
    """Density rho = M / (Z R T / P − c) [kg/m^3] at P [Pa], T [K] (root choice as above).

    One fused numba loop: a alpha(T), b, A, B, Z (``peng_robinson_compressibility``), rho.
    """
    if root not in _ROOT_CODES:
        raise ValueError(f"root must be 'stable', 'liquid' or 'vapour', got {root!r}")
    P, T = np.broadcast_arrays(np.asarray(P, float), np.asarray(T, float))
    shape = P.shape
    rho = np.empty(P.size)
    c = constants
    density_kernel(np.ascontiguousarray(P).ravel(), np.ascontiguousarray(T).ravel(),
                   c.critical_temperature, c.critical_pressure, c.acentric_factor,
                   c.molar_mass, c.shift, _ROOT_CODES[root], rho)
    return rho.reshape(shape)


def peng_robinson_density_near(P, T, guess, constants: PengRobinsonConstants, root="stable"):
    """:func:`peng_robinson_density` with the cubic's root found by Newton from the molar volume of
    the density ``guess`` [kg/m^3] (e.g. the last step's, at nearby P and T), checked to be the root
    the closed form chooses, else the closed form (:func:`.cubic_roots.near_compressibility`): the
    same density to a few ulps at ~1/3 of the cost when the guess is near. NaN guesses: the closed
    form."""
    if root not in _ROOT_CODES:
        raise ValueError(f"root must be 'stable', 'liquid' or 'vapour', got {root!r}")
    P, T, guess = np.broadcast_arrays(np.asarray(P, float), np.asarray(T, float), np.asarray(guess, float))
    shape = P.shape
    rho = np.empty(P.size)
    c = constants
    near_density_kernel(np.ascontiguousarray(P).ravel(), np.ascontiguousarray(T).ravel(),
                        np.ascontiguousarray(guess).ravel(), c.critical_temperature, c.critical_pressure,
                        c.acentric_factor, c.molar_mass, c.shift, _ROOT_CODES[root], rho)
    return rho.reshape(shape)


def peng_robinson_pressure(rho, T, constants: PengRobinsonConstants):
    """Pressure explicit in density: v_e = M / rho + c, then the PR pressure [Pa].

    NaN for densities at or above the co-volume limit M / (b − c).
    """
    a_alpha, b = peng_robinson_attraction_covolume(
        T, constants.critical_temperature, constants.critical_pressure,
        constants.acentric_factor)
    v = constants.molar_mass / np.asarray(rho, float) + constants.shift
    return peng_robinson_pressure_from_molar_volume(v, np.asarray(T, float), a_alpha, b)


def peng_robinson_dpressure_ddensity(rho, T, constants: PengRobinsonConstants):
    """(dP/drho)_T = (M/rho^2) [R T/(v−b)^2 − 2 a alpha (v+b)/(v^2+2bv−b^2)^2] [Pa m^3/kg].

    v = M / rho + c; NaN at or beyond the co-volume (v <= b). A numba loop.
    """
    rho, T = np.broadcast_arrays(np.asarray(rho, float), np.asarray(T, float))
    shape = rho.shape
    out = np.empty(rho.size)
    c = constants
    dpressure_ddensity_kernel(np.ascontiguousarray(rho).ravel(),
                              np.ascontiguousarray(T).ravel(), c.critical_temperature,
                              c.critical_pressure, c.acentric_factor, c.molar_mass, c.shift, out)
    return out.reshape(shape)


@dataclass(frozen=True)
class PengRobinsonFluid(TransportDelegation):
    """A pure fluid described by PR + Péneloux; see the module docstring for the formulas.

    ``root`` = "stable" (lowest Gibbs energy), "liquid" or "vapour" selects the cubic root of
    ``density`` where three real roots exist; ``pressure`` is explicit and root-free.
    """

    fluid: str
    constants: PengRobinsonConstants
    root: str = "stable"
    transport: object = field(default=None)
    name: str = "peng_robinson"

    def __post_init__(self):
        if self.transport is None:
            object.__setattr__(self, "transport", make_transport(self.fluid))
        if self.root not in ("stable", "liquid", "vapour"):
            raise ValueError(f"root must be 'stable', 'liquid' or 'vapour', got {self.root!r}")

    @classmethod
    def for_fluid(cls, fluid: str, *, root="stable", transport="constant", **constants):
        """Built-in constants of ``fluid``, any PengRobinsonConstants field overridden."""
        base = replace(PENG_ROBINSON_CONSTANTS[fluid], **constants)
        return cls(fluid, base, root, make_transport(fluid, transport))

    def density(self, P, T) -> np.ndarray:
        """rho [kg/m^3] at P [Pa], T [K]."""
        return peng_robinson_density(P, T, self.constants, self.root)

    def density_near(self, P, T, guess) -> np.ndarray:
        """rho [kg/m^3] at P [Pa], T [K], the cubic solved from the density ``guess`` [kg/m^3] of a
        nearby state (:func:`peng_robinson_density_near`; the same values as :meth:`density`)."""
        return peng_robinson_density_near(P, T, guess, self.constants, self.root)

    def pressure(self, rho, T) -> np.ndarray:
        """P [Pa] at rho [kg/m^3], T [K]."""
        return peng_robinson_pressure(rho, T, self.constants)

    def dpressure_ddensity(self, rho, T) -> np.ndarray:
        """(dP/drho)_T [Pa m^3/kg] at rho [kg/m^3], T [K]."""
        return peng_robinson_dpressure_ddensity(rho, T, self.constants)
