"""The absolute permeability of a structured pore network against its closed form.

The network of a one-cube-wide Kuhn-split bar (``SharedMesh.structured_box`` with 1 x 1 x N cubes of
side s, every cell a pore) is a chain. Each cube's six tetrahedra are the monotone paths from
(0,0,0) to (1,1,1); their centroids are the permutations of (3,2,1) s/4. The mirror x <-> y maps the
mesh and the boundary conditions (pressure held on zmin and zmax) onto themselves, so the two
tetrahedra of each pair {xyz, yxz} (z step last: a, on the cube's bottom), {xzy, yzx} (b) and
{zxy, zyx} (c, on the top) share one pressure, the channels within a pair carry nothing, and the flow
runs through two equal channels in parallel per link of the chain

    P_high -- a_0 -- b_0 -- c_0 -- a_1 -- ... -- c_{N-1} -- P_low.

Per channel (paper eq. 2 in 3D: h = gamma 2 A_perp / l, b = l / 2 with the face projected normal to
the centre line, A_perp its area and l its longest side; cubic law g = h^3 b / (12 mu L)), in units of s:

* a-b and b-c: a face normal to its centre line, the triangle with sides 1, sqrt2, sqrt3:
  A = sqrt2/2, h = gamma sqrt(2/3), b = sqrt3/2, L = sqrt2/4;
* c-a (through a cube's top, centre line (1,1,2)/4): A_perp = 1/sqrt6, longest projected side
  2/sqrt3: h = gamma/sqrt2, b = 1/sqrt3, L = sqrt6/4;
* the held faces (half channel to the face centroid, offset (1,2,3)/12): h = 3 gamma/sqrt19,
  b = sqrt(19/14)/2, L = sqrt14/12.

With :math:`\\hat g = \\hat h^3 \\hat b / \\hat L` the resistance in series is
:math:`R = \\frac{12\\mu}{\\gamma^3 s^3} [1/\\hat g_{bnd} + N (1/(2\\hat g_{ab}) + 1/(2\\hat g_{bc})) + (N-1)/(2\\hat g_{ca})]`
and Darcy's :math:`k = \\mu Q L_{bar} / (A\\,\\Delta P) = \\mu N s / (s^2 R)`: independent of mu, ~ gamma^3 s^2.
"""

import numpy as np
import pytest

from cosim.mesh import SharedMesh
from solvers.hydraulics.vpn.permeability import effective_permeability


def channel(h, b, length):
    """h^3 b / L in units of s^3 (gamma = 1)."""
    return h**3 * b / length


G_AB = G_BC = channel(np.sqrt(2 / 3), np.sqrt(3) / 2, np.sqrt(2) / 4)
G_CA = channel(1 / np.sqrt(2), 1 / np.sqrt(3), np.sqrt(6) / 4)
G_HELD = channel(3 / np.sqrt(19), 0.5 * np.sqrt(19 / 14), np.sqrt(14) / 12)


def chain_permeability(n_cubes, side, gamma):
    """Closed-form Darcy permeability [m^2] of the 1 x 1 x N Kuhn bar (module docstring)."""
    resistance = 1 / G_HELD + n_cubes * (1 / (2 * G_AB) + 1 / (2 * G_BC)) + (n_cubes - 1) / (2 * G_CA)
    return n_cubes * gamma**3 * side**2 / (12 * resistance)


@pytest.mark.parametrize("n_cubes, side, gamma", [(6, 1e-3, 1.0), (10, 2e-4, 0.4)])
def test_permeability_of_the_kuhn_chain_is_its_closed_form(n_cubes, side, gamma):
    mesh = SharedMesh.structured_box([[0, 0, 0], [side, side, n_cubes * side]], (1, 1, n_cubes), solid=False)
    result = effective_permeability(mesh, "z", gamma=gamma, p_high=1.001e5, p_low=1e5)
    expected = chain_permeability(n_cubes, side, gamma)
    # the water's density varies by dP/K = 5e-8 over the 100 Pa drop (k divides by the low-side density);
    # 1e-7 bounds it; the direct solve is exact to round-off. A factor in 12 mu, gamma^3 or L fails by O(1)
    np.testing.assert_allclose(result.permeability, expected, rtol=1e-7, atol=0)
    np.testing.assert_allclose(result.sections, expected, rtol=1e-7, atol=0)  # the same flow through every plane
