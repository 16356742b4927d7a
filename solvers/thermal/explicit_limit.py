"""The explicit stability limit and the products of a :class:`~solvers.thermal.time_scheme.TimeScheme`
(:class:`ExplicitLimitMixin`): Gershgorin's limit of its operators with and without the capacity inflow,
computed once per system from their absolute row sums in compiled passes
(:mod:`solvers.thermal.stability_kernels`), the check of a step against it, and the operators' matrices
for products, kept per system and inflow: a further sub-step of the same system costs its products.
"""

from __future__ import annotations

import numpy as np

from solvers.thermal.kept_pattern import KeptPattern, as_csr, sum_in_places
from solvers.thermal.stability_kernels import absolute_row_sums, gershgorin_limit

#: the relative margin of the bound of Gershgorin's limit with a capacity inflow (ExplicitLimitMixin.allows)
#: below the limit: the round-off of the row sums it bounds, ~1e-15 relative per addition, a million times over
INFLOW_BOUND_MARGIN = 1e-9


def gershgorin_explicit_limit(capacity, k_mat) -> float:
    """Largest forward-Euler step [s] by Gershgorin's theorem:
    :math:`\\Delta t \\le \\min_i 2 C_i / \\sum_j |K_{ij}|`. For a two-point (M-matrix) operator this
    is the classical Fourier limit :math:`\\min_i C_i / \\sum_f G_f` up to boundary terms; with
    advection it includes the Courant limit :math:`C_i / (\\dot m c_p)`."""
    if k_mat.shape[0] == 0:
        return np.inf
    row = np.asarray(abs(k_mat).sum(axis=1)).ravel()
    with np.errstate(divide="ignore"):
        limits = np.where(row > 0, 2.0 * capacity / np.where(row > 0, row, 1.0), np.inf)
    return float(limits.min())


class ExplicitLimitMixin:
    """Gershgorin's limit and the products of a time scheme (its ``scheme``, ``theta``, ``capacity``,
    ``_inflow``, ``_base_limiter``, ``_values``, ``_current``, kept patterns and ``_limits``, ``_rows``,
    ``_products``, which ``set_system`` empties and ``set_inflow`` empties but for those without the inflow)."""

    @property
    def inflow(self):
        """The capacity inflow d (M,) [W/K] of the step's operator (:meth:`set_inflow`), or None."""
        return self._inflow

    def explicit_limit(self, capacity=None, inflow=None) -> float:
        """Stability limit [s]: Gershgorin's for theta < 1/2 (of both operators with a limiter), inf otherwise;
        of the step's operators as they are (with the capacity inflow once one is set, :meth:`set_inflow`), or
        (``inflow`` False) of the system's without it. Computed once per system and inflow from the operators'
        absolute row sums, which are kept: ``capacity`` (M,) [J/K], other heat capacities than the system's
        (a moved mesh's) with the same operators, costs one pass over them."""
        if self.scheme == "tr_bdf2" or self.theta >= 0.5:
            return np.inf
        with_inflow = self._inflow is not None and inflow is not False
        if capacity is not None:
            return self._gershgorin(np.asarray(capacity, dtype=np.float64), with_inflow)
        if with_inflow not in self._limits:
            self._limits[with_inflow] = self._gershgorin(self.capacity, with_inflow)
        return self._limits[with_inflow]

    def allows(self, dt: float, slack: float = 1e-12) -> bool:
        """Whether a step of ``dt`` [s] is within :meth:`explicit_limit` (of the step's operators as they are)
        times ``1 + slack``. With a capacity inflow d the answer is first sought from the bound
        :math:`\\sum_j |K'_{ij}| \\le \\sum_j |K_{ij}| + |d_i|` (:math:`K' = K - \\mathrm{diag}(d)`, the rows
        without the inflow kept per system), below the limit by construction (with a margin for the
        round-off of the sums, :data:`INFLOW_BOUND_MARGIN`): a step within it is allowed without the
        operator's own row sums (a further pass over its entries), which are taken only above it."""
        if self.scheme == "tr_bdf2" or self.theta >= 0.5:
            return True
        if self._inflow is not None and True not in self._limits:
            if "bound" not in self._limits:
                extra = np.abs(np.asarray(self._inflow, dtype=np.float64))
                bound = gershgorin_limit(self.capacity, self._absolute_rows("high", False) + extra)
                if self._base_limiter is not None:
                    bound = min(bound, gershgorin_limit(self.capacity, self._absolute_rows("low", False) + extra))
                self._limits["bound"] = bound * (1.0 - INFLOW_BOUND_MARGIN) / (1.0 - 2.0 * self.theta)
            if dt <= self._limits["bound"]:
                return True
        return not dt > self.explicit_limit() * (1.0 + slack)

    def _gershgorin(self, capacity, with_inflow: bool) -> float:
        """:func:`gershgorin_explicit_limit` of the operator (and the low-order one) at ``capacity``, in
        compiled passes (:mod:`solvers.thermal.stability_kernels`: the same value bit for bit)."""
        limit = gershgorin_limit(capacity, self._absolute_rows("high", with_inflow))
        if self._base_limiter is not None:
            limit = min(limit, gershgorin_limit(capacity, self._absolute_rows("low", with_inflow)))
        return limit / (1.0 - 2.0 * self.theta)

    def _absolute_rows(self, which: str, with_inflow: bool) -> np.ndarray:
        """:math:`\\sum_j |K_{ij}|` (M,) of the ``which`` operator ("high": K, "low": the limiter's two-point
        one), with the capacity inflow or without, over the matrix where it is made, else over its kept
        pattern's values without their exact zeros (the entries of the matrix they make: scipy's
        ``abs(K).sum(axis=1)`` of that matrix, bit for bit). Those without the inflow are kept per system."""
        key = (which, with_inflow)
        rows = self._rows.get(key)
        if rows is not None:
            return rows
        if which == "high":
            values = self._values["high"] if with_inflow else None
            if values is None and self._base_k_value is not None:
                rows = absolute_row_sums(self._base_k_value.indptr, self._base_k_value.data)
            else:
                pattern = self._pattern(self._current["high"] if with_inflow else "k")
                rows = absolute_row_sums(pattern.indptr, pattern.values if values is None else values, True)
        elif with_inflow and isinstance(self._low_value[0], KeptPattern):
            rows = absolute_row_sums(self._low_value[0].indptr, self._low_value[1], True)
        elif with_inflow or self._base_low_value is not None or self._base_limiter.advection is None:
            m = as_csr(self._low[0] if with_inflow else self._base_low[0])
            rows = absolute_row_sums(m.indptr, m.data)
        else:  # the two-point operator plus the advection, summed in their union's kept pattern (scipy's sum)
            low = self._pattern("low_sum")
            values = sum_in_places(len(low.indices), low.plain_places, low.plain_values, low.advection_places,
                                   low.advection.values)
            rows = absolute_row_sums(low.indptr, values, True)
        self._rows[key] = rows
        return rows

    def _product(self, which: str):
        """The ``which`` operator ("high", "low") for products: :attr:`k_mat` or the low-order matrix with
        their kept patterns' exact zeros kept as stored entries (the same products bit for bit, without the
        pass that drops them), made once per system and capacity inflow."""
        m = self._products.get(which)
        if m is None:
            if which == "high":
                values = self._values["high"]
                if self._k_mat is not None or (values is None and self._base_k_value is not None):
                    m = self.k_mat
                else:
                    pattern = self._pattern(self._current["high"])
                    m = pattern.matrix(pattern.values if values is None else values, zeros=True)
            else:
                low = self._low_value
                m = low[0].matrix(low[1], zeros=True) if low is not None and isinstance(low[0], KeptPattern) else self._low[0]
            self._products[which] = m
        return m
