"""Species libraries from whole labelled plants (issue #21): labelled plant files, the build on
a local executor and on a real Dask ``LocalCluster`` of 2 worker processes, the manifest,
reruns, a worker killed mid-run, a bad leaf among good ones, and leaves by rank.

The plants are real leaf scans (Ando soybean and sugar beet, a 4dplantreg tomato cotyledon,
subsampled so that each fit takes about a second) placed on a synthetic stem, so every leaf's
rank is known; the real labelled plants in ``../shared/plant-scans`` are read too.
"""

from __future__ import annotations

import json
import re
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common import SHARED_DIR, scan_path

from leafsurf import read_scan
from leafsurf._errors import LeafsurfError, ScanReadError
from leafsurf._errors import FormatError
from leafsurf.library.build import (MANIFEST, build_library, merge_manifest,
                                    normal_options)
from leafsurf.library.store import Library
from leafsurf.scans.labelled import filename_metadata, read_labelled, split_organs

#: one xdist worker runs this module: its fixtures (a cluster, a built library) are shared
pytestmark = pytest.mark.xdist_group("build")
PLANT_DIR = SHARED_DIR / "plant-scans"
#: small, quick fits (about a second each on an idle core)
FIT = dict(method="lin", accuracy="10%", rule="rms", min_points=100, stem_label=0)
#: plant file -> its leaves bottom to top: (scan, subsampling step)
PLANTS = {
    "g1_wet_d10.txt": [("soybean_ando_3", 8), ("sugarbeet_ando_3", 8)],
    "g2_dry_d12.txt": [("tomato_4dplantreg_0305_cotyledonB", 20)],
}
PATTERN = "{genotype}_{treatment}_d{day}"


def _stem(height: float, n: int = 300) -> np.ndarray:
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([2 * np.cos(a), 2 * np.sin(a), rng.uniform(0, height, n)])


def _plant_rows(leaves, *, labels=None) -> np.ndarray:
    """A plant: stem (label 0) and each leaf moved beside it, one above the other (the
    labels are given out of height order, to check the ranks)."""
    parts, top = [], 0.0
    placed = []
    for scan, step in leaves:
        pts = read_scan(scan_path(scan)).points[::step]
        pts = pts - pts.mean(axis=0)
        ext = np.ptp(pts, axis=0)
        top += ext[2] + 10
        placed.append(pts + [3 + ext[0] / 2 + 0.5, 0, top])
        top += ext[2] + 10
    labels = labels or list(range(len(leaves), 0, -1))
    for lab, pts in zip(labels, placed):
        parts.append(np.column_stack([pts, np.full(len(pts), lab)]))
    parts.insert(0, np.column_stack([_stem(top + 10), np.zeros(300)]))
    return np.vstack(parts)


@pytest.fixture(scope="module")
def plants(tmp_path_factory):
    if not (SHARED_DIR / "leaf-scans").is_dir():
        pytest.skip(f"the shared scans are not at {SHARED_DIR}")
    d = tmp_path_factory.mktemp("plants")
    paths = []
    for name, leaves in PLANTS.items():
        p = d / name
        np.savetxt(p, _plant_rows(leaves), header="x y z label", fmt="%.6f %.6f %.6f %d")
        paths.append(str(p))
    return paths


@pytest.fixture(scope="module")
def bad_plant(plants, tmp_path_factory):
    """A plant with a good leaf, a collinear 'leaf' (label 5: cannot be fitted) and a label of
    20 points (too few: skipped)."""
    rows = _plant_rows([("sugarbeet_ando_3", 5)])
    line = np.column_stack([np.linspace(50, 90, 150), np.zeros(150), np.full(150, 5.0),
                            np.full(150, 5)])
    few = np.column_stack([np.random.default_rng(1).normal(size=(20, 3)) + [40, 40, 40],
                           np.full(20, 9)])
    p = tmp_path_factory.mktemp("bad") / "g3_wet_d10.txt"
    np.savetxt(p, np.vstack([rows, line, few]), header="x y z label",
               fmt="%.6f %.6f %.6f %d")
    return str(p)


@pytest.fixture(scope="module")
def reference(plants, tmp_path_factory):
    """The library built in this process (the local executor)."""
    root = tmp_path_factory.mktemp("ref") / "lib"
    report = build_library(plants, root, species="mixed", workers=0,
                           metadata_pattern=PATTERN, **FIT)
    return root, report


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=":0")
    c = distributed.Client(cluster)

    def warm():       # the first fit in a fresh process loads the fitting code (numba)
        from leafsurf.fitting.fit import fit_leaf
        from leafsurf.scans.synthetic import synthetic_leaf

        fit_leaf(synthetic_leaf(n=200).points, method="lin", accuracy="10%", rule="rms")
        return os.getpid()

    c.run(warm)
    yield c
    c.close()
    cluster.close()


def _docs(root) -> dict:
    lib = Library(root, create=False)
    return {n: json.loads(lib.path("mixed", n).read_text()) for n in lib.names("mixed")}


# ------------------------------------------------------------------------------ reading
def test_read_real_labelled_plant_and_rank_leaves():
    path = PLANT_DIR / "tomato_4dplantreg_0305_labelled.txt"
    if not path.is_file():
        pytest.skip(f"no {path}")
    cloud = read_labelled(path)
    assert cloud.counts() == {0: 4876, 1: 10964, 2: 8552, 3: 403}    # README of plant-scans
    organs, skipped = split_organs(cloud, stem_label=0, skip_labels=[3])
    assert [o.label for o in organs] == [1, 2]
    assert sorted(o.rank for o in organs) == [1, 2]
    assert skipped == [(0, "stem"), (3, "skip-labels")]
    by_column = read_labelled(path, label=3)
    assert np.array_equal(by_column.labels, cloud.labels)


def test_a_plant_that_is_not_z_up_is_ranked_along_the_up_given(tmp_path, capsys):
    """A plant scanned y-up (the stem along +y): without its up direction, which end of the
    stem is the base is a guess, and it is said (one warning naming the plant, the tilt and
    --up); with ``up`` (``--up``) the ranks are the z-up plant's, and a rerun with --up
    rewrites the stored ranks without refitting. A bad up is refused naming it."""
    import warnings

    from leafsurf import StemAxisWarning

    zup = _small_plant(tmp_path / "zup.txt")
    rows = np.loadtxt(zup)
    yup = tmp_path / "yup.txt"
    np.savetxt(yup, np.column_stack([rows[:, 0], rows[:, 2], -rows[:, 1], rows[:, 3]]),
               fmt="%.6f %.6f %.6f %d")
    want = {o.label: o.rank for o in split_organs(read_labelled(zup), stem_label=0)[0]}
    assert want == {3: 1, 2: 2, 1: 3}
    with pytest.warns(StemAxisWarning, match=r"yup\.txt: the stem \(label 0\) runs 90 "
                      r"degrees from the up direction \(0, 0, 1\): which end is its base"):
        split_organs(read_labelled(yup), stem_label=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = split_organs(read_labelled(yup), stem_label=0, up=(0, 2, 0))[0]
    assert {o.label: o.rank for o in got} == want
    for bad, message in [((0, 0, 0), r"up: expected a direction .*, got \(0, 0, 0\)"),
                         ((0, 1), r"up: expected shape \(3,\), got \(2,\)"),
                         ((0, np.nan, 1), r"up: 1 non-finite value"),
                         ("up", "up: expected an array of numbers")]:
        with pytest.raises(ValueError, match=message):
            split_organs(read_labelled(yup), stem_label=0, up=bad)
    lib = tmp_path / "lib"
    rc, _, err = _build(capsys, yup, "--species", "s", "--library", lib, "--stem-label", "0")
    assert rc == 0 and err.count("leafsurf: warning: ") == 1, err
    assert "runs 90 degrees from the up direction (0, 0, 1)" in err
    assert "(e.g. --up 0,1,0 for a y-up scan)" in err
    for up, ranks in (("0,1,0", want), ("0,-1,0", {3: 3, 2: 2, 1: 1})):   # (upside down)
        rc, out, err = _build(capsys, yup, "--species", "s", "--library", lib, "--stem-label",
                              "0", "--up", up)
        assert rc == 0 and "warning" not in err and "0 leaves fitted" in out, (out, err)
        assert {lab: rank for rank, _, lab in _fields(lib).values()} == ranks
    assert "2 updated" in out                          # (the middle leaf's rank is the same)
    rc, _, err = _build(capsys, yup, "--species", "s", "--library", tmp_path / "lib2",
                        "--stem-label", "0", "--up", "0,0,0")
    assert rc == 1 and err.startswith("leafsurf: error: --up: expected a direction"), err
    assert not (tmp_path / "lib2").exists()                  # refused before any work

def test_labelled_formats_and_errors(tmp_path):
    rows = _plant_rows([("sugarbeet_ando_4", 8)])
    # text with the label in the first column, by number and by header name
    txt = tmp_path / "p.csv"
    np.savetxt(txt, rows[:, [3, 0, 1, 2]], header="organ,x,y,z", delimiter=",", comments="",
               fmt="%d,%.6f,%.6f,%.6f")
    a = read_labelled(txt, label="organ", columns=(1, 2, 3))
    b = read_labelled(txt, label=0, columns=(1, 2, 3))
    assert np.array_equal(a.labels, rows[:, 3]) and np.array_equal(b.points, a.points)
    with pytest.raises(ScanReadError, match="p.csv, line 1: --label-column: no column named 'leaf'"):
        read_labelled(txt, label="leaf", columns=(1, 2, 3))
    with pytest.raises(ScanReadError, match="not an integer"):
        read_labelled(txt, label=1, columns=(0, 2, 3))
    # PLY with an 'instance' property
    import plyfile

    v = np.array([tuple(r) for r in rows], dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"),
                                                    ("instance", "i4")])
    ply = tmp_path / "p.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(ply))
    c = read_labelled(ply)
    assert c.label_name == "instance" and np.array_equal(c.labels, rows[:, 3])
    # LAS classification
    laspy = pytest.importorskip("laspy")
    las = laspy.LasData(laspy.LasHeader(point_format=3, version="1.2"))
    las.header.scales = [1e-4] * 3
    las.x, las.y, las.z = rows[:, 0], rows[:, 1], rows[:, 2]
    las.classification = rows[:, 3].astype(np.uint8)
    lp = tmp_path / "p.las"
    las.write(str(lp))
    d = read_labelled(lp)
    assert np.array_equal(d.labels, rows[:, 3])
    with pytest.raises(ScanReadError, match="no LAS dimension 'organ'"):
        read_labelled(lp, label="organ")
    organs, _ = split_organs(d, stem_label=0)
    assert [o.rank for o in organs] == [1]
    with pytest.raises(ScanReadError, match="stem label 7 not in the plant"):
        split_organs(d, stem_label=7)


def test_filename_metadata():
    assert filename_metadata("x/B73_dry_d12.txt", PATTERN) == {
        "genotype": "B73", "treatment": "dry", "day": "12"}
    with pytest.raises(ValueError, match="does not match the file name 'plant'"):
        filename_metadata("plant.ply", PATTERN)


# ------------------------------------------------------------------------------ build
def test_build_in_process_records_plant_label_rank_and_manifest(reference, plants):
    root, report = reference
    assert report.counts == {"done": 3}
    lib = Library(root, create=False)
    names = lib.names("mixed")
    assert names == ["g1_wet_d10-L1", "g1_wet_d10-L2", "g2_dry_d12-L1"]
    t = lib.load("mixed", "g1_wet_d10-L2")       # label 2 is the lower leaf: rank 1
    assert (t.plant, t.label, t.rank) == ("g1_wet_d10.txt", 2, 1)
    assert t.metadata == {"genotype": "g1", "treatment": "wet", "day": "10"}
    assert lib.load("mixed", "g1_wet_d10-L1").rank == 2
    m = json.loads((root / MANIFEST).read_text())
    assert m["format"] == "leafsurf-build" and m["inputs"] == plants
    assert m["options"]["accuracy"] == 0.1          # normalized: '10%' and 0.1 are one key
    assert {e["status"] for e in m["leaves"]} == {"done"}
    assert {(s["label"], s["reason"]) for s in m["skipped_labels"]} == {(0, "stem")}
    # a rerun with the same options fits nothing
    again = build_library(plants, root, species="mixed", workers=0, metadata_pattern=PATTERN,
                          **FIT)
    assert again.counts == {"stored": 3}


def test_cluster_build_equals_in_process(reference, plants, client, tmp_path):
    ref_root, _ = reference
    report = build_library(plants, tmp_path / "lib", species="mixed", executor=client,
                           metadata_pattern=PATTERN, **FIT)
    assert report.counts == {"done": 3}
    assert len({e["pid"] for e in report.leaves}) == 2          # both workers fitted
    assert _docs(tmp_path / "lib") == _docs(ref_root)
    # each leaf's task times on its worker (what benchmarks/bench_build.py splits the
    # overhead by): the fit inside the task, the task inside the build
    doc = json.loads((tmp_path / "lib" / MANIFEST).read_text())
    for e in doc["leaves"]:
        assert doc["started"] <= e["started"] <= e["ended"] <= doc["started"] + doc["seconds"]
        assert e["ended"] - e["started"] >= e["seconds"] > 0


def test_cluster_workers_start_with_the_fitting_code_and_one_numba_thread_per_core():
    """The LocalCluster that ``build`` starts: its workers import the fitting code as they
    start (Dask ``preload``), not in their first leaf's task, and share the cores' threads."""
    pytest.importorskip("distributed")
    from leafsurf.library.build import _close, dask_client

    client = dask_client(workers=2)
    try:
        got = client.run(lambda: ("leafsurf.fitting.fit" in sys.modules,
                                  os.environ.get("NUMBA_NUM_THREADS")))
    finally:
        _close(client)
    threads = os.environ.get("NUMBA_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // 2)))
    assert list(got.values()) == [(True, threads)] * 2


def test_interrupted_run_keeps_stored_and_rerun_fits_the_rest(reference, plants, tmp_path):
    ref_root, _ = reference
    root = tmp_path / "lib"

    def stop_after_one(entry):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_library(plants, root, species="mixed", workers=0, progress=stop_after_one,
                      metadata_pattern=PATTERN, **FIT)
    lib = Library(root, create=False)
    assert len(lib.names("mixed")) == 1
    assert len(json.loads((root / MANIFEST).read_text())["leaves"]) == 1
    again = build_library(plants, root, species="mixed", workers=0, metadata_pattern=PATTERN,
                          **FIT)
    assert again.counts == {"stored": 1, "done": 2}
    assert _docs(root) == _docs(ref_root)


def test_bad_leaf_is_reported_and_the_rest_stored(bad_plant, client, tmp_path):
    root = tmp_path / "lib"
    report = build_library([bad_plant], root, species="mixed", executor=client, **FIT)
    assert report.counts == {"done": 1, "failed": 1}
    (bad,) = report.failed
    assert bad["label"] == 5 and "collinear" in bad["reason"]
    assert {(s["label"], s["reason"]) for s in report.skipped} == {(0, "stem"),
                                                                  (9, "20 points < 100")}
    assert Library(root).names("mixed") == ["g3_wet_d10-L1"]
    # failed leaves stay failed on a rerun unless asked
    again = build_library([bad_plant], root, species="mixed", workers=0, **FIT)
    assert again.counts == {"stored": 1, "failed": 1}
    assert "not retried" in again.failed[0]["note"]
    retry = build_library([bad_plant], root, species="mixed", workers=0, retry_failed=True,
                          **FIT)
    assert retry.counts == {"stored": 1, "failed": 1} and "note" not in retry.failed[0]


def test_cli_build_exit_code_and_messages(tmp_path):
    rows = np.vstack([np.column_stack([_stem(50), np.zeros(300)]),
                      np.column_stack([np.linspace(5, 40, 150), np.zeros(150),
                                       np.full(150, 5.0), np.full(150, 5)]),
                      np.column_stack([np.random.default_rng(1).normal(size=(20, 3)) + 40,
                                       np.full(20, 9)])])
    bad_plant = str(tmp_path / "bad.txt")
    np.savetxt(bad_plant, rows, header="x y z label", fmt="%.6f %.6f %.6f %d")
    env = {**os.environ,
           "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}
    cmd = [sys.executable, "-m", "leafsurf", "library", "build", bad_plant, "--species",
           "mixed", "--library", str(tmp_path / "lib"), "--workers", "0", "--stem-label", "0",
           "--min-points", "100", "--method", "lin", "--accuracy", "10%", "--rule", "rms"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 3, r.stderr
    assert "label 5: FAILED: ScanReadError" in r.stdout and "collinear" in r.stdout
    assert "label 9: skipped (20 points < 100)" in r.stdout
    assert "0 leaves fitted" in r.stdout and "1 failed" in r.stdout
    # a rerun does not retry it, and says so and how
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 3, r.stderr
    assert ("label 5: FAILED (failed in an earlier run, not retried: --retry-failed refits "
            "it): ScanReadError") in r.stdout
    # an address that is not one names the option, before anything is created
    r = subprocess.run(cmd[:10] + ["--scheduler", "notaurl", "--library",
                                   str(tmp_path / "lib2")], capture_output=True, text=True,
                       env=env, timeout=60)
    assert r.returncode == 1 and "--scheduler: expected a Dask scheduler address" in r.stderr
    assert not (tmp_path / "lib2").exists()
    r = subprocess.run(cmd[:10] + ["--workers", "-1"], capture_output=True, text=True,
                       env=env, timeout=60)
    assert r.returncode == 2 and "argument --workers: expected an integer >= 0" in r.stderr


def test_worker_killed_mid_run_loses_nothing(reference, plants, client, tmp_path):
    ref_root, _ = reference
    root = tmp_path / "lib"
    pids = client.run(os.getpid)
    killed = []
    first = {}

    def progress(entry):
        if not killed:          # the first leaf is stored: kill the other worker
            first["name"], first["pid"] = entry["name"], entry["pid"]
            victim = next(p for p in pids.values() if p != entry["pid"])
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)
            first["doc"] = Library(root).path("mixed", entry["name"]).read_text()

    report = build_library(plants, root, species="mixed", executor=client, progress=progress,
                           metadata_pattern=PATTERN, **FIT)
    assert report.counts == {"done": 3}                 # its leaf was refitted elsewhere
    assert killed[0] not in {e["pid"] for e in report.leaves}
    assert Library(root).path("mixed", first["name"]).read_text() == first["doc"]
    assert _docs(root) == _docs(ref_root)


# ------------------------------------------------------------------------------ by rank
def test_mean_by_rank_interpolates_between_ranks(reference, tmp_path):
    from dataclasses import replace

    from leafsurf.cli import main
    from leafsurf.library.store import rank_mean, species_mean
    from leafsurf.lsystem.lpy import resolve_template

    root, _ = reference
    ref = Library(root, create=False)
    a, b, c = (ref.load("mixed", n) for n in ("g1_wet_d10-L2", "g1_wet_d10-L1",
                                              "g2_dry_d12-L1"))
    assert (a.rank, b.rank, c.rank) == (1, 2, 1)
    ts = [a, c, replace(b, rank=3)]                      # no leaf of rank 2
    m1, m3 = species_mean([a, c]), species_mean([b])
    assert np.array_equal(rank_mean(ts, 1).width_left, m1.width_left)
    m2 = rank_mean(ts, 2)
    assert np.allclose(m2.width_left, (m1.width_left + m3.width_left) / 2)
    assert np.allclose(m2.width_right_std, (m1.width_right_std + m3.width_right_std) / 2)
    assert m2.length == pytest.approx((m1.length + m3.length) / 2)
    assert m2.template.stats["rank"] == {"rank": 2, "from": [1, 3], "weight": 0.5}
    with pytest.warns(UserWarning, match=r"rank 7: outside the ranks scanned \(1, 3\)"):
        assert rank_mean(ts, 7).template.stats["rank"]["from"] == [3]  # beyond: the nearest
    with pytest.raises(ValueError, match="rank: a leaf rank is an integer >= 1"):
        rank_mean(ts, 0)
    lib = Library(tmp_path / "lib")
    for t in ts:
        lib.add(t)
    got = lib.mean("mixed", rank=2)
    assert np.allclose(got.vertices, m2.template.vertices)
    assert np.allclose(resolve_template("mixed", library=lib, rank=2).vertices, got.vertices)
    png = tmp_path / "ranks.png"
    assert main(["library", "show", "mixed", "--library", str(lib.root), "--by-rank",
                 "-o", str(png)]) == 0
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert img.shape[:2] == (600, 1440) and img[..., :3].std() > 0.05     # drawn, not blank


def test_template_plant_fields_are_optional_in_the_file(tmp_path):
    from dataclasses import replace

    from leafsurf.library.template import load_template

    lib = Library.default()
    sp = lib.species()[0]
    old = lib.load(sp, lib.names(sp)[0])          # a file written before these fields
    assert (old.plant, old.label, old.rank, old.metadata) == (None, None, None, {})
    assert "plant" not in old.to_dict()           # single-leaf templates are written as before
    new = replace(old, plant="B73_dry_d12.ply", label=4, rank=2, metadata={"day": "12"})
    new.save(tmp_path / "t.json")
    back = load_template(tmp_path / "t.json")
    assert (back.plant, back.label, back.rank, back.metadata) == (
        "B73_dry_d12.ply", 4, 2, {"day": "12"})
    assert np.array_equal(back.vertices, old.vertices)


def test_without_dask_the_message_says_what_to_install(plants, tmp_path, monkeypatch):
    from leafsurf._errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "distributed", None)       # as if not installed
    with pytest.raises(MissingDependencyError, match=r"pip install 'leafsurf\[dask\]'"):
        build_library(plants, tmp_path / "lib", species="mixed", workers=2, **FIT)
    assert not (tmp_path / "lib").exists()                     # nothing created
    with pytest.raises(ValueError, match="workers: must be 0"):
        build_library(plants, tmp_path / "lib", species="mixed", workers=10_000, **FIT)


# ------------------------------------------------------------------------------ names, checks
def _copy_library(reference, tmp_path):
    import shutil

    root = tmp_path / "lib"
    shutil.copytree(reference[0], root)
    return root


def test_plant_files_of_the_same_name_keep_their_own_templates(reference, plants, tmp_path):
    """day1/plant.txt and day2/plant.txt (another plant) get templates of their own; a rerun
    of either maps to its names (so resumes); the manifest lists both."""
    root = _copy_library(reference, tmp_path)
    # (as the reference was built: another metadata pattern rewrites the templates' metadata)
    FIT_META = {**FIT, "metadata_pattern": PATTERN}
    name = os.path.basename(plants[1])
    rows = np.loadtxt(plants[1])
    for day, scale in (("day1", 1.0), ("day2", 1.5)):
        (tmp_path / day).mkdir()
        out = rows.copy()
        out[:, :3] *= scale
        np.savetxt(tmp_path / day / name, out, header="x y z label", fmt="%.6f %.6f %.6f %d")
    day1, day2 = (str(tmp_path / d / name) for d in ("day1", "day2"))
    # day1 is the reference's plant, copied: the same points and options, its template
    first = build_library([day1], root, species="mixed", workers=0, **FIT_META)
    assert first.counts == {"stored": 1} and first.names == ["g2_dry_d12-L1"]
    second = build_library([day2], root, species="mixed", workers=0, **FIT_META)
    assert second.counts == {"done": 1} and second.names == ["day2-g2_dry_d12-L1"]
    lib = Library(root, create=False)
    assert lib.names("mixed") == ["day2-g2_dry_d12-L1", "g1_wet_d10-L1", "g1_wet_d10-L2",
                                  "g2_dry_d12-L1"]
    t1, t2 = (lib.load("mixed", n) for n in ("g2_dry_d12-L1", "day2-g2_dry_d12-L1"))
    assert t2.length == pytest.approx(1.5 * t1.length, rel=0.05)
    assert t2.stats["build_input"] == os.path.realpath(day2)
    # reruns, the accuracy spelled otherwise (the key normalizes it): nothing fitted
    opts = {**FIT_META, "accuracy": 0.1}
    for path, expect in ((day2, "day2-g2_dry_d12-L1"), (day1, "g2_dry_d12-L1")):
        again = build_library([path], root, species="mixed", workers=0, **opts)
        assert again.counts == {"stored": 1} and again.names == [expect]
    both = build_library([day1, day2], root, species="mixed", workers=0, **FIT_META)
    assert both.names == ["g2_dry_d12-L1", "day2-g2_dry_d12-L1"]
    doc = json.loads((root / MANIFEST).read_text())
    assert sorted(e["name"] for e in doc["leaves"]) == sorted(lib.names("mixed"))
    assert {day1, day2} <= set(doc["inputs"])


def test_species_spelled_otherwise_is_the_libraries_species(reference, plants, tmp_path):
    """'Mixed' into a library of 'mixed' (the same folder) is that species: its leaves are
    already stored (nothing refitted, nothing renamed), and a template keeps 'mixed'."""
    root = _copy_library(reference, tmp_path)
    before = {p.name: p.read_bytes() for p in (root / "mixed").glob("*.json")}
    n_templates = len([n for n in before if not n.startswith("_")])     # (not _species.json)
    report = build_library(plants, root, species="Mixed", workers=0,
                           metadata_pattern=PATTERN, **FIT)
    assert report.counts.get("done", 0) == 0 and report.counts["stored"] == n_templates
    assert {p.name: p.read_bytes() for p in (root / "mixed").glob("*.json")} == before
    assert Library(root).species() == ["mixed"]


def test_options_are_normalized_for_the_key():
    a = normal_options({"accuracy": "1%", "units": "millimetre", "method": "cub"})
    assert a == normal_options({"accuracy": 0.01, "units": "mm", "method": "cub"})
    assert a == {"accuracy": 0.01, "units": "mm", "method": "cub"}


def test_a_failing_build_leaves_nothing_behind(reference, plants, tmp_path):
    """Bad options and inputs are refused before anything is created or fitted; an existing
    library's manifest and templates stay as they were."""
    garbage = tmp_path / "garbage.xyz"
    garbage.write_text("not a plant\n")
    new = tmp_path / "new"
    cases = [
        (dict(metadata_pattern="{genotype}_{day}_{extra}_{more}"), [plants[0]],
         "--metadata-pattern: .* does not match"),
        (dict(label="nope"), [plants[0]], "no column named 'nope'"),
        (dict(species="!!!"), [plants[0]], "species: '!!!' has no letters or digits"),
        ({}, [plants[0], str(garbage)], "garbage.xyz"),
        (dict(rule="best"), [plants[0]], "rule: 'best' is not one of"),
        (dict(stem_label=7), [plants[0]], "stem label 7 not in the plant"),
    ]
    existing = _copy_library(reference, tmp_path)
    before = {p: p.read_bytes() for p in existing.rglob("*") if p.is_file()}
    for kw, inputs, match in cases:
        opts = {**FIT, "species": "mixed", **kw}
        for root in (new, existing):
            with pytest.raises((LeafsurfError, ValueError), match=match):
                build_library(inputs, root, workers=0, **opts)
        assert not new.exists(), kw
        assert {p: p.read_bytes() for p in existing.rglob("*") if p.is_file()} == before, kw
    with pytest.raises(LeafsurfError, match="cannot write the leaf library /proc/leaflib"):
        build_library([plants[0]], "/proc/leaflib", species="mixed", workers=0, **FIT)


def test_malformed_manifest_is_named(reference, plants, tmp_path):
    root = _copy_library(reference, tmp_path)
    for doc, what in (({"format": "leafsurf-build", "version": 1, "leaves": 5}, "'leaves'"),
                      ({"format": "leafsurf-build", "version": 1, "leaves": [{"x": 1}]},
                       "'leaves'"),
                      ({"format": "leafsurf-build", "version": 1, "inputs": 3}, "'inputs'")):
        (root / MANIFEST).write_text(json.dumps(doc))
        with pytest.raises(FormatError, match=f"{root / MANIFEST}: {what} must be a list"):
            build_library(plants, root, species="mixed", workers=0, **FIT)
        assert json.loads((root / MANIFEST).read_text()) == doc


_WRITER = """
import sys
from leafsurf.library.build import _save_manifest
from leafsurf.library.store import Library

lib, tag = Library(sys.argv[1]), sys.argv[2]
leaves = []
for i in range(40):
    leaves.append({"key": f"{tag}{i}", "name": f"{tag}-L{i}", "status": "done"})
    _save_manifest(lib, {"format": "leafsurf-build", "version": 1, "inputs": [tag],
                         "leaves": list(leaves)})
"""


def test_concurrent_builds_keep_each_others_manifest_entries(tmp_path):
    """Two processes writing their runs' manifests into one library at once (each write
    merges with the file under the library's lock): every entry of both is kept."""
    lib = Library(tmp_path / "lib")
    env = {**os.environ,
           "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(lib.root), tag], env=env)
             for tag in ("a", "b")]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    doc = json.loads((lib.root / MANIFEST).read_text())
    assert sorted(e["key"] for e in doc["leaves"]) == sorted(
        f"{t}{i}" for t in "ab" for i in range(40))
    assert sorted(doc["inputs"]) == ["a", "b"]
    # a run's entry replaces the earlier one of the same key or name, and no other
    run = {"inputs": ["a"], "leaves": [{"key": "new", "name": "a-L3", "status": "done"}]}
    merged = merge_manifest(doc, run, {"a-L3"})
    assert len(merged["leaves"]) == 80 and merged["leaves"][0]["key"] == "new"
    assert "a3" not in {e["key"] for e in merged["leaves"]}
    # a later run naming a file otherwise: the file is listed once, as first spelled
    merged = merge_manifest(doc, {"inputs": ["./a", "b/../c"], "leaves": []}, set())
    assert merged["inputs"] == [*doc["inputs"], "b/../c"]


# ------------------------------------------------------------------------------ bad inputs
def _write_plant(path, rows, labels=None) -> str:
    """``rows`` (x y z label) as a text plant file, the labels as written (``labels``: the
    label column's text, one per row); the header is line 1, row i is line i + 2."""
    labels = [f"{v:d}" for v in rows[:, 3].astype(np.int64)] if labels is None else labels
    with open(path, "w") as fh:
        fh.write("x y z label\n")
        for (x, y, z), lab in zip(rows[:, :3], labels):
            fh.write(f"{x:.6f} {y:.6f} {z:.6f} {lab}\n")
    return str(path)


def test_text_plant_errors_name_the_line_and_ply_the_point(tmp_path):
    rows = _plant_rows([("sugarbeet_ando_4", 8)])
    labels = [f"{v:d}" for v in rows[:, 3].astype(int)]
    labels[500] = "1.5"                                 # line 502
    p = _write_plant(tmp_path / "floatlabel.txt", rows, labels)
    with pytest.raises(ScanReadError, match=r"floatlabel.txt, line 502: label: label 1.5 is "
                                            r"not an integer \(is this the label column\?\)$"):
        read_labelled(p)
    nan = rows.copy()
    nan[10, 1] = np.nan                                 # line 12
    p = _write_plant(tmp_path / "nan.txt", nan)
    with pytest.raises(ScanReadError, match=r"nan.txt, line 12: non-finite coordinate \(NaN or "
                                            r"inf\); 1 point\(s\) affected"):
        read_labelled(p)
    # the same through the command line: the file and line, exit 1, nothing created
    from leafsurf.cli import main

    lib = tmp_path / "lib"
    assert main(["library", "build", p, "--species", "s", "--library", str(lib),
                 "--workers", "0"]) == 1
    assert not lib.exists()
    # a PLY file has no lines: the 0-based point
    import plyfile

    v = np.array([tuple(r) for r in rows], dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"),
                                                    ("label", "f8")])
    v["label"][7] = 2.25
    ply = tmp_path / "p.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(ply))
    with pytest.raises(ScanReadError, match=r"p.ply: label: label 2.25 at point 7 is not an "
                                            "integer"):
        read_labelled(ply)


def test_labels_not_exact_in_float64_are_refused(tmp_path):
    """Labels of 2**53 or more in magnitude: 1e19 (beyond int64) and 2**53 + 1 (read as
    2**53, merging with it) are refused, naming the file and line; 2**53 - 1 is read."""
    rows = _plant_rows([("sugarbeet_ando_4", 8)])
    n = len(rows)
    for big in ("1e19", "-1e19", "9007199254740993", "9007199254740992"):
        labels = ["1"] * (n // 2) + [big] * (n - n // 2)
        p = _write_plant(tmp_path / "big.txt", rows, labels)
        with pytest.raises(ScanReadError, match=rf"big.txt, line {n // 2 + 2}: label: label "
                                                r".* is too large: labels must be under 2\*\*53"):
            read_labelled(p)
    labels = ["9007199254740991"] * (n // 2) + ["-9007199254740991"] * (n - n // 2)
    cloud = read_labelled(_write_plant(tmp_path / "ok.txt", rows, labels))
    assert cloud.counts() == {-(2**53 - 1): n - n // 2, 2**53 - 1: n // 2}


def test_labels_limit_is_a_limit(tmp_path, monkeypatch):
    """The most distinct labels of a plant file: in ``leafsurf --help``'s limits, raised by
    LEAFSURF_LIMIT_LABELS, checked before anything is created."""
    from leafsurf._errors import LimitError
    from leafsurf.cli import build_parser

    assert "LEAFSURF_LIMIT_LABELS=10000: distinct labels in one labelled plant file" in (
        build_parser().format_help())
    rows = _plant_rows([("sugarbeet_ando_4", 8)])
    rows[:, 3] = np.arange(len(rows)) % 30
    p = _write_plant(tmp_path / "many.txt", rows)
    assert len(read_labelled(p).counts()) == 30
    monkeypatch.setenv("LEAFSURF_LIMIT_LABELS", "20")
    with pytest.raises(LimitError, match=r"many.txt: 'label': 30 labels is over the limit of "
                                         r"20 distinct labels .* LEAFSURF_LIMIT_LABELS=30$"):
        build_library([p], tmp_path / "lib", species="s", workers=0, **FIT)
    assert not (tmp_path / "lib").exists()
    monkeypatch.setenv("LEAFSURF_LIMIT_LABELS", "30")
    assert len(read_labelled(p).counts()) == 30


def test_no_leaf_to_fit_is_an_error_and_creates_nothing(tmp_path, capsys):
    from leafsurf.cli import main

    rows = _plant_rows([("sugarbeet_ando_4", 8)])           # stem 0 (300 points), leaf 1
    stem = _write_plant(tmp_path / "stem.txt", rows[:300])
    own = rows.copy()
    own[:, 3] = np.arange(len(own))
    own = _write_plant(tmp_path / "own.txt", own)
    plant = _write_plant(tmp_path / "plant.txt", rows)
    lib = tmp_path / "lib"
    cases = [
        ([stem, "--stem-label", "0"], "stem.txt: its only label is the stem (--stem-label 0)"),
        ([stem, "--min-points", "400"],
         "stem.txt: its only label has fewer points than --min-points 400"),
        ([plant, "--stem-label", "0", "--min-points", "100000"],
         "plant.txt: of its 2 labels, 1 is the stem (--stem-label 0), 1 has fewer points "
         "than --min-points 100000"),
        ([own], f"own.txt: all {len(rows)} of its labels have fewer points than --min-points"),
        ([plant, stem, "--skip-labels", "0,1"],
         "the 2 plant files: all 3 of their labels are in --skip-labels 0,1"),
    ]
    for argv, words in cases:
        code = main(["library", "build", *argv, "--species", "s", "--library", str(lib),
                     "--workers", "0"])
        out, err = capsys.readouterr()
        words = words if words.startswith("the ") else f"{tmp_path}/{words}"
        assert code == 1 and err.startswith(f"leafsurf: error: no leaf to fit in {words}"), err
        assert err.rstrip().endswith("; nothing created") and len(err.splitlines()) == 1
        assert out == "" and not lib.exists(), argv
    with pytest.raises(LeafsurfError, match=r"stem.txt: its only label is the stem "
                                            r"\(stem_label=0\); nothing created"):
        build_library([stem], lib, species="s", workers=0, stem_label=0)
    assert not lib.exists()


def test_skipped_labels_are_listed_up_to_20_then_counted(tmp_path, capsys):
    from leafsurf.cli import main

    rows = _plant_rows([("sugarbeet_ando_4", 8)])
    few = np.column_stack([np.random.default_rng(2).normal(size=(30, 3)) + 80,
                           np.arange(100, 130)])              # 30 labels of 1 point
    p = _write_plant(tmp_path / "p.txt", np.vstack([rows, few]))
    assert main(["library", "build", p, "--species", "s", "--library", str(tmp_path / "lib"),
                 "--workers", "0", "--stem-label", "0", "--min-points", "100", "--method",
                 "lin", "--accuracy", "10%", "--rule", "rms"]) == 0
    out = capsys.readouterr().out.splitlines()
    listed = [ln for ln in out if ": skipped (" in ln]
    assert listed[0] == f"{p} label 0: skipped (stem)"     # (the path as given)
    assert listed[1] == f"{p} label 100: skipped (1 point < 100)" and len(listed) == 20
    assert "... and 11 more labels skipped (11 with too few points)" in out
    assert "s: 1 leaf fitted, 0 already stored, 0 failed, 31 labels skipped" in out[-1]


def test_a_plant_file_given_twice_is_built_once(plants, tmp_path, capsys):
    """The same file by several spellings: built once, the others noted as dropped, the
    manifest lists it once; another file of the same points: its leaves noted as the first
    file's."""
    from leafsurf.cli import main

    one = plants[1]
    again = os.path.join(os.path.dirname(one), ".", os.path.basename(one))
    root = tmp_path / "lib"
    report = build_library([one, again, one], root, species="mixed", workers=0, **FIT)
    assert report.counts == {"done": 1} and len(report.skipped) == 1
    assert report.notes == [f"{again}: the same file as {one}, given again: dropped (each "
                            "plant file is built once)"] + [
        f"{one}: the same file as {one}, given again: dropped (each plant file is built once)"]
    assert json.loads((root / MANIFEST).read_text())["inputs"] == [one]
    # a copy elsewhere: its leaf is the first file's (the same points), stored once
    copy = tmp_path / "copy.txt"
    copy.write_bytes(Path(one).read_bytes())
    assert main(["library", "build", one, str(copy), again, "--species", "mixed", "--library",
                 str(root), "--workers", "0", "--method", "lin", "--accuracy", "10%",
                 "--rule", "rms", "--min-points", "100", "--stem-label", "0"]) == 0
    out, err = capsys.readouterr()
    assert err.splitlines() == [
        f"leafsurf: note: {again}: the same file as {one}, given again: dropped (each plant "
        "file is built once)",
        f"leafsurf: note: {copy}: its leaf is already among {one}'s leaves (the same points): "
        f"fitted and stored once, under {one}'s names"]
    assert out.count("label 0: skipped (stem)") == 2 and "1 already stored" in out
    assert Library(root).names("mixed") == ["g2_dry_d12-L1"]


def test_labelled_units_are_keyed_and_checked(tmp_path):
    """A labelled plant's units are keyed and checked as a single scan's are."""
    p = _write_plant(tmp_path / "plant.txt", _plant_rows([("sugarbeet_ando_4", 8)]))
    assert read_labelled(p, units="millimetres").units == "mm"
    with pytest.raises(ValueError, match="units: 'px' is not a length unit"):
        read_labelled(p, units="px")


# ------------------------------------------------------------------------------ audit fixes
#: quick CLI options (the stem and labels added per test)
CLI_FIT = ["--workers", "0", "--method", "lin", "--accuracy", "10%", "--rule", "rms",
           "--min-points", "100"]


def _small_plant(path, leaves=None) -> str:
    """Stem (label 0) and three leaves bottom to top: labels 3, 2, 1."""
    leaves = leaves or [("soybean_ando_3", 8), ("sugarbeet_ando_3", 8),
                        ("tomato_4dplantreg_0305_cotyledonB", 20)]
    if not (SHARED_DIR / "leaf-scans").is_dir():
        pytest.skip(f"the shared scans are not at {SHARED_DIR}")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savetxt(path, _plant_rows(leaves), header="x y z label", fmt="%.6f %.6f %.6f %d")
    return str(path)


def _build(capsys, *args) -> tuple[int, str, str]:
    from leafsurf.cli import main

    rc = main(["library", "build", *map(str, args), *CLI_FIT])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _fields(root, species="s") -> dict:
    lib = Library(root, create=False)
    return {n: (t.rank, dict(t.metadata), t.label) for n, t in
            ((n, lib.load(species, n)) for n in lib.names(species))}


def test_rerun_with_other_plant_options_rewrites_the_templates_fields(tmp_path, capsys):
    """The build key covers the points and fit options: a rerun with --stem-label or
    --metadata-pattern now rewrites the stored templates' rank and metadata (no refit), says
    so, and the manifest agrees; --skip-labels does not change the others' ranks."""
    p = _small_plant(tmp_path / "g1_wet_d10.txt")
    lib = tmp_path / "lib"
    base = [p, "--species", "s", "--library", lib]
    rc, out, err = _build(capsys, *base, "--skip-labels", "0")
    assert rc == 0 and "3 leaves fitted" in out
    assert "no --stem-label: every label is fitted as a leaf" in err
    assert {n: f[0] for n, f in _fields(lib).items()} == {
        "g1_wet_d10-L1": None, "g1_wet_d10-L2": None, "g1_wet_d10-L3": None}
    rc, out, err = _build(capsys, *base, "--stem-label", "0", "--metadata-pattern", PATTERN)
    assert rc == 0 and "0 leaves fitted, 0 already stored, 3 updated" in out, out
    assert "--stem-label" not in err
    meta = {"genotype": "g1", "treatment": "wet", "day": "10"}
    assert _fields(lib) == {"g1_wet_d10-L1": (3, meta, 1), "g1_wet_d10-L2": (2, meta, 2),
                            "g1_wet_d10-L3": (1, meta, 3)}
    doc = json.loads((lib / MANIFEST).read_text())
    assert {e["name"]: (e["rank"], e["status"]) for e in doc["leaves"]} == {
        "g1_wet_d10-L1": (3, "updated"), "g1_wet_d10-L2": (2, "updated"),
        "g1_wet_d10-L3": (1, "updated")}
    # the same again: nothing to rewrite; skipping a leaf keeps the others' ranks
    rc, out, _ = _build(capsys, *base, "--stem-label", "0", "--metadata-pattern", PATTERN,
                        "--skip-labels", "3")
    assert rc == 0 and "0 leaves fitted, 2 already stored, 0 failed" in out, out
    assert _fields(lib)["g1_wet_d10-L1"] == (3, meta, 1)
    from leafsurf.cli import main

    assert main(["library", "show", "s", "--library", str(lib), "--by-rank",
                 "-o", str(tmp_path / "ranks.png")]) == 0


def test_ranks_count_every_label_but_the_stem(tmp_path):
    p = _small_plant(tmp_path / "plant.txt")
    cloud = read_labelled(p)
    whole, _ = split_organs(cloud, stem_label=0, min_points=100)
    part, _ = split_organs(cloud, stem_label=0, skip_labels=(3, 2), min_points=100)
    assert {o.label: o.rank for o in whole} == {1: 3, 2: 2, 3: 1}
    assert [(o.label, o.rank) for o in part] == [(1, 3)]
    few, _ = split_organs(cloud, stem_label=0, min_points=400)
    ranks = {o.label: o.rank for o in few}
    assert all(ranks[lab] == {1: 3, 2: 2, 3: 1}[lab] for lab in ranks)


def test_accuracy_above_a_quarter_fits(tmp_path, capsys):
    """--accuracy 30% (0.3 in the key: a bare 0.3 is refused by fit_leaf) fits; 1% keeps
    its key."""
    p = _small_plant(tmp_path / "plant.txt", [("sugarbeet_ando_3", 8)])
    from leafsurf.cli import main

    rc = main(["library", "build", p, "--species", "s", "--library", str(tmp_path / "lib"),
               "--workers", "0", "--method", "lin", "--rule", "rms", "--min-points", "100",
               "--stem-label", "0", "--accuracy", "30%"])
    out = capsys.readouterr().out
    assert rc == 0 and "1 leaf fitted" in out and "0 failed" in out, out
    t = Library(tmp_path / "lib", create=False).load("s", "plant-L1")
    assert t.stats["build_key"]
    assert normal_options({"accuracy": "30%", "units": None})["accuracy"] == 0.3
    assert normal_options({"accuracy": "1%", "units": None}) == {"accuracy": 0.01,
                                                                 "units": None}
    from leafsurf.library.build import _fit_accuracy

    assert _fit_accuracy(0.01) == 0.01 and _fit_accuracy(0.3) == "30%"
    from leafsurf.fitting.fit import parse_accuracy

    assert all(parse_accuracy(_fit_accuracy(a)) == a for a in (0.333, 0.26, 0.7, 1.0))


def test_mixed_units_refused_before_any_fit(tmp_path, capsys):
    p = _small_plant(tmp_path / "plant.txt", [("sugarbeet_ando_3", 8)])
    lib = tmp_path / "lib"
    rc, _, _ = _build(capsys, p, "--species", "s", "--library", lib, "--stem-label", "0")
    assert rc == 0
    before = (lib / MANIFEST).read_text()
    from leafsurf.cli import main

    q = _small_plant(tmp_path / "other.txt", [("soybean_ando_3", 8)])
    rc = main(["library", "build", q, "--species", "s", "--library", str(lib), *CLI_FIT,
               "--stem-label", "0", "--units", "m"])
    err = capsys.readouterr().err
    assert rc == 1 and "other.txt" in err and "have no units" in err, err
    assert (lib / MANIFEST).read_text() == before
    assert Library(lib, create=False).names("s") == ["plant-L1"]


def test_report_names_the_path_and_input_errors(tmp_path, capsys):
    a = _small_plant(tmp_path / "day1" / "plant.txt", [("sugarbeet_ando_3", 8)])
    b = _small_plant(tmp_path / "day2" / "plant.txt", [("soybean_ando_3", 8)])
    lib = tmp_path / "lib"
    rc, out, _ = _build(capsys, a, b, "--species", "s", "--library", lib, "--stem-label", "0")
    assert rc == 0
    assert f"{a} label 0: skipped (stem)" in out and f"{b} label 0: skipped (stem)" in out
    rc, _, err = _build(capsys, tmp_path / "day1", "--species", "s", "--library",
                        tmp_path / "lib2", "--stem-label", "0")
    assert rc == 1 and "day1: a directory, not a plant file" in err
    assert not (tmp_path / "lib2").exists()
    (lib / MANIFEST).write_text('{"format": "leafsurf-bu')
    rc, _, err = _build(capsys, a, "--species", "s", "--library", lib, "--stem-label", "0")
    assert rc == 1 and "not JSON" in err and "fix or remove the file" in err, err


def test_resolve_template_takes_a_library_path(tmp_path, capsys):
    from leafsurf.lsystem.lpy import resolve_template

    p = _small_plant(tmp_path / "plant.txt")
    lib = tmp_path / "lib"
    assert _build(capsys, p, "--species", "beet", "--library", lib, "--stem-label", "0")[0] == 0
    t = resolve_template("beet", library=str(lib), rank=2)
    assert t.stats["rank"]["from"] == [2]
    assert resolve_template("beet", library=lib, rank=2) is t
    with pytest.raises(TypeError, match="library: expected a Library"):
        resolve_template("beet", library=3)


def test_mean_by_rank_outside_the_scanned_ranks_warns_and_bools_are_refused(tmp_path, capsys):
    p = _small_plant(tmp_path / "plant.txt", [("soybean_ando_3", 8), ("sugarbeet_ando_3", 8)])
    lib = tmp_path / "lib"
    assert _build(capsys, p, "--species", "s", "--library", lib, "--stem-label", "0")[0] == 0
    lib = Library(lib, create=False)
    with pytest.warns(UserWarning, match=r"rank 10: outside the ranks scanned \(1, 2\)"):
        m = lib.mean("s", rank=10)
    assert m.stats["rank"]["from"] == [2]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lib.mean("s", rank=2)
    with pytest.raises(TypeError, match="rank: a leaf rank is an integer"):
        lib.mean("s", rank=True)


def test_scheduler_that_is_not_one_and_a_port_out_of_range(tmp_path, capsys):
    """A peer that answers garbage (read by Dask as a huge frame length: MemoryError) is
    'not a Dask scheduler'; a port beyond 65535 is refused before connecting; nothing
    created."""
    pytest.importorskip("distributed")
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(5)
    port = srv.getsockname()[1]

    def serve():
        while True:
            try:
                c, _ = srv.accept()
                c.sendall(b"\xff" * 64)
            except OSError:
                return

    threading.Thread(target=serve, daemon=True).start()
    from leafsurf.cli import main

    p = _small_plant(tmp_path / "plant.txt", [("sugarbeet_ando_3", 8)])
    lib = tmp_path / "lib"
    try:
        rc = main(["library", "build", p, "--species", "s", "--library", str(lib),
                   "--stem-label", "0", "--scheduler", f"tcp://127.0.0.1:{port}"])
    finally:
        srv.close()
    err = capsys.readouterr().err
    assert rc == 1 and f"tcp://127.0.0.1:{port}: not a Dask scheduler" in err, err
    rc = main(["library", "build", p, "--species", "s", "--library", str(lib),
               "--stem-label", "0", "--scheduler", "tcp://127.0.0.1:99999"])
    err = capsys.readouterr().err
    assert rc == 1 and "--scheduler: port 99999" in err and "not a port" in err
    assert not lib.exists()


def _slow_plant(tmp_path) -> str:
    """A plant whose one leaf, a synthetic one of 200,000 points, takes seconds to fit: a
    build given it last is still fitting after the other plants' leaves are stored."""
    from leafsurf.scans.synthetic import synthetic_leaf

    leaf = synthetic_leaf("ovate", "cupped", n=200_000, noise=0.05, seed=3).points
    rows = np.vstack([np.column_stack([_stem(50), np.zeros(300)]),
                      np.column_stack([leaf + [40, 0, 20], np.ones(len(leaf))])])
    return _write_plant(tmp_path / "slow.txt", rows)


@pytest.mark.parametrize("workers, sig, to_group, code, word", [
    ("2", signal.SIGINT, True, 130, "interrupted"),      # Ctrl-C: the whole group, workers too
    ("0", signal.SIGTERM, False, 143, "terminated"),     # kill PID, a batch system's limit
])
def test_a_stopped_build_says_what_it_kept_in_one_line(plants, tmp_path, workers, sig,
                                                        to_group, code, word):
    import time

    inputs = [*plants, _slow_plant(tmp_path)]
    root = tmp_path / "lib"
    env = {**os.environ,
           "PYTHONPATH": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))}
    cmd = [sys.executable, "-m", "leafsurf", "library", "build", *inputs, "--species", "mixed",
           "--library", str(root), "--workers", workers, "--stem-label", "0",
           "--min-points", "100", "--method", "lin", "--accuracy", "10%", "--rule", "rms"]
    # (pytest-xdist's workers ignore SIGINT, and a child inherits that: the command's own
    # default handling restored in it, as in a user's shell)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 240
        while not list((root / "mixed").glob("*-L*.json")) and proc.poll() is None:
            assert time.monotonic() < deadline, "no template stored in 240 s"
            time.sleep(0.05)
        assert proc.poll() is None, "the build ended before it could be stopped"
        (os.killpg if to_group else os.kill)(proc.pid, sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == code
    assert err.count("\n") == 1 and "Traceback" not in err, err
    n = len(Library(root).names("mixed"))
    what = "the template stored" if n == 1 else f"the {n} templates stored"
    assert err.startswith(f"leafsurf: {word}: {what} in this run"), err
    assert err.rstrip().endswith("the same command again goes on from there")
    manifest = json.loads((root / MANIFEST).read_text())
    assert sum(e["status"] == "done" for e in manifest["leaves"]) == n
    assert not list(root.rglob("*.tmp*"))


def test_an_interrupt_inside_a_dask_call_logs_no_traceback():
    """dask.distributed's client calls block in ``utils.sync``; interrupted before the call
    has started on the event loop (here: the loop busy for 0.5 s, Ctrl-C at 0.1 s), its
    ``cancel`` reads a future that does not exist yet, and tornado logs the NameError with a
    traceback (what one interrupted build printed above its one line). The build's filter
    on ``tornado.application`` drops that record, and only that."""
    import asyncio
    import logging
    import threading
    import time

    pytest.importorskip("distributed")
    from distributed.utils import LoopRunner, sync

    from leafsurf.library.build import _SYNC_FILTER

    logger = logging.getLogger("tornado.application")

    class Keep(logging.Handler):
        def __init__(self):
            super().__init__(logging.ERROR)
            self.records = []

        def emit(self, record):
            self.records.append(record)

    def logged(filtered: bool) -> list:
        """The loop's error records of one interrupted call."""
        keep = Keep()
        logger.addHandler(keep)
        if filtered:
            logger.addFilter(_SYNC_FILTER)
        previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # (xdist: ignored)
        try:
            runner.loop.add_callback(time.sleep, 0.5)     # the loop busy: the call not started
            # (a real signal: it wakes the main thread's wait, as Ctrl-C does)
            threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGINT)).start()
            with pytest.raises(KeyboardInterrupt):
                sync(runner.loop, asyncio.sleep, 0.1)
            time.sleep(1.0)                                # (the loop runs the cancel)
        finally:
            signal.signal(signal.SIGINT, previous)
            logger.removeFilter(_SYNC_FILTER)
            logger.removeHandler(keep)
        return keep.records

    runner = LoopRunner(asynchronous=False)
    runner.start()
    try:
        raw = logged(filtered=False)
        assert logged(filtered=True) == []
    finally:
        runner.stop()
    # without the filter: the NameError of distributed's cancel (none once distributed
    # has fixed it)
    assert all(isinstance(r.exc_info[1], NameError) for r in raw)
    other = logging.LogRecord("tornado.application", logging.ERROR, __file__, 1, "x", None,
                              (NameError, NameError("y"), None))
    assert _SYNC_FILTER.filter(other)


def test_off_a_terminal_the_build_logs_its_progress(plants, tmp_path, capsys, monkeypatch):
    import leafsurf.cli.build as cli_build
    from leafsurf.cli import main

    monkeypatch.setattr(cli_build, "LOG_EVERY", 0.0)        # (a line per leaf)
    code = main(["library", "build", plants[1], "--species", "mixed", "--library",
                 str(tmp_path / "lib"), "--workers", "0", "--stem-label", "0",
                 "--min-points", "100", "--method", "lin", "--accuracy", "10%",
                 "--rule", "rms"])
    _, err = capsys.readouterr()
    assert code == 0, err
    lines = [ln for ln in err.splitlines() if " done of the " in ln]
    assert len(lines) == 1, err
    assert re.fullmatch(r"leafsurf: 1 leaf done of the 1 read so far \(0 failed\), "
                        r"\d+\.\d min", lines[0])


def test_a_label_skipped_only_now_keeps_its_template_and_says_which_file(tmp_path):
    root = tmp_path / "lib"
    plant = _write_plant(tmp_path / "p.txt", _plant_rows(PLANTS["g1_wet_d10.txt"]))
    first = build_library([plant], root, species="s", workers=0, **FIT)
    assert first.counts == {"done": 2}
    again = build_library([plant], root, species="s", workers=0, skip_labels=[2], **FIT)
    assert again.counts == {"stored": 1}
    path = Library(root).path("s", "p-L2")
    assert again.notes == [f"{plant}: label 2 is skipped in this run (skip-labels), but its "
                           f"template p-L2, stored by an earlier build, stays in the library: "
                           f"delete {path} to drop it"]
    assert path.is_file()
