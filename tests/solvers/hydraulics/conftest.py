"""Fixtures shared by the hydraulics tests."""

from pathlib import Path

import pytest

from cosim.build import build_specimen
from cosim.mesh import build_mesh
from cosim.scene import load_scene

HEAT_BAR_SCENE = Path(__file__).resolve().parents[3] / "scenarios" / "heat_diffusion_bar.toml"


@pytest.fixture(scope="module")
def heat_bar_mesh():
    """The shared mesh of the §3 heat bar (scenarios/heat_diffusion_bar.toml: its specimen and mesh options)."""
    scene = load_scene(HEAT_BAR_SCENE)
    return build_mesh(build_specimen(scene), scene.mesh.resolution, seed=scene.specimen.seed,
                      pore_points=scene.mesh.pore_points)
