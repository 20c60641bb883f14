"""Tests of the ``leafsurf`` command line, through a subprocess and in-process (main(argv)).

``fit`` writes the fit file and a non-blank PNG report and prints parseable JSON; ``table``
prints a row per scan and a 'not fitted' row for a folded leaf; every bad input exits
non-zero with an error naming the file (and the line of a text file) and writes nothing.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from common import scan_path
from leafsurf.cli import build_parser, main
from leafsurf.fitting.fit import load_fit


def _supports(sub: str, option: str) -> bool:
    """Whether the (changing) CLI knows an option of a subcommand."""
    parser = build_parser()
    action = next(a for a in parser._subparsers._group_actions if a.dest == "command")
    return option in action.choices[sub]._option_string_actions


#: the seed's pipeline (plane frame, max error over the raw points) where options exist
FIT_SEED = (["--rule", "max"] + (["--frame", "plane"] if _supports("fit", "--frame") else []))
TABLE_SEED = ((["--rules", "max"] if _supports("table", "--rules") else [])
              + (["--frame", "plane"] if _supports("table", "--frame") else []))


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "leafsurf.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


def _png_ok(path):
    from matplotlib.image import imread

    assert path.stat().st_size > 20_000
    img = imread(str(path))
    assert img.ndim == 3 and img.shape[0] > 500 and img.shape[1] > 800
    assert float(np.var(img[..., :3])) > 1e-3          # not blank


# --------------------------------------------------------------------------- fit
def test_module_runs_as_a_script():
    import leafsurf.cli

    with open(leafsurf.cli.__file__.replace("__init__.py", "__main__.py")) as fh:
        assert 'if __name__ == "__main__":' in fh.read()


@pytest.mark.parametrize("user_value", [None, "2"])
def test_cli_runs_blas_on_one_thread_unless_told(user_value):
    """The command line sets the BLAS thread variables to 1 before numpy loads (the fit's
    small linear algebra only waits for BLAS threads), and keeps a value the user set."""
    import os

    from leafsurf.cli import BLAS_THREAD_VARIABLES

    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    if user_value is not None:
        env["OPENBLAS_NUM_THREADS"] = user_value
    code = ("import os; from leafsurf.cli import main; main(['samples']); "
            f"print([os.environ[v] for v in {BLAS_THREAD_VARIABLES!r}])")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, check=True)
    want = ["1", "1", "1"] if user_value is None else [user_value, "1", "1"]
    assert res.stdout.strip().splitlines()[-1] == repr(want)


def test_closed_stdout_pipe_is_quiet():
    """``leafsurf samples | head -0``: the reader is gone before anything is written; the
    command stops with exit code 1 and no traceback or message."""
    import os

    r, w = os.pipe()
    os.close(r)
    try:
        res = subprocess.run([sys.executable, "-m", "leafsurf.cli", "samples"], stdout=w,
                             stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(w)
    assert res.returncode == 1 and res.stderr == ""


def test_fit_subprocess_writes_fit_and_report(tmp_path):
    out, rep = tmp_path / "leaf.json", tmp_path / "leaf.png"
    res = _run("fit", scan_path("soybean_ando_1"), "--accuracy", "5%", "-o", out,
               "--report", rep, "--json", *FIT_SEED)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["output"] == str(out) and summary["report"] == str(rep)
    assert summary["method"] == "lin" and summary["accuracy"] == 0.05
    fit = load_fit(out)
    assert summary["n_points"] == fit.n_points
    assert fit.stats["converged"] and summary["converged"]
    _png_ok(rep)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["leaf.json", "leaf.png"]


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_fit_in_process(tmp_path, capsys, method):
    out, rep = tmp_path / "f.json", tmp_path / "r.png"
    rc = main(["fit", scan_path("soybean_ando_4"), "--method", method, "--accuracy", "1%",
               "--initial", "17", "-o", str(out), "--report", str(rep), *FIT_SEED])
    assert rc == 0
    text = capsys.readouterr().out
    assert "significant points" in text and "(17 initial)" in text
    fit = load_fit(out)
    assert fit.method == method and fit.n_initial == 17
    _png_ok(rep)


def test_fit_json_only(capsys):
    rc = main(["fit", scan_path("sugarbeet_ando_3"), "--accuracy", "5%", "--json", *FIT_SEED])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["output"] is None and s["report"] is None
    assert s["max_error"] >= 0 and s["n_points"] < s["n_scan_points"]


def test_fit_triangles_option(capsys):
    """LIN with the denoised rule uses metric triangles, then data-dependent flips, unless
    told otherwise; the text output says so, the JSON summary names them. (The text also
    says how many points lie beyond the outline and are not fitted: here the sparse petiole
    strip.)"""
    scan = scan_path("sugarbeet_ando_3")
    assert main(["fit", scan, "--accuracy", "5%"]) == 0
    text = capsys.readouterr().out
    assert "Hessian metric, then" in text and "data-dependent edge flips" in text
    assert "131 points (4.4%) lie beyond the leaf's outline and were not fitted" in text
    assert main(["fit", scan, "--accuracy", "5%", "--triangles", "delaunay", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["triangles"] == "delaunay"
    assert main(["fit", scan, "--accuracy", "5%", "--triangles", "metric"]) == 0
    text = capsys.readouterr().out
    assert "Hessian metric (anisotropic)" in text and "flips" not in text
    assert main(["fit", scan, "--accuracy", "5%", "--method", "cub", "--triangles",
                 "data"]) == 1
    assert "triangles: 'data' only for LIN" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["fit", scan, "--triangles", "mesh"])
    assert exc.value.code == 2


def test_fit_initial_from_file(tmp_path, capsys):
    out = tmp_path / "a.json"
    assert main(["fit", scan_path("soybean_ando_1"), "--accuracy", "5%", "-o", str(out), *FIT_SEED]) == 0
    first = load_fit(out)
    ids = tmp_path / "ids.txt"
    ids.write_text("\n".join(map(str, first.vertex_source_index[: first.n_initial])))
    out2 = tmp_path / "b.json"
    assert main(["fit", scan_path("soybean_ando_1"), "--accuracy", "5%", "--initial", str(ids),
                 "-o", str(out2), *FIT_SEED]) == 0
    second = load_fit(out2)
    np.testing.assert_array_equal(second.vertex_source_index[: second.n_initial],
                                  first.vertex_source_index[: first.n_initial])


def test_formats_and_version(capsys):
    assert main(["formats"]) == 0
    assert ".xyz" in capsys.readouterr().out
    res = _run("--version")
    assert res.returncode == 0 and "leafsurf" in res.stdout


def test_fit_help_names_every_scan_extension(capsys):
    """The fit help's list of scan files is written out (no import of the readers at --help
    time), so it is checked against the readers' table here."""
    from leafsurf.scans.cloud import FORMATS
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for fmt in FORMATS.values():
        for ext in fmt.extensions:
            assert ext + " " in text or ext + ")" in text, ext


# --------------------------------------------------------------------------- table
def test_table_rows_and_not_fitted(capsys):
    scans = [scan_path("soybean_ando_1"), scan_path("sugarbeet_ando_4")]
    rc = main(["table", *scans, *TABLE_SEED])
    assert rc == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [ln for ln in lines if "soybean_ando_1" in ln or "sugarbeet_ando_4" in ln]
    assert len(rows) == 2
    good = next(ln for ln in rows if "soybean_ando_1" in ln)
    bad = next(ln for ln in rows if "sugarbeet_ando_4" in ln)
    assert "not fitted" not in good and len(good.split()) >= 7
    assert "not fitted" in bad and "folds" in bad
    # the header names the columns of both methods and accuracies
    assert any("lin_5%" in ln and "cub_1%" in ln for ln in lines)


def test_table_unreadable_scan_exits_1(tmp_path, capsys):
    """A scan that cannot be read is bad input: every scan is read before any fit, so the
    command fails at once naming it and why (a folded leaf the plane frame cannot fit is a
    result, exit 0, above)."""
    missing = tmp_path / "missing.xyz"
    rc = main(["table", str(missing), scan_path("soybean_ando_1"), "--accuracies", "5%",
               "--methods", "lin", *TABLE_SEED])
    assert rc == 1
    out, err = capsys.readouterr()
    assert out == ""
    assert err.strip() == (f"leafsurf: error: 1 of 2 scan(s) cannot be used, nothing was "
                           f"fitted: {missing}: no such file")


def test_table_json_subprocess():
    res = _run("table", scan_path("soybean_ando_3"), scan_path("sugarbeet_ando_2"),
               "--accuracies", "5%", "--methods", "lin", "--json", *TABLE_SEED)
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)
    assert [r["scan"] for r in rows] == ["soybean_ando_3.xyz", "sugarbeet_ando_2.xyz"]
    assert "error" not in rows[0] and rows[0]["points"] > rows[0]["initial"] > 0
    assert "folds" in rows[1]["error"] and rows[1]["error_type"] == "FittingError"


# --------------------------------------------------------------------------- bad inputs
def _collinear(path):
    t = np.arange(50)
    np.savetxt(path, np.column_stack([t, 2 * t, 3 * t]), fmt="%d")


BAD_SCANS = {
    "empty": (lambda p: p.write_text(""), None, "empty"),
    "non_numeric": (lambda p: p.write_text("1 2 3\n4 5 x\n7 8 9\n"), 2, "non-numeric"),
    "nan": (lambda p: p.write_text("1 2 3\n4 5 nan\n7 8 9\n1 1 1\n"), 2, "non-finite"),
    "too_few": (lambda p: p.write_text("1 2 3\n4 5 6\n"), None, "at least"),
    "collinear": (_collinear, None, "collinear"),
    "two_columns": (lambda p: p.write_text("1 2\n3 4\n5 6\n7 9\n"), 1, "column"),
    # readable, but fewer points than the noise estimate's neighbourhoods need
    "twelve_points": (lambda p: np.savetxt(p, np.random.default_rng(1).normal(size=(12, 3))),
                      None, "a fit needs at least 13"),
    # a thick blob: no single sheet over its plane nor along a midrib (it was fitted)
    "thick_blob": (lambda p: np.savetxt(p, np.random.default_rng(3).normal(size=(200, 3))),
                   None, "no single sheet in either frame"),
}


def _assert_nothing_written(tmp_path, keep):
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(keep), names


@pytest.mark.parametrize("kind", sorted(BAD_SCANS))
def test_bad_scan_in_process(tmp_path, capsys, kind):
    make, line, what = BAD_SCANS[kind]
    scan = tmp_path / "bad.xyz"
    make(scan)
    out, rep = tmp_path / "out.json", tmp_path / "out.png"
    rc = main(["fit", str(scan), "-o", str(out), "--report", str(rep)])
    assert rc == 1
    err = capsys.readouterr().err
    assert err.startswith("leafsurf: error: ")
    assert str(scan) in err and what in err
    if line is not None:
        assert f"line {line}" in err
    assert not out.exists() and not rep.exists()
    _assert_nothing_written(tmp_path, ["bad.xyz"])


@pytest.mark.parametrize("kind", ["non_numeric", "collinear"])
def test_bad_scan_subprocess(tmp_path, kind):
    make, line, what = BAD_SCANS[kind]
    scan = tmp_path / "bad.xyz"
    make(scan)
    res = _run("fit", "bad.xyz", "-o", "out.json", "--report", "out.png", cwd=tmp_path)
    assert res.returncode == 1
    assert "bad.xyz" in res.stderr and what in res.stderr
    assert res.stdout == ""
    _assert_nothing_written(tmp_path, ["bad.xyz"])


def test_fit_reads_the_columns_a_csv_header_names(tmp_path, capsys):
    """An ``id,x,y,z`` CSV is fitted as the scan it holds (it read id, x, y as x, y, z and
    failed with 'only 12 points to fit'): the same points as the .xyz file."""
    pts = np.loadtxt(scan_path("soybean_ando_1"))
    scan = tmp_path / "ids.csv"
    np.savetxt(scan, np.column_stack([np.arange(len(pts)), pts]), delimiter=",",
               header="id,x,y,z", comments="", fmt="%.6f")
    assert main(["fit", str(scan), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert main(["fit", scan_path("soybean_ando_1"), "--json"]) == 0
    want = json.loads(capsys.readouterr().out)
    assert (got["n_scan_points"], got["n_points"]) == (want["n_scan_points"],
                                                       want["n_points"]) == (3466, 125)


def test_fit_of_a_labelled_plant_warns_on_stderr(capsys):
    """A labelled plant fitted as one leaf (exit 0): stderr says the label column is ignored
    and points to library build, and that 57 % of the points lie beyond the outline; stdout
    does not blame 'sparse strips'."""
    from common import SHARED_DIR

    plant = SHARED_DIR / "plant-scans" / "tomato_4dplantreg_0305_labelled.txt"
    assert main(["fit", str(plant)]) == 0
    res = capsys.readouterr()
    warnings = [ln for ln in res.err.splitlines() if ln.startswith("leafsurf: warning: ")]
    assert len(warnings) == 2, res.err
    assert "'label', holds 4 distinct values, as organ labels would" in warnings[0]
    assert "fit each leaf with leafsurf library build" in warnings[0]
    assert "14072 of 24760 points (56.8%) lie beyond the outline" in warnings[1]
    assert "14072 points (56.8%) lie beyond the leaf's outline and were not fitted (see the " \
           "warning)" in res.out
    assert "sparse strips" not in res.out


def test_every_command_prints_leafsurf_warnings_as_one_line_each(tmp_path, capsys):
    """leafsurf's warnings in table and library add (not only fit) are 'leafsurf: warning:'
    lines in the command line's wording, each once, with no Python warning format (no
    UserWarning, no line of leafsurf's source); library add and build take --no-clean,
    which the cleaning's advice names."""
    from common import SHARED_DIR

    lines = (SHARED_DIR / "plant-scans" / "tomato_4dplantreg_0305_labelled.txt"
             ).read_text().splitlines()[:7000]
    plant = tmp_path / "part.txt"
    plant.write_text("\n".join(lines) + "\n")
    for argv in (["table", str(plant), "--accuracies", "5%"],
                 ["library", "add", str(plant), "--species", "t", "--library",
                  str(tmp_path / "lib")]):
        assert main(argv) == 0
        err = capsys.readouterr().err
        warned = [ln for ln in err.splitlines() if ln.startswith("leafsurf: warning: ")]
        assert len(warned) == len(set(warned)) == 2, err
        assert "'label', holds 4 distinct values" in warned[0]
        assert "keep every piece with --no-clean" in warned[1]
        assert "Warning" not in err and "warnings.warn" not in err
    assert main(["library", "add", str(plant), "--species", "t2", "--library",
                 str(tmp_path / "lib"), "--no-clean"]) == 0
    err = capsys.readouterr().err
    assert "detached piece" not in err and "'label', holds 4 distinct values" in err


def test_missing_file(tmp_path, capsys):
    missing = tmp_path / "nope.xyz"
    rc = main(["fit", str(missing), "-o", str(tmp_path / "o.json")])
    assert rc == 1
    err = capsys.readouterr().err
    assert str(missing) in err and "no such file" in err
    _assert_nothing_written(tmp_path, [])


def test_wrong_columns_option(tmp_path, capsys):
    rc = main(["fit", scan_path("soybean_ando_1"), "--columns", "0,1,5",
               "-o", str(tmp_path / "o.json")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "soybean_ando_1.xyz" in err and "line 1" in err and "column 5" in err
    rc = main(["fit", scan_path("soybean_ando_1"), "--columns", "a,b,c"])
    assert rc == 1 and "--columns" in capsys.readouterr().err
    _assert_nothing_written(tmp_path, [])


@pytest.mark.parametrize("acc", ["0%", "150%", "abc"])
def test_bad_accuracy(tmp_path, capsys, acc):
    rc = main(["fit", scan_path("soybean_ando_1"), "--accuracy", acc,
               "-o", str(tmp_path / "o.json"), "--report", str(tmp_path / "o.png")])
    assert rc == 1
    err = capsys.readouterr().err
    assert "accuracy" in err and repr(acc) in err
    _assert_nothing_written(tmp_path, [])


def test_folded_scan_fit_fails_cleanly(tmp_path, capsys):
    rc = main(["fit", scan_path("sugarbeet_ando_2"), "-o", str(tmp_path / "o.json"),
               "--report", str(tmp_path / "o.png"), *FIT_SEED])
    assert rc == 1
    err = capsys.readouterr().err
    assert "sugarbeet_ando_2.xyz" in err and "folds" in err
    _assert_nothing_written(tmp_path, [])


def test_usage_errors_exit_2(tmp_path):
    res = _run("fit", scan_path("soybean_ando_1"), "--method", "spline", cwd=tmp_path)
    assert res.returncode == 2 and "--method" in res.stderr
    res = _run(cwd=tmp_path)
    assert res.returncode == 2
    _assert_nothing_written(tmp_path, [])


def test_output_directory_is_created_only_on_success(tmp_path, capsys):
    out = tmp_path / "new" / "dir" / "o.json"
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2 3\n")
    assert main(["fit", str(bad), "-o", str(out), "--report", str(out.with_suffix(".png"))]) == 1
    _assert_nothing_written(tmp_path, ["bad.xyz"])          # no directory either
    rc = main(["fit", scan_path("soybean_ando_1"), "--accuracy", "5%", "-o", str(out), *FIT_SEED])
    assert rc == 0
    assert load_fit(out).n_points > 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["o.json"]


def _strict_json(text: str):
    """Parse JSON as readers other than Python's do: no NaN or Infinity."""
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")
    return json.loads(text, parse_constant=refuse)


def test_fit_json_and_fit_file_are_strict_json_for_a_flat_scan(tmp_path, capsys):
    """A flat scan (all heights equal) has no noise estimate in percent of its z-range: the
    summary and the fit file say null there, not the bare NaN other JSON readers refuse."""
    xy = np.random.default_rng(0).uniform(0, 10, (500, 2))
    scan = tmp_path / "flat.xyz"
    np.savetxt(scan, np.column_stack([xy, np.zeros(len(xy))]))
    out = tmp_path / "flat.fit.json"
    assert main(["fit", str(scan), "--json", "-o", str(out)]) == 0
    summary = _strict_json(capsys.readouterr().out)
    assert summary["n_points"] >= 3
    assert None in summary["noise"].values()
    _strict_json(out.read_text())
    assert load_fit(out).n_points == summary["n_points"]
    assert main(["table", str(scan), "--json"]) == 0
    _strict_json(capsys.readouterr().out)
