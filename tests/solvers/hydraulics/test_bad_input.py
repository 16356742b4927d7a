"""Bad hydraulics input gets one line naming the key, the value and what is allowed (ValueError from
the factories; exit 2 from the command line), for the cases of issue 11: a negative residual
aperture h0, and a single-phase network given a state or an inflow of the other phase."""

from pathlib import Path

import pytest

from cosim.cli import main
from solvers.hydraulics import create_vpn, create_vpn_implicit

SCENE = Path(__file__).resolve().parents[3] / "scenarios" / "pressure_diffusion_bar.toml"

CASES = [
    ({"contact_aperture": -1e-6}, r"^hydraulics\.contact_aperture = -1e-06: allowed: a finite number >= 0"),
    ({"phases": "liquid", "initial_liquid_fraction": 0.5},
     r'^hydraulics\.initial_liquid_fraction = 0\.5: phases = "liquid" allows only 1'),
    ({"phases": "gas", "initial_liquid_fraction": 1.0},
     r'^hydraulics\.initial_liquid_fraction = 1: phases = "gas" allows only 0'),
    ({"phases": "liquid", "boundary": {"xmin": {"kind": "pressure", "value": 2e5, "liquid_fraction": 0.3}}},
     r'^hydraulics\.boundary\.xmin\.liquid_fraction = 0\.3: phases = "liquid" allows only 1'),
    ({"phases": "liquid", "boundary": {"xmin": {"kind": "mass_flow", "value": 1e-6, "phase": "gas"}}},
     r'^hydraulics\.boundary\.xmin\.phase = "gas": phases = "liquid" takes in only "liquid"'),
]


@pytest.mark.parametrize("factory", [create_vpn, create_vpn_implicit])
@pytest.mark.parametrize("options, message", CASES)
def test_factories_refuse_in_one_line(factory, options, message):
    with pytest.raises(ValueError, match=message) as err:
        factory(options)
    assert "\n" not in str(err.value)


def test_consistent_single_phase_settings_are_accepted():
    # the same keys with the phase's own fractions: no error (the check is not a blanket refusal)
    create_vpn_implicit({"phases": "gas", "initial_liquid_fraction": 0.0,
                         "boundary": {"xmin": {"kind": "pressure", "value": 2e5, "liquid_fraction": 0.0}}})
    create_vpn({"phases": "liquid", "boundary": {"xmin": {"kind": "mass_flow", "value": 1e-6, "phase": "liquid"}}})


@pytest.mark.parametrize("override, key", [("hydraulics.contact_aperture=-1e-6", "hydraulics.contact_aperture"),
                                           ("hydraulics.initial_liquid_fraction=0.5", "hydraulics.initial_liquid_fraction")])
def test_command_line_exits_2_with_one_line(tmp_path, capsys, override, key):
    out = tmp_path / "out.h5"
    sets = ["--set", override] + (["--set", 'hydraulics.phases="liquid"'] if "fraction" in override else [])
    code = main(["run", str(SCENE), *sets, "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and key in err, err
