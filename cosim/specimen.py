"""Specimens: bonded packings of spheres in a box (concrete-like, overlapping, reproducible by seed).

A :class:`Specimen` is the sphere centres and radii, the box they fill, the material index of
each sphere and the bonds between touching or overlapping spheres. :func:`random_packing` builds
one: radii drawn from a range or a distribution, centres placed at random and relaxed so that no
pair overlaps by more than ``overlap`` times the smaller radius, optionally grown until a target
porosity is reached (concrete-like packings of low porosity overlap).

Porosity is ``1 - V_union / V_box`` with the union volume computed from pairwise lens volumes
(exact where no three spheres share a point; :func:`union_volume_monte_carlo` checks it).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from cosim.sphere_volumes import (  # noqa: F401  (re-exported: part of the specimen API)
    PAIRWISE_OVERLAP_LIMIT,
    lens_volume,
    overlapping_pairs,
    sphere_volume,
    union_volume,
    union_volume_monte_carlo,
    union_volume_pairwise,
    union_volume_quasi_random,
)

log = logging.getLogger(__name__)

#: the overlap limit is met to this fraction of the smaller radius (relaxation stops there)
RELAX_TOLERANCE = 0.02


@dataclass
class Specimen:
    """A sphere packing in an axis-aligned box.

    Attributes: ``positions`` (P, 3) [m], ``radii`` (P,) [m], ``box`` (2, 3) lower and upper
    corners [m], ``bonds`` (B, 2) int index pairs with ``i < j``, ``material`` (P,) int.
    """

    positions: np.ndarray
    radii: np.ndarray
    box: np.ndarray
    bonds: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    material: np.ndarray | None = None

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.radii = np.ascontiguousarray(self.radii, dtype=np.float64)
        self.box = np.asarray(self.box, dtype=np.float64).reshape(2, 3)
        self.bonds = np.asarray(self.bonds, dtype=np.int64).reshape(-1, 2)
        n = len(self.radii)
        if self.positions.shape != (n, 3):
            raise ValueError(f"positions must have shape ({n}, 3) to match {n} radii, got {self.positions.shape}")
        if n and not np.all(self.radii > 0):
            raise ValueError(f"radii must be positive; sphere {int(np.argmin(self.radii))} has {self.radii.min()!r}")
        if not np.all(np.isfinite(self.positions)):
            raise ValueError("positions must be finite")
        if not np.all(self.box[1] > self.box[0]):
            raise ValueError(f"box upper corner {self.box[1].tolist()} must exceed lower corner {self.box[0].tolist()}")
        if self.material is None:
            self.material = np.zeros(n, dtype=np.int64)
        self.material = np.asarray(self.material, dtype=np.int64)
        if self.material.shape != (n,):
            raise ValueError(f"material must have shape ({n},), got {self.material.shape}")
        if len(self.bonds) and (self.bonds.min() < 0 or self.bonds.max() >= n):
            raise ValueError(f"bonds refer to spheres outside 0..{n - 1}")

    @property
    def n_particles(self) -> int:
        return len(self.radii)

    @property
    def box_size(self) -> np.ndarray:
        return self.box[1] - self.box[0]

    @property
    def box_volume(self) -> float:
        return float(np.prod(self.box_size))

    def union_volume(self) -> float:
        """Volume of the union of the spheres [m^3] (see :func:`union_volume`)."""
        return union_volume(self.positions, self.radii, self.box)

    def porosity(self) -> float:
        """``1 - V_union / V_box``, the union clipped to the box."""
        return 1.0 - self.union_volume() / self.box_volume

    def coordination_number(self) -> float:
        """Mean number of bonds per sphere."""
        return 2.0 * len(self.bonds) / max(self.n_particles, 1)

    def save(self, path) -> None:
        """Write the packing: ``.csv`` (x, y, z, r, material; box and bond factor in the header) or ``.h5``."""
        save_packing(self, path)


# --- generation -------------------------------------------------------------------------------


def sample_radii(n: int, radius_range=None, distribution=None, rng=None) -> np.ndarray:
    """Draw ``n`` radii [m].

    ``radius_range=(rmin, rmax)``: uniform in radius. ``distribution``: a grading curve as a pair
    of arrays ``(radii, cumulative_volume_fraction)`` (a sieve curve by volume, rising from 0 to 1),
    sampled by number so that the volume fractions follow the curve.
    """
    rng = rng or np.random.default_rng()
    if distribution is not None:
        r_curve, f_curve = (np.asarray(a, dtype=np.float64) for a in distribution)
        if np.any(np.diff(r_curve) <= 0) or np.any(np.diff(f_curve) < 0) or f_curve[0] != 0 or f_curve[-1] != 1:
            raise ValueError("distribution must be increasing radii with a cumulative volume fraction from 0 to 1")
        # volume fraction per bin -> number weight per bin ~ fraction / r_mid^3
        mids = 0.5 * (r_curve[1:] + r_curve[:-1])
        weights = np.diff(f_curve) / mids**3
        weights /= weights.sum()
        bins = rng.choice(len(mids), size=n, p=weights)
        return r_curve[bins] + rng.random(n) * (r_curve[bins + 1] - r_curve[bins])
    if radius_range is None:
        raise ValueError("give radius_range=(rmin, rmax) or a distribution")
    rmin, rmax = (float(x) for x in radius_range)
    if not 0 < rmin <= rmax:
        raise ValueError(f"radius_range must satisfy 0 < rmin <= rmax, got {radius_range}")
    return rmin + rng.random(n) * (rmax - rmin)


def _relax(x, r, lo, hi, max_overlap, iterations, tolerance=RELAX_TOLERANCE, cut=False):
    """Push overlapping pairs apart until no overlap exceeds ``max_overlap * min(ri, rj)``.

    Each iteration moves both spheres of every offending pair apart along their centre line by
    half the excess (the smaller sphere more), then clips the centres so the spheres stay in the
    box. Candidate pairs come from a Verlet list (cKDTree with a skin), rebuilt when a sphere has
    moved more than half the skin. Returns the largest remaining excess as a fraction of the
    smaller radius; stops once it is below ``tolerance``.
    """
    n = len(r)
    inset = 0.0 if cut else r[:, None]  # cut: centres in the box; else whole spheres in the box
    np.clip(x, lo + inset, hi - inset, out=x)  # grown spheres must stay in the box too
    skin = 0.2 * float(np.min(r))
    ref = None
    worst = np.inf
    for _ in range(iterations):
        if ref is None or np.max(np.sum((x - ref) ** 2, axis=1)) > (0.5 * skin) ** 2:
            ref = x.copy()
            tree = cKDTree(x)
            cand = tree.query_pairs(2.0 * float(np.max(r)) + skin, output_type="ndarray")
            if len(cand) == 0:
                return 0.0
            gap = np.linalg.norm(x[cand[:, 0]] - x[cand[:, 1]], axis=1) - r[cand[:, 0]] - r[cand[:, 1]]
            cand = cand[gap < skin]
            ci, cj = cand[:, 0], cand[:, 1]
            rmin_pair = np.minimum(r[ci], r[cj])
            allowed = r[ci] + r[cj] - max_overlap * rmin_pair
        dvec = x[cj] - x[ci]
        d = np.sqrt(np.einsum("ij,ij->i", dvec, dvec))
        excess = allowed - d
        worst = float(np.max(excess / rmin_pair)) if len(excess) else 0.0
        if worst < tolerance:
            return max(worst, 0.0)
        bad = excess > 0
        i, j, dvec, d, excess = ci[bad], cj[bad], dvec[bad], d[bad], excess[bad]
        unit = dvec / np.maximum(d, 1e-300)[:, None]
        wi = r[j] ** 3 / (r[i] ** 3 + r[j] ** 3)  # the smaller sphere moves more
        push = 0.55 * excess  # half the excess each, slightly over-relaxed
        dx = np.zeros((n, 3))
        for k in range(3):
            dx[:, k] = np.bincount(j, weights=2 * (1 - wi) * push * unit[:, k], minlength=n) - np.bincount(
                i, weights=2 * wi * push * unit[:, k], minlength=n
            )
        # a sphere pushed by many neighbours at once would overshoot: average over its offending
        # pairs beyond the first few (Jacobi-style under-relaxation keeps dense packings stable)
        count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
        x += dx / np.maximum(1.0, count / 1e9)[:, None]
        np.clip(x, lo + inset, hi - inset, out=x)
    return worst


def _grow_packing(n, radius_range, distribution, rng, box, porosity, overlap, cut, max_iterations):
    """Place ``n`` spheres at random and grow them (radii scaled together) with overlap relaxation
    until their true size (``porosity`` None) or the target porosity; returns (x, r, scale)."""
    lo, hi = box
    size = hi - lo
    vbox = float(np.prod(size))
    r = sample_radii(int(n), radius_range, distribution, rng)
    if np.any(2 * r.max() > size):
        raise ValueError(f"the largest sphere (diameter {2 * r.max():g} m) does not fit in the box {size.tolist()}")
    inset = 0.0 if cut else r[:, None]
    x = lo + inset + rng.random((len(r), 3)) * (size - 2 * inset)

    # start with the spheres shrunk (dilute, trivially placed), then grow them in small steps,
    # relaxing the overlaps after each: the packing stays near equilibrium as it densifies. A step
    # that cannot be relaxed is undone and retried at half the growth, down to 0.1 %.
    scale, growth = 0.6, 1.02
    if _relax(x, r * scale, lo, hi, overlap, max_iterations, cut=cut) > RELAX_TOLERANCE:
        raise ValueError(f"cannot place {len(r)} spheres in the box even at {scale} of their size")
    while True:
        if porosity is None:
            if scale >= 1.0:
                break
            trial = min(1.0, scale * growth)
        else:
            # a coarser estimate while growing (error ~3e-3), the precise one for the final porosity
            phi = 1.0 - union_volume(x, r * scale, box, 2**15) / vbox
            if phi <= porosity:
                break
            # aim slightly past the target so that float round-off cannot stall the growth
            trial = min(scale * ((1.0 - porosity) / max(1.0 - phi, 1e-9)) ** (1 / 3) * (1 + 1e-6), scale * growth)
        saved = x.copy()
        if _relax(x, r * trial, lo, hi, overlap, max_iterations, cut=cut) <= RELAX_TOLERANCE:
            scale = trial
            continue
        x[:] = saved
        growth = 1.0 + 0.5 * (growth - 1.0)
        if growth < 1.001:
            phi = 1.0 - union_volume(x, r * scale, box) / vbox
            raise ValueError(
                f"cannot place {len(r)} spheres in the box with overlap <= {overlap} "
                f"(jammed at porosity {phi:.3f}); use fewer spheres, a higher porosity or allow more overlap"
            )
    return x, r * scale, scale


def random_packing(
    box,
    radius_range=None,
    *,
    n: int | None = None,
    porosity: float | None = None,
    overlap: float = 0.1,
    distribution=None,
    bond_factor: float = 1.0,
    seed: int = 0,
    cut: bool = False,
    max_iterations: int = 400,
    max_spheres: int | None = None,
) -> Specimen:
    """A random packing of spheres inside ``box`` with bonds between touching or overlapping spheres.

    Parameters
    ----------
    box : (2, 3) lower and upper corners [m], or (3,) sizes (lower corner at the origin).
    radius_range : (rmin, rmax) [m], or give ``distribution`` (see :func:`sample_radii`).
    n : number of spheres. If omitted, chosen so that the spheres' volume fills the box to ``1 - porosity``.
    porosity : target porosity ``1 - V_union / V_box``. The spheres are grown (radii scaled
        together) and relaxed until the porosity is reached; if that left the radius range by more
        than 3%, the packing is redone with the number of spheres that fills it at full size.
    overlap : largest allowed overlap of two spheres, as a fraction of the smaller radius.
    bond_factor : spheres ``i, j`` are bonded when ``|xi - xj| <= bond_factor (ri + rj)``.
    seed : the packing is a pure function of its arguments and the seed.
    cut : if true, spheres may cross the box faces (only their centres must lie inside), as in a
        specimen cut from a larger body: no wall layer of high porosity, so lower porosities are
        reached. The box then clips the spheres (mesh, porosity).
    max_spheres : refuse (ValueError) before any work a packing that needs more spheres than this.
    """
    box = np.asarray(box, dtype=np.float64)
    if box.shape == (3,):
        box = np.stack([np.zeros(3), box])
    box = box.reshape(2, 3)
    lo, hi = box
    size = hi - lo
    vbox = float(np.prod(size))
    if porosity is not None and not 0.0 < porosity < 1.0:
        raise ValueError(f"porosity must lie in (0, 1), got {porosity}")
    if not 0.0 <= overlap < 1.0:
        raise ValueError(f"overlap must lie in [0, 1), got {overlap}")
    n_given = n is not None
    if n is None:
        if porosity is None:
            raise ValueError("give n (number of spheres) or a target porosity")
        probe = sample_radii(4096, radius_range, distribution, np.random.default_rng(seed + 1))
        # overlaps take ~10% of the spheres' volume in such packings; the growth below corrects the rest
        n = max(2, int(round(1.1 * (1.0 - porosity) * vbox / float(np.mean(sphere_volume(probe))))))
    if max_spheres is not None and n > max_spheres:
        raise ValueError(f"about {n:.3g} spheres of radius {radius_range} m fill the box {size.tolist()} m; "
                         f"at most {max_spheres:,}")
    for attempt in range(3):
        x, r, scale = _grow_packing(int(n), radius_range, distribution, np.random.default_rng(seed), box, porosity,
                                    overlap, cut, max_iterations)
        # with a target porosity the radii end up scaled together; if they left the requested
        # range by more than 3%, redo with the number of spheres that fills the box at scale 1
        if n_given or abs(scale - 1.0) <= 0.03:
            break
        n = max(2, int(round(n * scale**3)))
    log.debug("packing grown to %.4f of the sampled radii", scale)
    bonds = overlapping_pairs(x, r, factor=bond_factor * (1 + 1e-9))
    spec = Specimen(x, r, box, bonds)
    log.info("packing: %d spheres, porosity %.4f, %d bonds", len(r), spec.porosity(), len(bonds))
    return spec


def bar_specimen(width: float, height: float, radius_range, *, depth: float | None = None, **kwargs) -> Specimen:
    """A prismatic bar ``width x depth x height`` (z is the long axis) [m]; see :func:`random_packing`."""
    depth = width if depth is None else depth
    return random_packing([width, depth, height], radius_range, **kwargs)


# --- files ------------------------------------------------------------------------------------


def save_packing(specimen: Specimen, path) -> None:
    """Write ``x, y, z, r, material`` rows (CSV with a ``# box`` header line) or an HDF5 group."""
    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        import h5py

        with h5py.File(path, "w") as f:
            f["positions"] = specimen.positions
            f["radii"] = specimen.radii
            f["box"] = specimen.box
            f["bonds"] = specimen.bonds
            f["material"] = specimen.material
        return
    header = "box " + " ".join(repr(float(v)) for v in specimen.box.ravel()) + "\nx,y,z,r,material"
    data = np.column_stack([specimen.positions, specimen.radii, specimen.material])
    np.savetxt(path, data, delimiter=",", header=header, fmt=["%.17g"] * 4 + ["%d"])


def load_packing(path, *, bond_factor: float = 1.0, box=None) -> Specimen:
    """Read a packing written by :func:`save_packing` (or any CSV of x, y, z, r[, material]).

    Bonds are rebuilt from ``bond_factor`` for CSV files; HDF5 files keep their stored bonds. A
    CSV without a ``# box`` line gets the bounding box of its spheres unless ``box`` is given.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"packing file {str(path)!r} does not exist")
    if path.suffix.lower() in (".h5", ".hdf5"):
        import h5py

        with h5py.File(path, "r") as f:
            return Specimen(f["positions"][()], f["radii"][()], f["box"][()], f["bonds"][()], f["material"][()])
    file_box = None
    with open(path) as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            words = line.lstrip("# ").split()
            if words and words[0] == "box":
                file_box = np.array([float(v) for v in words[1:7]])
    try:
        data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except ValueError as err:
        raise ValueError(f"packing file {str(path)!r}: {err}") from None
    if data.shape[1] not in (4, 5):
        raise ValueError(f"packing file {str(path)!r}: expected columns x,y,z,r[,material], got {data.shape[1]}")
    x, r = data[:, :3], data[:, 3]
    material = data[:, 4].astype(np.int64) if data.shape[1] == 5 else None
    if box is None:
        box = file_box if file_box is not None else np.stack([(x - r[:, None]).min(0), (x + r[:, None]).max(0)])
    bonds = overlapping_pairs(x, r, factor=bond_factor * (1 + 1e-9))
    return Specimen(x, r, box, bonds, material)
