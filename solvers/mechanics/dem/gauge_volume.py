"""The volume over which the DEM averages its Love-Weber stress: the specimen box stretched by the strain
measured between the sphere layers at its faces.

A bonded specimen has no walls that would give its current volume (YADE's ``utils.getStress(volume)``
and PFC's measurement regions both leave the volume to the user). The volume here is the box as built,
stretched along each axis by the nominal strain of a gauge whose ends move with the two face layers
(the spheres that reached that face of the box as built, as an extensometer's knife edges or the plate
layers of a uniaxial test), each end by the median displacement of its layer:

.. math::

    V = V_\\mathrm{box} \\prod_a \\left(1 + \\frac{\\tilde u_a(\\mathrm{high}_a) - \\tilde u_a(\\mathrm{low}_a)}{g_a}\\right),
    \\qquad g_a = \\tilde x_a(\\mathrm{high}_a) - \\tilde x_a(\\mathrm{low}_a)

with :math:`\\tilde u_a(S)` the median displacement along axis :math:`a` of the spheres of layer :math:`S`
since the build and :math:`\\tilde x_a(S)` the median of their coordinate as built. Why this and not the
extent of all centres (the earlier choice):

* a homogeneous stretch ``x -> diag(s) (x - c) + c + t`` of all centres (``s > 0``) orders a layer's
  displacements as its coordinates, so each gauge grows by ``(s_a - 1) g_a`` and the volume is multiplied
  by ``prod s_a``, exactly (the extent added ``(s_a - 1)`` times the extent to the box's edge);
* fewer than half of a layer moving, by any amount, moves its median by no more than the spread of the
  others' displacements: at rest, not at all. The §4 dynamic bar's five loose spheres (on fewer than 3
  bonds) rolled 0.2-2.7 mm (docs/paper_comparison.md §4) while the rest moved by microns; the extent then
  grew the volume by 16%, a mean over the 95 spheres of a side layer would still have moved by 27 um
  (0.3% of the width, 20 times the bar's lateral strain there), the medians moved as in the quasi-static
  run, to 0.15 um;
* the extent cannot shrink below that of fixed end layers, which cannot contract sideways; the median of
  a side layer follows its free majority: over the 17 s of the §4 scene the x and y gauges shorten by 2.8%
  and 2.0% (the radii by 3.2%) while the extent grew by 2.6% and 0.8%;
* a face held by a boundary group with its default thickness (the DEM's fixed or velocity-driven end
  layers: the spheres within the largest radius of the face) holds every sphere of its layer, so the
  gauge follows the plates exactly.

O(number of face spheres) per call (six medians), with the layers and their built medians found once.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: a centre within this fraction of the box edge beyond ``radius`` from a face still reaches it (the
#: packings put spheres tangent to a face, ``x - r = face`` to rounding)
_REACH_TOLERANCE = 1e-9


def face_layers(positions, radii, box) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per axis, the indices of the spheres that reach the box's low and high face (centre within its
    radius of the face plane, or beyond it): ``[(low_x, high_x), (low_y, high_y), (low_z, high_z)]``."""
    x, r, box = np.asarray(positions, float), np.asarray(radii, float), np.asarray(box, float)
    tol = _REACH_TOLERANCE * (box[1] - box[0])
    return [(np.flatnonzero(x[:, a] - r <= box[0, a] + tol[a]), np.flatnonzero(x[:, a] + r >= box[1, a] - tol[a]))
            for a in range(3)]


def built_gaps(positions, layers) -> np.ndarray:
    """Per axis, the gauge length [m]: the median coordinate of the high face layer less that of the low one
    (0 if a layer is empty)."""
    return _median_differences(np.asarray(positions), layers)


def gauge_elongations(positions, built, layers, flat=None) -> np.ndarray:
    """Per axis, the change of the gauge [m]: the high face layer's median displacement along the axis since
    ``built`` less the low one's (0 if a layer is empty). One compiled call over the layers' spheres
    (:func:`_layer_median_differences`; ``flat``: the layers' :func:`flat_layers`, if kept), equal to the bit
    to the numpy form, :func:`_median_differences` of ``positions - built``."""
    x, x0 = np.asarray(positions, dtype=np.float64), np.asarray(built, dtype=np.float64)
    if x.ndim != 2 or x.shape != x0.shape or x.shape[1] != 3:
        return _median_differences(x - x0, layers)
    index, bounds = flat_layers(layers) if flat is None else flat
    return _layer_median_differences(x, x0, index, bounds)


def flat_layers(layers) -> tuple[np.ndarray, np.ndarray]:
    """The six layers of :func:`face_layers` as one index array and the bounds of each in it, (7,):
    layer ``2a`` (low) and ``2a + 1`` (high) of axis ``a`` are ``index[bounds[l]:bounds[l + 1]]``."""
    parts = [np.asarray(part, dtype=np.int64) for pair in layers for part in pair]
    bounds = np.zeros(len(parts) + 1, dtype=np.int64)
    bounds[1:] = np.cumsum([len(part) for part in parts])
    return (np.concatenate(parts) if parts else np.zeros(0, np.int64)), bounds


@njit(cache=True)
def _layer_median_differences(x, x0, index, bounds):
    """Per axis a, the median of ``x[:, a] - x0[:, a]`` over the high layer less that over the low one (0 if
    either is empty). numpy's median of an even count is the mean of the two middle values, ``(a + b) / 2``,
    as numba's: the same value to the bit."""
    out = np.zeros(3)
    for a in range(3):
        lo0, lo1, hi1 = bounds[2 * a], bounds[2 * a + 1], bounds[2 * a + 2]
        if lo1 == lo0 or hi1 == lo1:
            continue
        low = np.empty(lo1 - lo0)
        for k in range(lo0, lo1):
            low[k - lo0] = x[index[k], a] - x0[index[k], a]
        high = np.empty(hi1 - lo1)
        for k in range(lo1, hi1):
            high[k - lo1] = x[index[k], a] - x0[index[k], a]
        out[a] = np.median(high) - np.median(low)
    return out


def _median_differences(values, layers) -> np.ndarray:
    """Per axis a, the median of ``values[:, a]`` over the high layer less that over the low one (0 if either is empty)."""
    return np.array([np.median(values[high, a]) - np.median(values[low, a]) if len(low) and len(high) else 0.0
                     for a, (low, high) in enumerate(layers)])


def gauge_volume(box, elongations, gaps) -> float:
    """``V_box prod_a (1 + e_a / g_a)`` [m^3]; an axis without a gauge (``g_a <= 0``: an empty layer, or one
    layer that reaches both faces) keeps its built edge."""
    box = np.asarray(box, float)
    elongations, gaps = np.asarray(elongations, float), np.asarray(gaps, float)
    stretch = np.ones(3)
    has = gaps > 0
    stretch[has] = 1.0 + elongations[has] / gaps[has]
    return float(np.prod((box[1] - box[0]) * stretch))
