"""A third-party package adds a physics with its own field, material constant and option, and runs coupled.

The package is written into a temporary folder with a ``.dist-info`` beside it (what ``pip install``
leaves), so that ``importlib.metadata`` finds its entry point in ``cosim.components`` once the folder
is on ``PYTHONPATH``; nothing in cosim/, couplers/ or solvers/ knows it. ``cosim`` runs in a
subprocess with that path.

The physics is a first-order decay of a solute, dc/dt = -k c with k = rate * reactivity * T / T_ref:
``rate`` is its option [1/s], ``reactivity`` [-] its material constant, ``cell.concentration``
[mol/m^3] its field and ``cell.temperature`` an optional read (connected because thermal writes
it). Each step multiplies by exp(-k dt), so c(t) = c0 exp(-k t) exactly at uniform T.
"""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

PACKAGE = '''
"""toychem: first-order decay of a solute on the shared mesh (a third-party cosim backend)."""
import numpy as np
from pydantic import Field

from cosim.declaration import Declaration, MaterialConstant, Read, field
from cosim.options import StrictOptions, parse
from cosim.wiring import SwitchedReads


class DecayOptions(StrictOptions):
    rate: float = Field(gt=0, description="decay rate at the reference temperature per unit reactivity [1/s]")
    initial_concentration: float = Field(1.0, ge=0, description="[mol/m^3]")
    reference_temperature: float = Field(293.15, gt=0, description="T_ref [K]")
    isothermal: bool | None = Field(None, description="true: T = T_ref; None: read cell.temperature when written")


class Decay(SwitchedReads):
    name = "chemistry"
    writes = frozenset({"cell.concentration"})

    def __init__(self, options, reactivity):
        self.options, self.reactivity = options, float(reactivity)
        self._set_switches({"heated": (None if options.isothermal is None else not options.isothermal,
                                       ("cell.temperature",))})

    def initialize(self, mesh, fields):
        self.c = np.full(mesh.n_cells, self.options.initial_concentration)
        self.T = np.full(mesh.n_cells, self.options.reference_temperature)

    def max_dt(self):
        return float("inf")

    def step(self, dt):
        k = self.options.rate * self.reactivity * self.T / self.options.reference_temperature
        self.c = self.c * np.exp(-k * dt)

    def receive(self, fields):
        if self.heated and "cell.temperature" in fields:
            self.T = np.array(fields["cell.temperature"], dtype=float)

    def publish(self, fields):
        fields["cell.concentration"] = self.c

    def save_state(self):
        return {"c": self.c.copy(), "T": self.T.copy()}

    def restore_state(self, state):
        self.c, self.T = state["c"].copy(), state["T"].copy()

    def on_remesh(self, remap):
        raise NotImplementedError("toychem runs on a static mesh")


def create(options, context):
    """First-order decay of a solute (toychem)."""
    opts = parse(DecayOptions, options, "chemistry", drop=("backend",))
    reactivity = context.materials[0].reactivity
    if reactivity is None:
        raise ValueError("chemistry: materials need reactivity")
    return Decay(opts, reactivity)


create.declaration = Declaration(
    physics="chemistry",
    options=DecayOptions,
    fields=(field("cell.concentration", np.float64, (), "mol/m^3", "solute concentration"),),
    materials=(MaterialConstant("reactivity", "1", 0.0, 100.0, None, "scales the decay rate"),),
    reads=(Read("cell.temperature", required=False, reader="chemistry",
                fix="enable [thermal] or set chemistry.isothermal = true"),),
    writes=("cell.concentration",),
    on_mesh=True,
)
'''

SCENE = '''
[specimen]
size = [0.01, 0.01, 0.01]

[mesh]
structured = [2, 2, 2]

[materials.default]
reactivity = 2.0

[thermal]
backend = "fvm"
initial_temperature = 330.0

[chemistry]
backend = "decay"
rate = 0.5
initial_concentration = 10.0
reference_temperature = 300.0

[coupling]
dt = 0.1

[time]
end = 1.0

[output]
file = "{out}"
'''


def _install(folder: Path, name: str, source: str, entry: str) -> None:
    """``name`` as an installed distribution: the module and its .dist-info (entry points) in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.py").write_text(source)
    info = folder / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[cosim.components]\n{entry}\n")


def _cosim(args, site: Path, cwd: Path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=300)


@pytest.fixture
def site(tmp_path):
    """The package installed for this process too (validation runs in-process; the run in a subprocess)."""
    from cosim import registry

    site = tmp_path / "site"
    _install(site, "toychem", PACKAGE, "chemistry.decay = toychem:create")
    sys.path.insert(0, str(site))
    registry.refresh()
    yield site
    sys.path.remove(str(site))
    for name in ("toychem", "otherchem"):
        sys.modules.pop(name, None)
    registry.refresh()


def _validate(args, capsys) -> tuple[int, str]:
    from cosim import registry
    from cosim.cli import main

    registry.refresh()
    code = main(["validate", "--no-probe", *args])
    return code, capsys.readouterr().err


def test_a_third_party_physics_runs_coupled_with_its_own_field_constant_and_option(tmp_path, site):
    out = tmp_path / "decay.h5"
    scene = tmp_path / "decay.toml"
    scene.write_text(SCENE.format(out=out))
    listing = _cosim(["list", "-v"], site, tmp_path)
    assert listing.returncode == 0 and "chemistry.decay" in listing.stdout and "field cell.concentration" in listing.stdout
    run = _cosim(["run", str(scene)], site, tmp_path)
    assert run.returncode == 0, run.stderr
    from cosim.io.hdf5 import read_run

    data = read_run(out)
    c = data["fields"]["cell.concentration"]
    t = data["time"]
    # c0 exp(-k t), k = rate * reactivity * T / T_ref = 0.5 * 2.0 * 330 / 300 (thermal's uniform 330 K read:
    # without the connected read k would be 1.0); each step is the exact exponential, so round-off only
    expected = 10.0 * np.exp(-0.5 * 2.0 * 330.0 / 300.0 * t)
    assert np.allclose(c, expected[:, None], rtol=1e-12, atol=0)  # exact update: round-off only
    assert np.allclose(data["fields"]["cell.temperature"], 330.0, rtol=1e-12)  # adiabatic box stays uniform


def test_the_third_party_option_material_and_wiring_are_validated_in_one_line(tmp_path, site, capsys):
    scene = tmp_path / "decay.toml"
    scene.write_text(SCENE.format(out=tmp_path / "never.h5"))
    cases = [
        (["--set", "chemistry.rat=1"], "chemistry.rat: unknown key; did you mean rate?"),
        (["--set", "chemistry.rate=-1"], "chemistry.rate = -1: allowed: a finite number > 0"),
        (["--set", "materials.default.reactivity=1e3"], "materials.default.reactivity = 1000.0: allowed: a finite number [0, 100]"),
        (["--set", "materials.default.reactivty=1"], "materials.default.reactivty: unknown key; did you mean reactivity?"),
        (["--set", "thermal.backend='none'"], "thermal.backend = 'none': unknown backend"),
    ]
    for args, message in cases:
        code, err = _validate([str(scene), *args], capsys)
        assert code == 2 and message in err, (args, err)
    # without thermal the optional read stays unconnected: the scene is valid and isothermal at T_ref
    no_thermal = SCENE.format(out=tmp_path / "never.h5").replace('[thermal]\nbackend = "fvm"\ninitial_temperature = 330.0\n', "")
    scene.write_text(no_thermal)
    assert _validate([str(scene)], capsys)[0] == 0
    code, err = _validate([str(scene), "--set", "chemistry.isothermal=false"], capsys)
    assert code == 2 and ("chemistry reads cell.temperature, which no component writes and the scene does not "
                          "prescribe: enable [thermal] or set chemistry.isothermal = true") in err


def test_a_field_declared_twice_with_different_specs_is_refused_naming_both_packages(tmp_path, site, capsys):
    other = textwrap.dedent(PACKAGE).replace('"mol/m^3", "solute concentration"', '"kg/m^3", "solute by mass"')
    _install(site, "otherchem", other, "chemistry.other = otherchem:create")
    scene = tmp_path / "decay.toml"
    scene.write_text(SCENE.format(out=tmp_path / "never.h5"))
    code, err = _validate([str(scene)], capsys)
    assert code == 2 and "'cell.concentration' is declared twice" in err, err
    assert "otherchem" in err and "toychem" in err
