"""Bad input and faults through the ``leafsurf`` command line never end in a traceback, a
runaway or a half-written file (issue #18).

Each case runs the CLI (a subprocess where the exit code and stderr of the real command
matter, ``main(argv)`` in-process otherwise) and checks the exit code, the message (it names
the option or the file, and says why) and that nothing was left behind. Faults are real: a
subprocess SIGKILLs itself in the middle of a write. Limits are checked before the work, so
every refused case returns at once; the per-user library is a temporary directory
(``LEAFSURF_LIBRARY``, set by conftest.py and per test here).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from common import refused_in_one_line as _refused
from common import scan_path
from leafsurf import LeafsurfError, LimitError
from leafsurf.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHOOT = ROOT / "lsystem_examples" / "soybean_shoot.py"
BUNDLED = ROOT / "leafsurf" / "data" / "templates"


def _run(*args, cwd=None, env=None, timeout=300):
    full = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    return subprocess.run([sys.executable, "-m", "leafsurf.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=full, timeout=timeout)


def _one_error(res, *words, code=1):
    """A failed command: exit ``code``, no traceback, an error naming every word."""
    assert res.returncode == code, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr, res.stderr
    assert "error: " in res.stderr
    for w in words:
        assert w in res.stderr, (w, res.stderr)


def _usage_error(capsys, argv, *words):
    """``main(argv)`` refuses an option value as argparse does (exit 2), naming it."""
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    for w in words:
        assert w in err, (w, err)
    return err


def _names(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


# --------------------------------------------------------------------------- 1. table
def test_table_reads_every_scan_before_any_fit(tmp_path):
    small = tmp_path / "small.xyz"
    np.savetxt(small, np.random.default_rng(0).normal(size=(11, 3)))
    res = _run("table", scan_path("soybean_ando_1"), tmp_path / "missing.xyz", small,
               "--accuracies", "5%", "--methods", "lin", cwd=tmp_path)
    _one_error(res, "missing.xyz: no such file", "small.xyz: only 11 points",
               "a fit needs at least 13", "2 of 3 scan(s)", "nothing was fitted")
    assert res.stdout == ""                       # no table: nothing was fitted
    assert _names(tmp_path) == ["small.xyz"]


# --------------------------------------------------------------------------- 2. outputs
def _outputs_cases(tmp_path):
    d = tmp_path / "adir"
    d.mkdir()
    f = tmp_path / "afile"
    f.write_text("x")
    fit = ["fit", "sample:soybean_ando_1"]
    place = ["place", "soybean", "--length", "40"]
    canopy = ["canopy", SHOOT]
    return [
        (fit + ["-o", d], ["-o", "adir is a directory"]),
        (fit + ["--report", d], ["--report", "is a directory"]),
        (fit + ["-o", tmp_path / "fit.txt"], ["-o", ".json", "fit.txt"]),
        (fit + ["-o", f / "sub" / "fit.json"], ["-o", "afile is not a directory"]),
        (fit + ["--report", tmp_path / "r.svg"], ["--report", ".png"]),
        (place + ["-o", d], ["-o", "is a directory"]),
        (place + ["-o", tmp_path / "leaf.xyz"], ["-o", ".usda", ".glb", "leaf.xyz"]),
        (place + ["-o", tmp_path / "leaf.usda", "--png", d], ["--png", "is a directory"]),
        (canopy + ["-o", tmp_path / "c.json"], ["-o", ".usdc", ".can", "c.json"]),
        (canopy + ["-o", tmp_path / "c.usdc", "--png", tmp_path / "c.jpg"], ["--png"]),
        (["light", tmp_path / "c.usdc", "--sun", "60,0", "-o", tmp_path / "l.txt"],
         ["-o", ".csv"]),
        (["guide", "soybean", "-o", d], ["-o", "is a directory"]),
        (["guide", "soybean", "-o", tmp_path / "g.csv", "--figure", tmp_path / "g.pdf"],
         ["--figure", ".png"]),
        (["library", "show", "soybean", "-o", d], ["-o", "is a directory"]),
    ]


def test_outputs_refused_before_the_work(tmp_path, capsys):
    for argv, words in _outputs_cases(tmp_path):
        rc = main([str(a) for a in argv])
        err = capsys.readouterr().err
        assert rc == 1, (argv, err)
        assert err.startswith("leafsurf: error: ") and len(err.strip().splitlines()) == 1, err
        for w in words:
            assert w in err, (argv, w, err)
    assert _names(tmp_path) == ["adir", "afile"]
    assert _names(tmp_path / "adir") == []


def test_output_directory_refused_at_once_in_a_subprocess(tmp_path):
    """The issue's case: ``-o`` naming a directory failed after the whole fit with
    "[Errno 21] Is a directory: '.../.odir.mougmk1i.tmp'"."""
    (tmp_path / "odir").mkdir()
    res = _run("fit", "sample:soybean_ando_1", "-o", "odir", cwd=tmp_path)
    _one_error(res, "-o: odir is a directory")
    assert res.stdout == "" and _names(tmp_path / "odir") == []
    unwritable = Path("/proc/leafsurf-test/fit.json")          # no one can write there
    res = _run("fit", "sample:soybean_ando_1", "-o", unwritable, cwd=tmp_path)
    _one_error(res, "-o: cannot write /proc/leafsurf-test/fit.json")


# --------------------------------------------------------------------------- 3. option values
@pytest.mark.parametrize("argv, option, words", [
    (["place", "soybean", "--length", "40", "--bending", "abc", "-o", "x.usda"], "--bending",
     ["keep, remove or a finite number", "'abc'"]),
    (["place", "soybean", "--length", "nan", "-o", "x.usda"], "--length", ["positive"]),
    (["place", "soybean", "--length", "40", "--resolution", "0", "-o", "x.usda"],
     "--resolution", ["integer >= 1"]),
    (["place", "soybean", "--length", "40", "--bend", "inf", "-o", "x.usda"], "--bend",
     ["droop"]),
    (["light", "c.usdc", "--sun", "nan,0", "-o", "l.csv"], "--sun", ["ELEVATION,AZIMUTH"]),
    (["light", "c.usdc", "--sun", "60", "-o", "l.csv"], "--sun", ["2 finite numbers"]),
    (["light", "c.usdc", "--sun", "60,0", "--rays", "-5", "-o", "l.csv"], "--rays",
     ["integer >= 1"]),
    (["canopy", "m.py", "--spacing", "nan", "-o", "c.usdc"], "--spacing",
     ["positive", "metres between plants"]),
    (["canopy", "m.py", "--row-spacing", "0", "-o", "c.usdc"], "--row-spacing", ["positive"]),
    (["canopy", "m.py", "--rows", "0", "-o", "c.usdc"], "--rows", ["integer >= 1"]),
    (["canopy", "m.py", "--rows", "two", "-o", "c.usdc"], "--rows", ["'two'"]),
    (["canopy", "m.py", "--plants", "0", "-o", "c.usdc"], "--plants", ["number of plants"]),
    (["canopy", "m.py", "--plants", "1e3", "-o", "c.usdc"], "--plants", ["integer"]),
    (["canopy", "m.py", "--age", "-1", "-o", "c.usdc"], "--age", ["derivation steps"]),
    (["fit", "s.xyz", "-k", "0"], "-k", ["greedy step"]),
    (["fit", "s.xyz", "--max-points", "x"], "--max-points", ["budget"]),
    (["fit", "s.xyz", "--base", "1,2"], "--base", ["3 finite numbers", "X,Y,Z"]),
    (["fit", "s.xyz", "--base", "1,nan,3"], "--base", ["3 finite numbers"]),
    (["guide", "soybean", "-n", "0", "-o", "g.csv"], "-n", ["number of locations"]),
])
def test_bad_option_values_name_the_option(tmp_path, capsys, argv, option, words):
    err = _usage_error(capsys, argv, f"argument {option}", *words)
    assert "could not convert" not in err and "invalid" not in err


def test_negative_comma_values_are_values(tmp_path, capsys):
    """``--sun -10,0`` was taken by argparse for an option ("expected one argument")."""
    from leafsurf.cli._common import negative_values_joined

    assert negative_values_joined(["light", "c", "--sun", "-10,0", "--rays", "-5"]) == \
        ["light", "c", "--sun=-10,0", "--rays", "-5"]
    leaf = tmp_path / "leaf.usda"
    assert main(["place", "soybean", "--length", "40", "-o", str(leaf)]) == 0
    # parsed; a sun below the horizon is refused naming the option and saying why
    _usage_error(capsys, ["light", leaf, "--sun", "-10,0", "-o", tmp_path / "l.csv"],
                 "argument --sun", "below the horizon", "'-10,0'")
    assert main(["light", str(leaf), "--sun", "30,-45", "--rays", "2000",
                 "-o", str(tmp_path / "l.csv")]) == 0
    assert "intercept" in capsys.readouterr().out
    _usage_error(capsys, ["fit", "s.xyz", "--base", "-1,-2,-3e1", "-k", "-1"], "argument -k")


# --------------------------------------------------------------------------- 4. CLI wording
def test_library_messages_worded_for_the_cli(tmp_path):
    from leafsurf import FittingError, fit_leaf
    from leafsurf._errors import cli_wording
    import leafsurf.fitting.midrib  # noqa: F401  (registers its base= hint)

    res = _run("fit", scan_path("sugarbeet_ando_2"), "--frame", "plane", "--rule", "max",
               "-o", "o.json", cwd=tmp_path)
    _one_error(res, "sugarbeet_ando_2.xyz", "folds", "use the midrib frame (--frame midrib)")
    assert "frame='midrib'" not in res.stderr and _names(tmp_path) == []
    with pytest.raises(FittingError, match=r"\(frame='midrib'\)"):          # the Python API
        fit_leaf(scan_path("sugarbeet_ando_2"), frame="plane", rule="max")
    reason = "AMBIGUOUS, nearly symmetric: name the base with base=(x, y, z)"
    assert cli_wording(reason) == "AMBIGUOUS, nearly symmetric: name the base with --base X,Y,Z"


# --------------------------------------------------------------------------- 5. converged
def test_unmet_stop_rule_warns_on_stderr_with_and_without_json(tmp_path, capsys):
    args = ("fit", "sample:soybean_ando_1", "--rule", "max", "--max-points", "40")
    res = _run(*args, "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    s = json.loads(res.stdout)
    assert s["converged"] is False
    assert "leafsurf: warning:" in res.stderr and "stop rule 'max' was not met" in res.stderr
    assert "--max-points 40" in res.stderr
    # --json carries the frame, the noise estimate, the petiole, whether the base was ambiguous
    assert s["frame"]["name"] == "plane" and "height field" in s["frame"]["reason"]
    assert s["noise"]["rms"] > 0 and 0 < s["noise"]["sigma_percent"] < 100
    assert "petiole" in s and s["base_ambiguous"] is False
    assert main(list(args)) == 0
    out, err = capsys.readouterr()
    assert "NOT met" in out and "stop rule 'max' was not met" in err
    # a fit that meets it says nothing on stderr
    assert main(["fit", "sample:soybean_ando_1", "--accuracy", "5%", "--rule", "max",
                 "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["converged"] is True and "warning" not in err


# --------------------------------------------------------------------------- 6. limits
def test_canopy_flatten_needs_usd_output(tmp_path, capsys, monkeypatch):
    """--flatten with .ply/.glb/.obj/.can built the whole canopy and then crashed with a
    TypeError from the mesh writer; it is refused before the model is even loaded."""
    import time

    monkeypatch.chdir(tmp_path)
    for name in ("c.ply", "c.glb", "c.obj", "c.can"):
        t0 = time.perf_counter()
        _refused(capsys, ["canopy", tmp_path / "missing.py", "--flatten", "-o", name],
                 "--flatten: USD output only (.usda/.usdc/.usd)", name)
        assert time.perf_counter() - t0 < 5
    assert _names(tmp_path) == []


def test_limits_checked_before_the_work(tmp_path, capsys, monkeypatch):
    # the runaways, through the command as a user runs it
    res = _run("canopy", SHOOT, "--plants", "10000000", "-o", "c.usdc", cwd=tmp_path)
    _one_error(res, "--plants 10000000", "limit of 100,000", "LEAFSURF_LIMIT_PLANTS=10000000")
    res = _run("fit", "sample:soybean_ando_1", "--accuracy", "1e-9%", "-o", "f.json",
               cwd=tmp_path)
    _one_error(res, "--accuracy 1e-9%", "floor of 0.01%", "LEAFSURF_LIMIT_MIN_ACCURACY=1e-11")
    monkeypatch.chdir(tmp_path)
    _refused(capsys, ["place", "soybean", "--length", "40", "--resolution", "100000",
                      "-o", "x.usda"],
             "--resolution 100000", "soybean_ando_1.xyz", "145 triangles",
             "limit of 5,000,000", "LEAFSURF_LIMIT_TRIANGLES=")
    _refused(capsys, ["fit", "sample:soybean_ando_1", "--max-points", "10000000"],
             "--max-points 10000000", "LEAFSURF_LIMIT_FIT_POINTS=")
    _refused(capsys, ["light", "c.usdc", "--sky", "uoc", "--rays", "1000000000", "-o", "l.csv"],
             "--rays 1000000000", "LEAFSURF_LIMIT_RAYS=")
    _refused(capsys, ["table", "sample:soybean_ando_1", "--accuracies", "5%", "1e-7"],
             "--accuracies 1e-7", "floor")
    # plants x leaves, found once the model is grown, and the memory estimate
    monkeypatch.setenv("LEAFSURF_LIMIT_LEAVES", "20")
    _refused(capsys, ["canopy", SHOOT, "--plants", "3", "-o", "c.usdc"],
             "--plants 3 of soybean_shoot", "leaves each", "limit of 20",
             "LEAFSURF_LIMIT_LEAVES=")
    monkeypatch.delenv("LEAFSURF_LIMIT_LEAVES")
    monkeypatch.setenv("LEAFSURF_LIMIT_MEMORY_FRACTION", "1e-12")
    _refused(capsys, ["canopy", SHOOT, "--plants", "3", "-o", "c.usdc"],
             "GiB of memory", "available", "LEAFSURF_LIMIT_MEMORY_FRACTION=")
    monkeypatch.delenv("LEAFSURF_LIMIT_MEMORY_FRACTION")
    monkeypatch.setenv("LEAFSURF_LIMIT_PLANTS", "lots")
    _refused(capsys, ["canopy", SHOOT, "-o", "c.usdc"],
             "LEAFSURF_LIMIT_PLANTS: expected a positive number, got 'lots'")
    monkeypatch.delenv("LEAFSURF_LIMIT_PLANTS")
    assert _names(tmp_path) == []
    # raised, the same request goes on
    monkeypatch.setenv("LEAFSURF_LIMIT_TRIANGLES", "600")
    assert main(["place", "soybean", "--length", "40", "--resolution", "2", "-o", "x.usda"]) == 0
    assert _names(tmp_path) == ["x.usda"]


def test_limits_module():
    from leafsurf._limits import LIMITS, available_memory, check_limit, limit

    assert check_limit("plants", 10, what="x") == 10
    with pytest.raises(LimitError, match="LEAFSURF_LIMIT_PLANTS=200001") as exc:
        check_limit("plants", 200_001, what="plants=200001")
    assert exc.value.limit == "plants" and isinstance(exc.value, LeafsurfError)
    assert all(limit(n) == lim.default for n, lim in LIMITS.items()
               if lim.env not in os.environ)
    mem = available_memory()
    assert mem is None or mem > 2**20


# --------------------------------------------------------------------------- 7, 8. library add
def test_library_add_uses_the_user_library_and_reports_each_failure(tmp_path):
    user = tmp_path / "user-lib"
    env = {"LEAFSURF_LIBRARY": str(user)}
    (tmp_path / "small.xyz").write_text("1 2 3\n4 5 6\n7 8 1\n2 2 2\n")
    before = sorted(p.name for p in (BUNDLED / "soybean").iterdir())
    # a leaf of the bundled scan's name (not its bytes: the bundled scan itself is not
    # stored again beside its bundled template)
    from leafsurf.data import sample_scan

    lines = sample_scan("soybean_ando_1").read_text().splitlines(keepends=True)
    (tmp_path / "soybean_ando_1.xyz").write_text("".join(lines[:-1]))
    res = _run("library", "add", "soybean_ando_1.xyz", "missing.xyz", "small.xyz",
               "--species", "soybean", "--method", "lin", "--accuracy", "5%", "--units", "mm",
               cwd=tmp_path, env=env)       # (in mm, as the bundled soybean templates are)
    _one_error(res, "missing.xyz: no such file", "small.xyz", "1 of 3 scans added")
    assert len([ln for ln in res.stderr.splitlines() if "error:" in ln]) == 2
    # the good scan went into the per-user library; the bundled one is untouched
    assert sorted(p.name for p in (BUNDLED / "soybean").iterdir()) == before
    stored = sorted(p.name for p in (user / "soybean").iterdir())
    assert stored == ["_species.json", "soybean_ando_1-2.json"], stored
    assert f"-> {user}/soybean/soybean_ando_1-2.json (soybean)" in res.stdout
    # both are read: the user's template and the bundled ones
    res = _run("library", "list", "--species", "soybean", "--json", env=env)
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)
    names = [r["name"] for r in rows]
    assert names == ["soybean_ando_1", "soybean_ando_1-2", "soybean_ando_2", "soybean_ando_3",
                     "soybean_ando_4"]
    # each says which library it is in, in the table too
    assert [r["bundled"] for r in rows] == [True, False, True, True, True]
    assert rows[1]["library"] == str(user)
    res = _run("library", "list", "--species", "soybean", env=env)
    lines = res.stdout.splitlines()
    assert " own " in lines[2] and " bundled " in lines[1] and lines[-1] == f"(own: {user})"
    # every scan bad: nothing is created
    res = _run("library", "add", "missing.xyz", "--species", "x", "--library", "new",
               cwd=tmp_path, env=env)
    _one_error(res, "missing.xyz")
    assert not (tmp_path / "new").exists()


def test_add_scans_skip_in_python(tmp_path):
    from leafsurf import SkippedScanWarning
    from leafsurf.library.store import add_scans

    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2 3\n4 5 x\n")
    with pytest.warns(SkippedScanWarning) as rec:
        lib, names = add_scans(tmp_path / "lib", [bad, tmp_path / "none.xyz"], "soybean",
                               errors="skip")
    assert lib is None and names == [None, None] and not (tmp_path / "lib").exists()
    assert [w.message.path for w in rec] == [str(bad), str(tmp_path / "none.xyz")]
    assert "bad.xyz, line 2" in str(rec[0].message) and "no such file" in str(rec[1].message)
    with pytest.raises(LeafsurfError, match="bad.xyz"):
        add_scans(tmp_path / "lib", [bad], "soybean")
    with pytest.raises(ValueError, match="errors"):
        add_scans(tmp_path / "lib", [bad], "soybean", errors="ignore")


# --------------------------------------------------------------------------- 9. library errors
def _broken_library(tmp_path) -> Path:
    lib = tmp_path / "lib"
    (lib / "soybean").mkdir(parents=True)
    (lib / "library.json").write_text('{"format": "leafsurf-library", "version": 1}')
    (lib / "soybean" / "_species.json").write_text('{"species": "soybean"}')
    good = json.loads((BUNDLED / "soybean" / "soybean_ando_1.json").read_text())
    (lib / "soybean" / "good.json").write_text(json.dumps(good))
    nan = json.loads(json.dumps(good))
    nan["relief"]["vertices"][3][2] = float("nan")
    (lib / "soybean" / "withnan.json").write_text(json.dumps(nan))
    tri = json.loads(json.dumps(good))
    tri["relief"]["triangles"][0][1] = 5000
    (lib / "soybean" / "badtri.json").write_text(json.dumps(tri))
    length = json.loads(json.dumps(good))
    length["length"] = float("nan")
    (lib / "soybean" / "nanlength.json").write_text(json.dumps(length))
    (lib / "soybean" / "binary.json").write_bytes(bytes(range(256)) * 4)
    return lib


def test_library_errors_name_the_file(tmp_path):
    lib = _broken_library(tmp_path)
    d = lib / "soybean"
    res = _run("library", "list", "--library", lib)
    _one_error(res, f"{d / 'withnan.json'}: malformed template: relief.vertices: 1 non-finite",
               f"{d / 'badtri.json'}: malformed template: relief.triangles", "5000",
               f"{d / 'nanlength.json'}: malformed template: length",
               f"{d / 'binary.json'}: not a text (JSON) file")
    assert "good " in res.stdout and "nan" not in res.stdout        # the good one is listed
    for argv in (["library", "show", "soybean", "--library", lib, "-o", tmp_path / "m.png"],
                 ["guide", "soybean", "--library", lib, "-o", tmp_path / "g.csv"],
                 ["place", "soybean", "--library", lib, "--template", "withnan",
                  "--length", 40, "-o", tmp_path / "x.usda"]):
        res = _run(*argv)
        _one_error(res, str(d), "malformed template" if "withnan" in argv else str(d))
    res = _run("place", "soybean", "--library", lib, "--template", "binary", "--length", 40,
               "-o", tmp_path / "x.usda")
    _one_error(res, str(d / "binary.json"), "not a text (JSON) file")
    assert _names(tmp_path) == ["lib"]


# --------------------------------------------------------------------------- 10. SIGKILL
_KILLED_WRITE = textwrap.dedent("""
    import os, signal, sys
    from leafsurf._atomic import atomic_write
    with atomic_write(sys.argv[1]) as fh:
        fh.write('{"half": ')
        fh.flush()
        os.kill(os.getpid(), signal.SIGKILL)
""")

_KILLED_USD = textwrap.dedent("""
    import os, signal, sys
    import trimesh
    from leafsurf.export import _atomic_path
    from leafsurf.export.usd import write_usd
    with _atomic_path(sys.argv[1]) as tmp:
        write_usd(tmp, [trimesh.creation.icosphere()])
        os.kill(os.getpid(), signal.SIGKILL)
""")

_KILLED_SPECIES = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from leafsurf._atomic import atomic_write
    root = Path(sys.argv[1])
    tmp = root / f".new-species.pid{os.getpid()}.new"
    tmp.mkdir()
    with atomic_write(tmp / "_species.json") as fh:
        fh.write("{}")
    with atomic_write(root / "soybean" / "soybean_ando_4-2.json") as fh:
        fh.write("{")
        fh.flush()
        os.kill(os.getpid(), signal.SIGKILL)
""")


def _killed(script: str, target) -> int:
    proc = subprocess.run([sys.executable, "-c", script, str(target)], timeout=120,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    return proc


def test_sigkill_leaves_temporaries_that_the_next_write_removes(tmp_path, capsys):
    from leafsurf._atomic import atomic_write, stale_temporaries

    out = tmp_path / "out.json"
    _killed(_KILLED_WRITE, out)
    left = _names(tmp_path)
    assert len(left) == 1 and left[0].startswith(".out.json.pid") and left[0].endswith(".tmp")
    assert not out.exists()                               # never half-written
    assert [Path(p).name for p in stale_temporaries(out)] == left
    # a temporary being written by a live process is not stale
    with atomic_write(out) as fh:
        assert len(_names(tmp_path)) == 1 and stale_temporaries(out) == []
        fh.write("{}")
    assert _names(tmp_path) == ["out.json"] and out.read_text() == "{}"
    # through the CLI: a killed write of the same figure is cleaned up by the next one
    rep = tmp_path / "r.png"
    _killed(_KILLED_WRITE, rep)
    assert any(n.startswith(".r.png.pid") for n in _names(tmp_path))
    assert main(["library", "show", "soybean", "-o", str(rep)]) == 0
    assert _names(tmp_path) == ["out.json", "r.png"]


def test_sigkill_during_a_usd_write(tmp_path):
    from leafsurf.export.usd import write_usd
    import trimesh

    big = tmp_path / "big.usdc"
    _killed(_KILLED_USD, big)
    left = _names(tmp_path)
    assert len(left) == 1 and left[0].startswith(".big.usdc.pid") and ".tmp" in left[0]
    write_usd(big, [trimesh.creation.box()])
    assert _names(tmp_path) == ["big.usdc"]


def test_sigkill_in_a_library_is_reported_and_cleaned(tmp_path):
    from leafsurf.library.store import Library

    root = tmp_path / "lib"
    lib = Library(root)
    lib.add(Library.bundled().load("soybean", "soybean_ando_4"))
    _killed(_KILLED_SPECIES, root)
    stale = sorted(p.name for p in lib.temporaries())
    assert len(stale) == 2, stale
    assert any(n.startswith(".new-species.pid") and n.endswith(".new") for n in stale)
    assert any(n.startswith(".soybean_ando_4-2.json.pid") for n in stale)
    assert lib.names("soybean") == ["soybean_ando_4"] and len(lib) == 1
    res = _run("library", "list", "--library", root)
    assert res.returncode == 0, res.stderr
    assert "2 leftover temporaries of interrupted writes" in res.stderr
    assert ".soybean_ando_4-2.json.pid" in res.stderr
    # the header, soybean_ando_4 and the line naming the library
    assert len(res.stdout.splitlines()) == 3 and res.stdout.splitlines()[2].startswith("(own: ")
    name = lib.add(Library.bundled().load("soybean", "soybean_ando_4"))
    assert name == "soybean_ando_4-2" and lib.temporaries() == []
    assert [n for n in _names(root) if n != ".lock"] == ["library.json", "soybean"]
    assert _names(root / "soybean") == ["_species.json", "soybean_ando_4-2.json",
                                        "soybean_ando_4.json"]


# --------------------------------------------------------------------------- units from files
def test_units_a_file_declares_are_checked_by_fit_and_library_add(tmp_path, capsys):
    """A PLY whose header comment says 'units px' is refused by fit (it fitted and wrote a
    fit file load_fit refused) and by library add (it stored "units": "px"), naming the
    file and the comment; spelled-out units are stored keyed, as --units' are."""
    import plyfile

    pts = np.loadtxt(scan_path("soybean_ando_1"))

    def ply(name, comment):
        vertex = np.empty(len(pts), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
        for i, c in enumerate("xyz"):
            vertex[c] = pts[:, i]
        plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")],
                        comments=[comment]).write(str(tmp_path / name))
        return str(tmp_path / name)

    px, spelled = ply("px.ply", "units px"), ply("mm.ply", "units millimetres")
    out = tmp_path / "f.json"
    assert main(["fit", px, "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"{px}: units 'px' (from the PLY header's comment 'units px') is not a length " \
           "unit leafsurf knows" in err and "--units mm" in err
    assert not out.exists()
    lib = tmp_path / "lib"
    assert main(["library", "add", px, "--species", "s", "--library", str(lib),
                 "--accuracy", "5%"]) == 1
    assert "units 'px'" in capsys.readouterr().err
    assert not lib.exists() or not list(lib.glob("s/*.json"))
    assert main(["library", "add", spelled, "--species", "s", "--library", str(lib),
                 "--accuracy", "5%"]) == 0
    (template,) = [p for p in lib.glob("s/*.json") if not p.name.startswith("_")]
    assert json.loads(template.read_text())["units"] == "mm"


def test_outputs_with_an_unexpanded_tilde_go_home(tmp_path, capsys, monkeypatch):
    """``--output=~/x/f.json`` (no shell expands '~' after '='): the path checked before the
    work is the one written and printed, in $HOME; nothing is made under ./~ (the fit ran,
    then failed naming a temporary file and left a '~' directory tree)."""
    home, cwd = tmp_path / "home", tmp_path / "cwd"
    home.mkdir()
    cwd.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(cwd)
    assert main(["fit", scan_path("soybean_ando_1"), "--accuracy", "5%", "--rule", "max",
                 "--output=~/x/f.json", "--report=~/x/r.png", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["output"] == str(home / "x" / "f.json")
    assert summary["report"] == str(home / "x" / "r.png")
    assert _names(home / "x") == ["f.json", "r.png"] and _names(cwd) == []
    assert main(["fit", scan_path("soybean_ando_1"), "--accuracy", "5%", "--rule", "max",
                 "-o", "~/y/f.json"]) == 0
    assert f"fit: {home / 'y' / 'f.json'}" in capsys.readouterr().out
    assert _names(cwd) == []


def test_small_messages_say_what_is_true(tmp_path, capsys, monkeypatch):
    """table's --accuracies names itself (it said 'accuracy:'); a folder given as the scan
    is said to be one (it was 'unknown scan format (no extension)'); a flat leaf's noise
    is not 'nan%' of its z-range of 0."""
    monkeypatch.chdir(tmp_path)
    _refused(capsys, ["table", "sample:soybean_ando_1", "--accuracies", "0"],
             "--accuracies: must be in (0, 100%], got '0'")
    (tmp_path / "scans").mkdir()
    _refused(capsys, ["fit", "scans"], "scans: is a directory, not a scan file")
    xy = np.random.default_rng(0).uniform(0, 10, (500, 2))
    np.savetxt(tmp_path / "flat.xyz", np.column_stack([xy, np.zeros(len(xy))]))
    assert main(["fit", "flat.xyz"]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out
    assert "noise estimate: RMS 0 (the z-range is 0: a flat leaf), robust sigma 0\n" in out


def test_light_sky_n_and_the_sun_checked_before_any_work(tmp_path, capsys):
    """--sky-n has a limit (LEAFSURF_LIMIT_SKY_DIRECTIONS) checked before the canopy is
    read; an azimuth beyond [-360, 360] is refused; a directory is named as one."""
    out = tmp_path / "x.csv"
    res = _run("light", tmp_path / "missing.usdc", "--sky", "soc", "--sky-n", "1000000",
               "--rays", "1", "-o", out)
    _one_error(res, "--sky-n 1000000", "LEAFSURF_LIMIT_SKY_DIRECTIONS=1000000")
    _usage_error(capsys, ["light", tmp_path / "c.usdc", "--sun", "45,400", "-o", out],
                 "--sun", "azimuth must be in [-360, 360]")
    (tmp_path / "newdir").mkdir()
    res = _run("light", tmp_path / "newdir", "--sun", "60,0", "-o", out)
    _one_error(res, "newdir: is a directory")
    assert sorted(_names(tmp_path)) == ["newdir"]


def test_light_few_rays_warn_and_csv_is_in_square_metres(tmp_path):
    from leafsurf.canopy.plants import build_canopy
    from leafsurf.canopy.usd import write_usd_canopy
    canopy = build_canopy(SHOOT, plants=1, age=6)
    usd = write_usd_canopy(tmp_path / "c.usdc", canopy)
    out = tmp_path / "x.csv"
    res = _run("light", usd, "--sun", "60,0", "--rays", "2", "-o", out)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "warning" in ln]
    assert len(lines) == 1 and lines[0].startswith("leafsurf: warning: only ")
    assert "fewer than 10 a leaf" in lines[0] and "--rays 2" in lines[0]
    header = out.read_text().splitlines()[0].split(",")
    assert "leaf_area_m2" in header and "intercepted_area_m2" in header
    res = _run("light", usd, "--sun", "90,0", "--rays", "20000", "-o", out)
    assert res.returncode == 0 and "warning" not in res.stderr, res.stderr
    assert "sides" not in res.stdout


def test_can_with_more_than_999_leaves_a_plant_refused_naming_output(tmp_path):
    model = tmp_path / "many.py"
    model.write_text("from leafsurf.lsystem import LSystem\nSPECIES, UNITS = 'soybean', "
                     "'mm'\n\ndef lsystem(age=1):\n    return LSystem('F ' + "
                     "'Leaf(10, 0) ' * 1000)\n")
    res = _run("canopy", model, "-o", tmp_path / "deep" / "big.can")
    _one_error(res, "-o ", "big.can", "at most 999 leaves in one plant",
               "fewer leaves per plant", "another format")
    assert sorted(_names(tmp_path)) == ["many.py"]
    res = _run("canopy", model, "--plants", "100000", "-o", tmp_path / "big.can")
    assert res.returncode == 1 and "Traceback" not in res.stderr
