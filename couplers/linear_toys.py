"""Linear components with a known monolithic solution, for verifying coupling schemes (tests, benchmarks).

The coupled system is ``dX/dt = M X`` with ``X = [x_1; …; x_K]``, one block ``x_i`` (n values)
per component, published as one field (``FIELDS[i]``, n entities each). Component i advances
its block with the others frozen at what it last received:

- ``exact``: the exact flow of ``dx_i/dt = M_ii x_i + Σ_j M_ij x_j`` (x_j frozen), by the matrix
  exponential of the augmented matrix ``[[M_ii, b], [0, 0]]``, ``b = Σ_j M_ij x_j``;
- ``backward_euler``: ``x_i ← (I − h M_ii)⁻¹ (x_i + h b)``.

The monolithic solutions are ``X(t) = expm(M t) X(0)`` and, for backward Euler over macro steps
of Δt, ``X_{k+1} = (I − Δt M)⁻¹ X_k``: the limits the schemes are checked against.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm, lu_factor, lu_solve

from cosim.component import StepFailed
from cosim.fields import FieldStore, field_spec

#: the fields the toy components publish (all of one entity size n)
FIELDS = ("particle.temperature", "cell.temperature", "vp.pressure")


class LinearBlock:
    """Component ``i`` of ``dX/dt = M X`` (module docstring); ``max_dt`` is ``limit`` (default unlimited)."""

    def __init__(self, matrix: np.ndarray, index: int, n: int, x0: np.ndarray, method: str = "exact",
                 limit: float = math.inf, count: int | None = None):
        count = count if count is not None else matrix.shape[0] // n
        self.name = f"block{index}"
        self.field = FIELDS[index]
        self.others = [k for k in range(count) if k != index]
        self.reads = frozenset(FIELDS[k] for k in self.others)
        self.writes = frozenset({self.field})
        rows = slice(index * n, (index + 1) * n)
        self.diagonal = matrix[rows, rows]
        self.couplings = {FIELDS[k]: matrix[rows, k * n:(k + 1) * n] for k in self.others}
        self.n, self.method, self.limit = n, method, limit
        self.x = np.array(x0[rows], dtype=np.float64)
        self.b = np.zeros(n)
        self._cache = {}

    def initialize(self, mesh, fields):
        pass

    def max_dt(self):
        return self.limit

    def receive(self, fields):
        self.b = sum((m @ fields[name] for name, m in self.couplings.items()), np.zeros(self.n))

    def publish(self, fields):
        fields[self.field] = self.x

    def step(self, dt):
        if self.method == "exact":
            aug = np.zeros((self.n + 1, self.n + 1))
            aug[:self.n, :self.n] = self.diagonal * dt
            aug[:self.n, self.n] = self.b * dt
            self.x = (expm(aug) @ np.append(self.x, 1.0))[:self.n]
        else:
            key = float(dt)
            if key not in self._cache:
                self._cache = {key: lu_factor(np.eye(self.n) - dt * self.diagonal)}
            self.x = lu_solve(self._cache[key], self.x + dt * self.b)

    def save_state(self):
        return {"x": self.x.copy(), "b": self.b.copy()}

    def restore_state(self, state):
        self.x, self.b = state["x"].copy(), state["b"].copy()

    def on_remesh(self, remap):
        pass


def toy_system(n: int = 4, count: int = 2, coupling: float = 1.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A stable ``M`` (K n x K n) and ``X(0)``: diagonal blocks ``−(1 + S Sᵀ)`` (symmetric negative
    definite), off-diagonal blocks random times ``coupling``, shifted so that every eigenvalue of M
    has a negative real part."""
    rng = np.random.default_rng(seed)
    size = n * count
    m = coupling * rng.normal(size=(size, size)) / math.sqrt(n)
    for k in range(count):
        s = rng.normal(size=(n, n)) / math.sqrt(n)
        m[k * n:(k + 1) * n, k * n:(k + 1) * n] = -(np.eye(n) + s @ s.T)
    shift = max(0.0, float(np.max(np.linalg.eigvals(m).real)) + 0.5)
    m -= shift * np.eye(size)
    return m, rng.normal(size=size)


def toy_components(matrix, x0, n, count, method="exact", limit=math.inf):
    return [LinearBlock(matrix, i, n, x0, method, limit, count) for i in range(count)]


def toy_store(n: int) -> FieldStore:
    store = FieldStore()
    for name in FIELDS:
        store.set_size(field_spec(name).entity, n)
    return store


def gather(fields: FieldStore, count: int) -> np.ndarray:
    """``X`` from the published fields of the ``count`` toy components."""
    return np.concatenate([fields[FIELDS[k]] for k in range(count)])


def monolithic_exact(matrix, x0, t):
    return expm(matrix * t) @ x0


def monolithic_backward_euler(matrix, x0, dt, steps):
    lu = lu_factor(np.eye(len(x0)) - dt * matrix)
    x = np.array(x0, dtype=np.float64)
    for _ in range(steps):
        x = lu_solve(lu, x)
    return x


class Fragile:
    """dx/dt = -x exactly (x *= exp(-h)), but refuses (StepFailed, state kept) any step longer than
    ``breaks_above`` [s]: a Newton solver that does not converge on large steps (for the adaptive
    coupler's retries)."""

    name = "fragile"
    reads = frozenset()
    writes = frozenset({"cell.temperature"})

    def __init__(self, breaks_above):
        self.breaks_above, self.refusals = breaks_above, 0

    def initialize(self, mesh, fields):
        self.x = np.ones(mesh.n_cells)

    def max_dt(self):
        return math.inf

    def step(self, dt):
        if dt > self.breaks_above:
            self.refusals += 1
            raise StepFailed(f"fragile: Newton not converged on a step of {dt} s")
        self.x = self.x * math.exp(-dt)

    def receive(self, fields):
        pass

    def on_remesh(self, remap):
        pass

    def publish(self, fields):
        fields["cell.temperature"] = self.x

    def save_state(self):
        return {"x": self.x.copy()}

    def restore_state(self, state):
        self.x = state["x"].copy()
