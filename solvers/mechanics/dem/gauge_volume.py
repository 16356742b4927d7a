"""The volume over which the DEM averages its Love-Weber stress: the specimen box stretched by the strain
measured between the sphere layers at its faces.

A bonded specimen has no walls that would give its current volume (YADE's ``utils.getStress(volume)``
and PFC's measurement regions both leave the volume to the user). The volume here is the box as built,
stretched along each axis by the nominal strain of a gauge whose ends are the mean centres of the two
face layers (the spheres that reached that face of the box as built, as an extensometer's knife edges
or the plate layers of a uniaxial test):

.. math::

    V = V_\\mathrm{box} \\prod_a \\frac{g_a}{g_{a,0}}, \\qquad
    g_a = \\bar x_a(\\mathrm{high}_a) - \\bar x_a(\\mathrm{low}_a)

with :math:`\\bar x_a(S)` the mean centre coordinate of the layer :math:`S` along axis :math:`a` and
:math:`g_{a,0}` its value as built. Why this and not the extent of all centres (the earlier choice):

* a homogeneous stretch ``x -> diag(s) x + t`` of all centres multiplies every gauge by its ``s_a``,
  so the volume by ``prod s_a``, exactly (the extent would add ``(s_a - 1)`` times the extent to the
  box's edge, not ``(s_a - 1)`` times the edge);
* one sphere moving by ``d`` along ``a`` moves a gauge by ``d / n`` at most (``n`` the spheres of its
  layer: 95 per side face of the §4 bar, 25-37 on the tension bar's), and not at all if it is in no face
  layer; the extent followed the one outermost sphere, and a sphere that rolled 2.5 mm out of the §4
  bar's surface grew the volume by 20% (docs/paper_comparison.md §4);
* a face held by a boundary group (the fixed or velocity-driven end layers of the DEM, the spheres within
  the largest radius of the face) holds the layer of the spheres that reach it, so the gauge follows
  the plates exactly.

O(number of face spheres) per call, with the layers found once.
"""

from __future__ import annotations

import numpy as np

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


def layer_gaps(positions, layers) -> np.ndarray:
    """Per axis, the distance [m] from the low face layer's mean centre to the high one's (0 if a layer is empty)."""
    x = np.asarray(positions)
    return np.array([x[high, a].mean() - x[low, a].mean() if len(low) and len(high) else 0.0
                     for a, (low, high) in enumerate(layers)])


def gauge_volume(box, gaps, gaps_built) -> float:
    """``V_box prod_a g_a / g_a0`` [m^3]; an axis without a gauge as built (``g_a0 <= 0``: an empty layer, or
    one layer that reaches both faces) keeps its built edge."""
    box = np.asarray(box, float)
    gaps, gaps_built = np.asarray(gaps, float), np.asarray(gaps_built, float)
    stretch = np.ones(3)
    has = gaps_built > 0
    stretch[has] = gaps[has] / gaps_built[has]
    return float(np.prod((box[1] - box[0]) * stretch))
