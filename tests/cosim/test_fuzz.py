"""Fuzz the command line with mutated versions of the shipped scenes.

Each mutation (a misspelt key, a wrong type, a zero / negative / NaN / infinite / huge value, a bad
path, a file that is not UTF-8, a bad ``--set``) of a shipped scene, shrunk to a couple of macro
steps, is given to ``cosim validate`` and to a tiny ``cosim run`` in a temporary folder, in-process
through :func:`cosim.cli.main`, each under a CPU-time limit (and a wall-time backstop). The claims:

* the exit status is 2 with exactly one short line on stderr (and a refused run writes no file), or 0;
* no traceback, ever;
* nothing is written outside the test's own folders: the repository is unchanged, the commands'
  temporary folder (a private ``TMPDIR`` inside the test's ``tmp_path``, inherited by any child
  process) is left empty, and the working folder holds only the scenes and what a run writes
  beside its ``-o`` target. Only paths this test's process tree writes are compared, so other
  processes writing to ``/tmp`` (or other tests to pytest's base folder) cannot trip the check.

The fast suite takes every mutation of the file's bytes, of whole sections, of ``--set`` and of ``-o``, and a sample of
:data:`FAST_SAMPLE` of the others (two commands each); ``-m slow`` runs them all. Specimens and meshes are built once per distinct input and copied (a packing is a pure
function of its inputs and seed), which keeps the sample within about a minute.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import random
import re
import signal
import sys
import tempfile
from pathlib import Path

import pytest
import tomli_w

import cosim.build
from cosim.cli import main
from cosim.scene import apply_overrides

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"

#: each scene shrunk to two macro steps (and the heat bar to a small, coarse mesh), no report
SHRINK = {
    "heat_diffusion_bar": ["mesh.resolution=8", "specimen.size=[0.01, 0.01, 0.02]", "time.end=2.0", "output.every=1",
                           "output.postprocess=''"],
    "pressure_diffusion_bar": ["time.end=5e-11", "output.postprocess=''"],
    "uniaxial_tension_bar": ["time.end=1e-4", "output.postprocess=''"],
}

#: the fast suite takes every mutation of a file's bytes, of sections, of --set and of -o, and this many of the
#: others (two commands each); -m slow takes them all
FAST_SAMPLE = 45

#: a mutation whose validate estimates a longer run than this [s] is a legitimate long run (the
#: estimate is the up-front answer to "will it hang?"); it is validated but not run
LONGEST_RUN = 10.0

#: CPU seconds one command may use: a tiny run of a shrunk scene uses a few (a hang that computes
#: runs into it); counted in the process's CPU time (ITIMER_PROF), so other jobs on a shared
#: machine cannot make a sound command time out
TIMEOUT = 60

#: wall seconds one command may take: the backstop for a hang that waits rather than computes,
#: ten times TIMEOUT so that a command slowed tenfold by a loaded machine still passes
WALL_TIMEOUT = 600

#: longest error line: the 160-character message plus "cosim: "
MAX_LINE = 170

BAD_NUMBERS = [0, -1, -1e-3, math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300]
BAD_TYPES = ["abc", True, [1, 2], {"x": 1}, ""]


def _leaves(node, prefix=()):
    """(path, value) of every leaf of nested tables (lists are leaves)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, (*prefix, k))
    else:
        yield prefix, node


def _tables(node, prefix=()):
    if isinstance(node, dict):
        yield prefix, node
        for k, v in node.items():
            yield from _tables(v, (*prefix, k))


def _misspell(word: str, rng: random.Random) -> str:
    if len(word) < 3:
        return word + "x"
    i = rng.randrange(len(word) - 1)
    edits = [word[:i] + word[i + 1:], word[:i] + word[i + 1] + word[i] + word[i + 2:], word[:i] + word[i] + word[i:]]
    return rng.choice([e for e in edits if e != word] or [word + "x"])


def _set(data, path, value):
    node = data
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _mutations(name: str, rng: random.Random):
    """(label, scene dict or None, text transform or None, extra argv) for one shipped scene."""
    base = tomllib.loads((SCENARIOS / f"{name}.toml").read_text())
    base = apply_overrides(base, SHRINK[name])
    leaves = list(_leaves(base))
    tables = [t for t in _tables(base) if t[0]]
    out = []
    for path, value in leaves:
        for bad in (BAD_NUMBERS if isinstance(value, (int, float)) and not isinstance(value, bool) else []) + BAD_TYPES:
            data = copy.deepcopy(base)
            _set(data, path, bad)
            out.append((f"{'.'.join(map(str, path))} = {bad!r}", data, None, []))
        if isinstance(value, list) and value and isinstance(value[0], (int, float)):
            for bad in (math.nan, 0, -1, 1e300):
                data = copy.deepcopy(base)
                _set(data, path, [bad] * len(value))
                out.append((f"{'.'.join(map(str, path))} = [{bad!r}, ...]", data, None, []))
        data = copy.deepcopy(base)  # a misspelt key
        parent = data
        for p in path[:-1]:
            parent = parent[p]
        if isinstance(path[-1], str):
            parent[_misspell(path[-1], rng)] = parent.pop(path[-1])
            out.append((f"misspelt {'.'.join(path)}", data, None, []))
        data = copy.deepcopy(base)  # a key removed
        parent = data
        for p in path[:-1]:
            parent = parent[p]
        parent.pop(path[-1])
        out.append((f"no {'.'.join(map(str, path))}", data, None, []))
    for path, _ in tables:
        data = copy.deepcopy(base)
        parent = data
        for p in path[:-1]:
            parent = parent[p]
        parent[_misspell(path[-1], rng)] = parent.pop(path[-1])
        out.append((f"misspelt table {'.'.join(path)}", data, None, []))
        data = copy.deepcopy(base)
        _set(data, path, 3)
        out.append((f"{'.'.join(path)} = 3 (not a table)", data, None, []))
    for section, value in [("fluids", {"water": {"density": 1000.0}}), ("prescribed", {"cell.temperature": 300.0}),
                           ("prescribed", {"particle.velocity": 0.0}), ("prescribed", {"cell.nothing": 1.0}),
                           ("output", {"postprocess": "no_such_module:report"}),
                           ("output", {"postprocess": "scenarios.heat_diffusion_bar:no_such_function"}),
                           ("output", {"file": "missing_folder/run.h5"}), ("output", {"file": "."}),
                           ("specimen", {"file": "no_such_packing.csv"}), ("specimen", {"n": 10**9}),
                           ("specimen", {"size": [1.0, 1.0, 1.0]}), ("mesh", {"structured": [10_000, 10_000, 10_000]}),
                           ("mesh", {"structured": [0, 1, 1]}), ("time", {"end": 1e300}), ("coupling", {"dt": 1e-30})]:
        data = copy.deepcopy(base)
        data.setdefault(section, {}).update(value)
        out.append((f"[{section}] {value}", data, None, []))
    texts = [("a latin-1 degree sign", lambda b: b + "# 20 \xb0C\n".encode("latin-1")),
             ("binary junk", lambda b: bytes(rng.randrange(256) for _ in range(200))),
             ("a NUL byte", lambda b: b[:10] + b"\x00" + b[10:]), ("empty", lambda b: b""),
             ("UTF-16", lambda b: b.decode().encode("utf-16")), ("a huge literal", lambda b: b + b"\n[time]\nend = 1e999\n"),
             ("truncated", lambda b: b[: len(b) // 2]), ("inf literal", lambda b: b.replace(b"[coupling]", b"[coupling]\nsafety = inf"))]
    for label, transform in texts:
        out.append((label, base, transform, []))
    sets = ["coupling.dt", "=1", "coupling..dt=1", "coupling=3", "time.end.x=1", "specimen.size=[1e999, 1, 1]",
            "mesh.structured=[0, 0, 0]", "coupling.dt=@@@", "output.fields=['cell.nothing']", "coupling.order=['x']",
            "specimen.porosity=nan", "materials.x.density=-1", "time.end=-inf"]
    for item in sets:
        out.append((f"--set {item}", base, None, ["--set", item]))
    out.append(("-o a folder", base, None, ["-o", "."]))
    out.append(("-o a missing folder", base, None, ["-o", "nowhere/run.h5"]))
    return out


def _all_mutations():
    rng = random.Random(15)
    cases = []
    for name in sorted(SHRINK):
        cases += [(name, *m) for m in _mutations(name, rng)]
    return cases


class CommandTimedOut(BaseException):
    """Not an Exception: the command line must not be able to catch it."""


def _on_alarm(signum, frame):
    raise CommandTimedOut("CPU" if signum == signal.SIGPROF else "wall")


def _invoke(argv):
    err, out = io.StringIO(), io.StringIO()
    previous = signal.signal(signal.SIGALRM, _on_alarm), signal.signal(signal.SIGPROF, _on_alarm)
    signal.setitimer(signal.ITIMER_PROF, TIMEOUT)
    signal.alarm(WALL_TIMEOUT)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                code = main(argv)
            except SystemExit as stop:  # argparse's own usage errors
                code = stop.code
    except CommandTimedOut as stop:
        limit = f"{TIMEOUT} s of CPU" if str(stop) == "CPU" else f"{WALL_TIMEOUT} s of wall time"
        pytest.fail(f"timed out after {limit}: cosim {' '.join(argv)}")
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous[0])
        signal.signal(signal.SIGPROF, previous[1])
    return code, out.getvalue(), err.getvalue()


def _snapshot(folder: Path):
    """(path, size, mtime) of every file under ``folder`` but caches."""
    rows = set()
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = [d for d in dirnames if d not in (".git", "__pycache__", ".pytest_cache")]
        for f in filenames:
            p = os.path.join(dirpath, f)
            with contextlib.suppress(OSError):
                st = os.stat(p)
                rows.add((p, st.st_size, st.st_mtime_ns))
    return rows


@pytest.fixture
def built_once(monkeypatch):
    """Build each distinct specimen and mesh once; hand out copies (they are pure functions of their inputs)."""
    cache = {}

    def cached(function, key_of):
        def wrapper(*args, **kwargs):
            key = (function.__name__, key_of(*args, **kwargs))
            if key not in cache:
                try:
                    cache[key] = ("ok", function(*args, **kwargs))
                except Exception as err:  # the same inputs fail the same way
                    cache[key] = ("err", err)
            kind, value = cache[key]
            if kind == "err":
                raise value
            return copy.deepcopy(value)
        return wrapper

    import cosim.mesh

    monkeypatch.setattr(cosim.build, "build_specimen",
                        cached(cosim.build.build_specimen, lambda s: (s.specimen.model_dump_json(), len(s.materials))))
    monkeypatch.setattr(cosim.mesh, "build_mesh", cached(cosim.mesh.build_mesh, lambda spec, res, **kw: (
        spec.positions.tobytes(), spec.radii.tobytes(), spec.box.tobytes(), res, tuple(sorted(kw.items())))))


def _check(label, command, argv, code, out, err, target: Path, existed: bool):
    where = f"[{label}] cosim {command}: exit {code}; stderr {err!r}"
    assert "Traceback" not in err + out, where
    assert code in (0, 2), where
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("cosim: ") and len(lines[0]) <= MAX_LINE, where
        if command == "run" and not existed:
            assert not target.exists(), f"{where}: a refused run wrote {target}"


def _estimated_wall(validate_out: str) -> float:
    """The wall time [s] of validate's estimate line (0 if none: validate refused the scene)."""
    match = re.search(r"about ([0-9.e+-]+) (s|min|h|days) wall time", validate_out)
    if not match:
        return 0.0
    return float(match.group(1)) * {"s": 1.0, "min": 60.0, "h": 3600.0, "days": 86400.0}[match.group(2)]


def _is_fast_kind(case) -> bool:
    name, label, data, transform, extra = case
    return transform is not None or bool(extra) or label.startswith("[")  # bytes, argv, whole sections


def _private_temp(tmp_path, monkeypatch) -> Path:
    """A fresh folder as the process's (and its children's) temporary folder."""
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setenv("TMPDIR", str(private))
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    return private


def _stray_files(work: Path, stems) -> list[str]:
    """Files in ``work`` that are neither a scene nor written beside a scene's own target
    (``<stem>.h5``, ``<stem>.partial.h5``, ``<stem>.xdmf``, ...)."""
    stray = []
    for path in work.rglob("*"):
        if path.is_file() and path.name.split(".")[0] not in stems:
            stray.append(str(path.relative_to(work)))
    return stray


def _fuzz(cases, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    private = _private_temp(tmp_path, monkeypatch)
    before_repo = _snapshot(ROOT)
    stems = set()
    for i, (name, label, data, transform, extra) in enumerate(cases):
        scene = work / f"{name}_{i}.toml"
        stems.add(scene.stem)
        raw = tomli_w.dumps(data).encode() if data is not None else b""
        scene.write_bytes(transform(raw) if transform else raw)
        target = work / (extra[1] if extra[:1] == ["-o"] else f"{name}_{i}.h5")
        for command in ("validate", "run"):
            if command == "run" and _estimated_wall(out) > LONGEST_RUN:
                continue
            existed = target.exists()
            argv = [command, str(scene), *extra]
            if command == "run":
                argv += ["--no-progress"] + ([] if "-o" in extra else ["-o", str(target)])
            code, out, err = _invoke(argv)
            _check(label, command, argv, code, out, err, target, existed)
    changed = sorted(p for p, *_ in _snapshot(ROOT) ^ before_repo)
    assert not changed, f"files in the repository changed (by a command, or edited meanwhile): {changed[:5]}"
    assert not os.listdir(private), f"left in the temporary folder: {sorted(os.listdir(private))[:5]}"
    stray = _stray_files(work, stems)
    assert not stray, f"written beside no target: {stray[:5]}"


def test_fuzz_sample(tmp_path, monkeypatch, built_once):
    cases = _all_mutations()
    assert len(cases) > 300  # a few hundred mutations of the three shipped scenes
    always = [c for c in cases if _is_fast_kind(c)]
    sample = always + random.Random(2026).sample([c for c in cases if not _is_fast_kind(c)], FAST_SAMPLE)
    _fuzz(sample, tmp_path, monkeypatch)


@pytest.mark.slow
def test_fuzz_all(tmp_path, monkeypatch, built_once):
    _fuzz(_all_mutations(), tmp_path, monkeypatch)


@pytest.mark.parametrize("leak, message", [
    (lambda: tempfile.mkstemp(suffix=".h5"), "left in the temporary folder"),  # a temp file not removed
    (lambda: Path("stray.h5").write_bytes(b"x"), "written beside no target"),  # an output beside no -o target
], ids=["temporary file", "stray output"])
def test_the_write_checks_catch_a_command_that_leaves_a_file(tmp_path, monkeypatch, leak, message):
    # a stand-in for the command line that refuses the scene properly but leaves a file behind
    def leaky_main(argv):
        leak()
        print("cosim: refused", file=sys.stderr)
        return 2

    monkeypatch.setattr(sys.modules[__name__], "main", leaky_main)
    case = next(c for c in _all_mutations() if c[1] == "empty")
    with pytest.raises(AssertionError, match=message):
        _fuzz([case], tmp_path, monkeypatch)
