"""The coupled benchmark's scene (benchmarks/bench_coupled.py, ``_scene_dict``) on a small cube, for tests:
a bonded DEM pulled at 0.01 m/s with its bottom fixed, a linear-water network with 0.2 MPa across z (its
step bound off), implicit heat with advection and the zmin face held 30 K colder, no pore points, the
macro step one DEM-length step of 1e-7 s (the YADE-like step)."""

from cosim.scene import scene_from_dict


def yade_like_scene(edge: float, thermal: dict | None = None, resolution: int = 8):
    """The scene on an ``edge`` [m] cube; ``thermal``: options over the heat's; ``resolution`` below the
    scene's minimum (8) is set after validation (the mesh builder accepts 4 points per sphere, as the benchmark)."""
    scene = scene_from_dict({
        "specimen": {"size": [edge] * 3, "radius_range": [0.5e-3, 0.8e-3], "porosity": 0.3, "overlap": 0.4, "seed": 1},
        "mesh": {"resolution": 8, "pore_points": False},
        "materials": {"concrete": {}},
        "mechanics": {"backend": "dem", "mode": "dynamic", "boundaries": [
            {"region": "zmin", "kind": "fixed"}, {"region": "zmax", "kind": "velocity", "velocity": [0.0, 0.0, 0.01]}]},
        "hydraulics": {"backend": "vpn_implicit", "liquid": {"backend": "linear", "fluid": "water"},
                       "initial_pressure": 1e5, "initial_liquid_fraction": 1.0, "max_pressure_change": None,
                       "boundary": {"zmin": {"kind": "pressure", "value": 3e5, "liquid_fraction": 1.0},
                                    "zmax": {"kind": "pressure", "value": 1e5, "liquid_fraction": 1.0}}},
        "thermal": {"backend": "fvm", "scheme": "implicit", "initial_temperature": 323.16, "advection": True,
                    "boundary": {"zmin": {"kind": "temperature", "value": 293.16}}, **(thermal or {})},
        "coupling": {"dt": 1e-7},
        "time": {"end": 1e-4},
    })
    scene.mesh.resolution = resolution
    return scene
