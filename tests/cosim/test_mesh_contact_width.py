"""The contact channels' width cap (cosim/mesh/contacts.py ``contact_channel_geometry``): a channel's
width b = S L is at most the length of its sheet's boundary. A sheet with a flat triangle has a
cotangent weight without bound (S up to 5e4, b up to 262 m on a remeshed cracked §4 bar:
docs/paper_comparison.md §4); on a sound sheet the cap does not bind.
The sheet: the planar contact of two solid halves of a structured bar (as
tests/solvers/hydraulics/test_contact_channels.py ``_split_bar``), the rectangle x = 1 mm,
0 < y < 2 mm, 1 < z < 9 mm between fluid end layers: its boundary is 2 (2 + 8) mm = 20 mm long.
"""

import numpy as np

from cosim.mesh import SharedMesh
from cosim.mesh.contacts import attach_contact_channels, contact_channel_geometry, sheet_perimeters
from tests.solvers.hydraulics.test_contact_channels import _split_bar

SIZE, SHAPE, ENDS = (2e-3, 2e-3, 1e-2), (2, 4, 20), 2


def split_bar(nodes=None):
    """The split bar of tests/solvers/hydraulics/test_contact_channels.py, at ``nodes`` if given."""
    m, _ = _split_bar(SHAPE, ENDS, SIZE)
    if nodes is None:
        return m
    moved = SharedMesh(nodes, m.cells, m.cell_kind, m.cell_particle, m.box)
    attach_contact_channels(moved)
    return moved


def test_the_perimeter_of_the_planar_sheet():
    m = split_bar()
    assert np.isclose(sheet_perimeters(m.nodes, m.face_nodes, m.contact_sheets)[0], 0.02, rtol=1e-12, atol=0)  # round-off


def test_sound_sheets_are_not_capped():
    """The cap binds on no channel of sound sheets, b = S L exactly (as before the cap): the planar sheet
    and the first mesh of the §4 bar's packing rule, shrunk (tests/cosim/test_mesh_box_margin.py; its
    widest channel measured at 0.48 of its sheet's perimeter)."""
    from cosim.mesh import build_mesh
    from cosim.specimen import random_packing

    bar = random_packing([0.008, 0.008, 0.016], (0.0012, 0.0018), porosity=0.10, overlap=0.6, cut=True, seed=1)
    for m in (split_bar(), build_mesh(bar, 8, seed=1)):
        length, shape, width = contact_channel_geometry(m, m.contact_sheets)
        assert len(width) > 0 and np.all(width == shape * length)


def test_flat_sheet_triangles_are_capped_at_the_sheet_perimeter():
    """The sheet's row of nodes next to the rim (z = 1.5 mm) moved to 1e-6 of the spacing above the rim
    line and a quarter spacing along it: the triangles between the two rows are flat, with angles of
    nearly 180 degrees (no triangle folds over), and their cotangent weights huge. Without the cap the
    channels across them would be 40x wider than the sheet (measured S = 587, S L = 0.79 m; 1.1e-5 and
    0.85 mm with the row 1e-3 of the spacing above); with it every width is at most the sheet's 20 mm
    (the moved row is inside the sheet: its boundary keeps its length)."""
    m = split_bar()
    dz, dy = SIZE[2] / SHAPE[2], SIZE[1] / SHAPE[1]
    sheet = np.unique(m.face_nodes[m.contact_sheets.sheet_face])
    x = m.nodes[sheet]
    row = sheet[np.isclose(x[:, 2], (ENDS + 1) * dz) & (x[:, 1] > 0) & (x[:, 1] < SIZE[1])]
    nodes = m.nodes.copy()
    nodes[row, 2] = ENDS * dz + 1e-6 * dz
    nodes[row, 1] += 0.25 * dy
    flat = split_bar(nodes)
    length, shape, width = contact_channel_geometry(flat, flat.contact_sheets)
    assert (shape * length).max() > 10 * 0.02  # the case: the uncapped width is far above the sheet's size
    # at most the perimeter (round-off of a sum of 40 edges), and the cap binds
    assert np.all(width <= 0.02 * (1 + 1e-12)) and np.isclose(width.max(), 0.02, rtol=1e-12, atol=0)
