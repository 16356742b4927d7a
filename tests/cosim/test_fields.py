import numpy as np
import pytest

from cosim.fields import FieldStore, UnknownFieldError, check_field_names, field_spec


def test_unknown_name_suggests_the_close_one():
    with pytest.raises(UnknownFieldError, match="did you mean cell.temperature"):
        field_spec("cell.temprature")


def test_store_checks_shape_and_entity_size():
    f = FieldStore({"cell": 5, "particle": 2})
    f["cell.temperature"] = np.ones(5)
    with pytest.raises(ValueError, match=r"shape \(4,\) given, \(5,\) expected"):
        f["cell.temperature"] = np.ones(4)
    with pytest.raises(UnknownFieldError):
        f["cell.temp"] = np.ones(5)
    f["particle.position"] = np.zeros((2, 3))
    assert f["particle.position"].dtype == np.float64


def test_resizing_an_entity_that_holds_fields_is_refused_unless_they_are_dropped():
    f = FieldStore({"cell": 3, "particle": 2})
    f["cell.temperature"] = [1.0, 2.0, 3.0]
    f["particle.radius"] = [1.0, 1.0]
    f.set_size("cell", 3)  # the size it has: nothing happens
    assert "cell.temperature" in f
    with pytest.raises(ValueError, match=r"^the cell entity has 3 rows and holds cell.temperature; resizing it to 4"):
        f.set_size("cell", 4)
    assert f.size("cell") == 3 and "cell.temperature" in f  # refused: unchanged
    f.set_size("cell", 4, drop=True)  # the coupler after a remesh
    assert "cell.temperature" not in f and f.size("cell") == 4
    assert "particle.radius" in f
    f.set_size("bond", 5)  # a first size drops nothing
    assert f.size("bond") == 5


def test_check_field_names_names_the_component():
    with pytest.raises(UnknownFieldError, match="thermal: unknown field 'vp.presure'"):
        check_field_names(["vp.presure"], "thermal")
