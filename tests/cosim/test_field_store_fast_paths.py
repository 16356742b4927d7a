"""The field vocabulary is assembled once and kept; the store's checks are cheap on a rewrite of a held
field. Neither may change what the store accepts or refuses (:mod:`cosim.fields`)."""

import sys

import numpy as np
import pytest

from cosim import registry
from cosim.fields import FieldStore, UnknownFieldError, field_spec, vocabulary

TOY = '''
"""toyfield: a backend that only declares a field (registered after the vocabulary was first read)."""
import numpy as np
from cosim.declaration import Declaration, field


def create(options, context):
    """Declares cell.tracer."""
    raise NotImplementedError


create.declaration = Declaration(physics="tracer", fields=(field("cell.tracer", np.float64, (), "1", "a tracer"),))
'''


@pytest.fixture
def toy_site(tmp_path):
    """A distribution on sys.path whose entry point (group cosim.components) declares ``cell.tracer``."""
    (tmp_path / "toyfield.py").write_text(TOY)
    info = tmp_path / "toyfield-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toyfield\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[cosim.components]\ntracer.toy = toyfield:create\n")
    yield tmp_path
    if str(tmp_path) in sys.path:
        sys.path.remove(str(tmp_path))
    sys.modules.pop("toyfield", None)
    registry.refresh()


def test_the_kept_vocabulary_sees_a_backend_registered_later_after_refresh(toy_site):
    assert vocabulary() is vocabulary()  # kept: the same dict, not assembled per call
    with pytest.raises(UnknownFieldError, match="unknown field 'cell.tracer'"):
        field_spec("cell.tracer")
    sys.path.insert(0, str(toy_site))  # the package is installed ...
    registry.refresh()  # ... and the registry told (what `pip install` in a running process needs)
    assert field_spec("cell.tracer").unit == "1"
    store = FieldStore({"cell": 2})
    store["cell.tracer"] = [0.5, 1.0]
    assert "cell.tracer" in store and store["cell.tracer"].dtype == np.float64
    sys.path.remove(str(toy_site))  # uninstalled: refresh forgets it again
    registry.refresh()
    with pytest.raises(UnknownFieldError, match="unknown field 'cell.tracer'"):
        field_spec("cell.tracer")


def test_a_rewrite_of_a_held_field_is_still_checked_and_copied():
    store = FieldStore({"cell": 3, "particle": 2})
    store["cell.temperature"] = np.array([1.0, 2.0, 3.0])
    source = np.array([4.0, 5.0, 6.0])
    store["cell.temperature"] = source  # the fast path: same dtype and shape
    source[0] = -1.0
    assert store["cell.temperature"][0] == 4.0  # a copy, not the writer's array
    with pytest.raises(ValueError, match=r"shape \(2,\) given, \(3,\) expected"):
        store["cell.temperature"] = np.ones(2)
    store["cell.temperature"] = np.array([7, 8, 9])  # another dtype: converted by the full path
    assert store["cell.temperature"].dtype == np.float64 and store["cell.temperature"][2] == 9.0
    store["particle.position"] = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"shape \(3,\) given, \(2, 3\) expected"):
        store["particle.position"] = np.zeros(3)


def test_held_and_unknown_names_read_as_before():
    store = FieldStore({"cell": 1})
    store["cell.temperature"] = [1.0]
    assert "cell.temperature" in store and store.get("cell.temperature")[0] == 1.0
    assert "cell.volume_rate" not in store and store.get("cell.volume_rate", 3) == 3  # known, not published
    with pytest.raises(KeyError, match="has not been published yet"):
        store["cell.volume_rate"]
    for read in (lambda: store["cell.temprature"], lambda: "cell.temprature" in store,
                 lambda: store.get("cell.temprature")):
        with pytest.raises(UnknownFieldError, match="did you mean cell.temperature"):
            read()


def test_the_non_finite_count_of_a_write_is_kept_and_the_held_array_cannot_change_under_it():
    store = FieldStore({"particle": 4, "cell": 3})
    store["particle.position"] = np.zeros((4, 3))  # first write: the full path, counted when asked
    assert not store.has_non_finite("particle.position")
    moved = np.ones((4, 3))
    moved[3, 2] = np.nan  # the last entry of a 2-D field
    store["particle.position"] = moved  # a rewrite: counted in its copy
    assert store.has_non_finite("particle.position")
    moved[3, 2] = 0.0  # the writer's array is not the store's
    assert store.has_non_finite("particle.position")
    with pytest.raises(ValueError, match="read-only"):
        store["particle.position"][3, 2] = 0.0  # a field changes only by a write, so the count stays true
    store["particle.position"] = moved
    assert not store.has_non_finite("particle.position")
    store["cell.temperature"] = [1.0, np.inf, 3.0]  # a list: the full path
    copy = store.copy()
    assert copy.has_non_finite("cell.temperature") and not copy.has_non_finite("particle.position")
    assert not copy["cell.temperature"].flags.writeable


def test_a_copy_is_independent_of_its_store():
    """The copy shares the read-only arrays; a write to either replaces its own entry only."""
    store = FieldStore({"cell": 2})
    store["cell.temperature"] = [1.0, 2.0]
    copy = store.copy()
    copy["cell.temperature"] = [5.0, np.nan]
    assert store["cell.temperature"].tolist() == [1.0, 2.0] and not store.has_non_finite("cell.temperature")
    assert copy.has_non_finite("cell.temperature")
    store.set_size("cell", 3, drop=True)
    assert "cell.temperature" in copy and copy.size("cell") == 2
