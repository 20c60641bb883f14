"""A day's course: sun positions and clear-sky PAR (pvlib), measured weather CSVs and their
errors, the day's integral per leaf against turbid-medium theory, results written back onto
the canopy's USD (read back with pxr), the pictures, and ``leafsurf light --site``."""

from __future__ import annotations

import csv

import matplotlib.image
import numpy as np
import pytest
from pxr import Usd, UsdGeom

pytest.importorskip("pvlib")

from leafsurf._errors import LeafsurfError
from leafsurf.canopy.daylight import light_day, plot_day, write_day_csv
from leafsurf.canopy.light import plot_light, sky_directions
from leafsurf.canopy.sun import clear_sky_day, day_times, solar_position, weather_day
from leafsurf.canopy.turbid import gap_fraction, random_layer
from leafsurf.canopy.usd import write_leaf_primvar, write_usd_canopy
from leafsurf.cli import main
from test_light import canopy  # noqa: F401  (fixture)
from test_light_theory import HEIGHT, LEAF, WIDTH, patch_gap, with_patch  # noqa: F401

SITE = (43.6, 3.9)                 # Montpellier
DATE = "2026-06-21"
TZ = "Europe/Paris"


# --- the sun -----------------------------------------------------------------------------------

def test_noon_elevation_is_the_colatitude_plus_the_declination():
    times = day_times(DATE, tz=TZ, step_minutes=1)
    el, az = solar_position(*SITE, times)
    i = int(np.argmax(el))
    assert el[i] == pytest.approx(90 - SITE[0] + 23.44, abs=0.05)
    assert az[i] == pytest.approx(180, abs=0.5)                  # due south at noon
    noon = 60 * times[i].hour + times[i].minute                  # solar noon near 13:46 CEST
    assert 13 * 60 + 35 < noon < 13 * 60 + 55


def test_clear_sky_day():
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    assert len(day.times) == 24 and day.step_seconds == 3600
    night = day.elevation <= 0
    assert np.all(day.direct_par[night] == 0) and np.all(day.diffuse_par[night] == 0)
    assert 40 < day.daily_par() < 75                             # mol m-2 d-1, midsummer
    noon = int(np.argmax(day.elevation))
    assert 1500 < day.direct_par[noon] + day.diffuse_par[noon] < 2200   # µmol m-2 s-1
    winter = clear_sky_day(*SITE, "2026-12-21", tz=TZ)
    assert winter.daily_par() < 0.5 * day.daily_par()


@pytest.mark.parametrize("site, date, tz, match", [
    ((91, 0), DATE, TZ, "latitude"), ((10, -181), DATE, TZ, "longitude"),
    (SITE, "2026-13-01", TZ, "date"), (SITE, "2300-06-01", TZ, "year"),
    (SITE, DATE, "Mars/Olympus", "time zone")])
def test_bad_site_date_tz(site, date, tz, match):
    with pytest.raises(ValueError, match=match):
        clear_sky_day(*site, date, tz=tz)


# --- measured weather --------------------------------------------------------------------------

def write_weather(path, day, *, diffuse=True, rows=None):
    """The clear-sky day back as W m-2 of global (and diffuse) radiation, hourly."""
    from leafsurf.canopy.sun import PAR_FRACTION, UMOL_PER_J
    k = PAR_FRACTION * UMOL_PER_J
    lines = ["time,global" + (",diffuse" if diffuse else "")]
    for t, d, f in zip(day.times, day.direct_par / k, day.diffuse_par / k):
        lines.append(f"{t.strftime('%Y-%m-%dT%H:%M')},{d + f:.3f}" + (f",{f:.3f}" if diffuse
                                                                      else ""))
    if rows is not None:
        lines = rows(lines)
    path.write_text("\n".join(lines) + "\n")
    return path


def test_weather_file_round_trip(tmp_path):
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    w = weather_day(write_weather(tmp_path / "w.csv", day), *SITE, tz=TZ)
    np.testing.assert_allclose(w.direct_par, day.direct_par, atol=0.01)
    np.testing.assert_allclose(w.diffuse_par, day.diffuse_par, atol=0.01)
    # no diffuse column: the Erbs split puts a clear day's diffuse share near the model's
    e = weather_day(write_weather(tmp_path / "g.csv", day, diffuse=False), *SITE, tz=TZ)
    assert e.daily_par() == pytest.approx(day.daily_par(), rel=1e-3)
    share = e.diffuse_par.sum() / (e.direct_par + e.diffuse_par).sum()
    assert 0.1 < share < 0.3


@pytest.mark.parametrize("edit, match", [
    (lambda ls: ls[:5] + ls[6:], "line 6: step of 120 min"),                  # a missing hour
    (lambda ls: ls[:8] + [ls[8].rsplit(",", 2)[0] + ",,1"] + ls[9:], "line 9: global"),
    (lambda ls: ls[:14] + [ls[14].split(",")[0] + ",2100.0,50"] + ls[15:], "line 15: global 2100"),
    (lambda ls: ls[:14] + [ls[14].split(",")[0] + ",300,400"] + ls[15:], "line 15: diffuse 400"),
    (lambda ls: ["when,radiation"] + ls[1:], "line 1: no column 'time'"),
    (lambda ls: ls[:3] + ls[4:5] + ls[3:4] + ls[5:], "line 5: time"),
    (lambda ls: ls[:-3], "21 steps on 2026-06-21"),
])
def test_weather_file_errors(tmp_path, edit, match):
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    path = write_weather(tmp_path / "bad.csv", day, rows=edit)
    with pytest.raises(LeafsurfError, match=match) as info:
        weather_day(path, *SITE, tz=TZ)
    assert "bad.csv" in str(info.value)


def test_weather_file_that_is_not_csv_names_the_file(tmp_path):
    path = tmp_path / "long.csv"                  # a field over the csv module's limit
    path.write_bytes(b"time,global\n2026-06-21 00:30," + b"0" * 200_000 + b"\n")
    with pytest.raises(LeafsurfError, match="long.csv: not a CSV weather file"):
        weather_day(path, *SITE, tz=TZ)


# --- the day's integral against theory ---------------------------------------------------------

def test_day_integral_follows_beer_lambert():
    """Under a spherical layer of LAI 2, the ground patch receives the day's direct PAR times
    each hour's gap fraction plus the diffuse times the sky's."""
    lai, side = 2.0, WIDTH / 4
    layer = with_patch(random_layer(lai, "spherical", width=WIDTH, leaf=LEAF, height=HEIGHT,
                                    seed=4), side)
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    res = light_day(layer, day, rays=60_000, sky="soc", sky_n=46, meters_per_unit=1.0,
                    stems=False)
    el, _, w = sky_directions("soc", 46)
    sky_gap = float(np.sum(w * gap_fraction(lai, 0.5, 90 - el)))
    up = day.sunlit
    beam_gap = np.zeros(len(day.elevation))
    beam_gap[up] = gap_fraction(lai, 0.5, 90 - day.elevation[up])
    expect = float(np.sum(day.direct_par * beam_gap + day.diffuse_par * sky_gap)
                   * day.step_seconds * 1e-6)                    # mol m-2 d-1 under the layer
    assert res.intercepted[-1] == pytest.approx(expect, rel=0.06), (res.intercepted[-1], expect)
    # the canopy's leaves take the rest, and absorbed = (1 - r - t) intercepted unscattered
    assert res.canopy_absorbed.sum() == pytest.approx(0.85 * res.canopy_intercepted.sum())
    assert res.rays >= 60_000 * (46 + up.sum())


def test_polar_night_casts_no_sky():
    """A day without light (Svalbard at the winter solstice) is all zeros, from one ray per
    sky direction (for the leaves' labels and areas), not a sky's worth of rays."""
    layer = random_layer(1.0, "spherical", width=WIDTH, leaf=LEAF, height=HEIGHT, seed=4)
    day = clear_sky_day(78.2, 15.6, "2026-12-21", tz="UTC")
    assert not day.sunlit.any() and not np.any(day.diffuse_par > 0)
    res = light_day(layer, day, rays=60_000, sky_n=46, meters_per_unit=1.0)
    assert res.rays <= 46
    assert len(res.absorbed) == len(res.leaf_area) > 0 and np.all(res.leaf_area > 0)
    assert not res.absorbed.any() and not res.intercepted.any()


# --- results on the geometry -------------------------------------------------------------------

@pytest.mark.parametrize("flatten", [False, True])
def test_absorbed_par_on_the_usd(tmp_path, canopy, flatten):  # noqa: F811
    path = write_usd_canopy(tmp_path / "c.usda", canopy, flatten=flatten)
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    res = light_day(canopy, day, rays=5_000, sky_n=16)
    assert res.absorbed.shape == (len(canopy),) and np.all(res.absorbed > 0)
    out = write_leaf_primvar(path, res.absorbed, output=tmp_path / "lit.usdc",
                             doc="mol m-2 d-1")
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/canopy/leaves")
    api = UsdGeom.PrimvarsAPI(prim)
    pv, color = api.GetPrimvar("par_absorbed"), api.GetPrimvar("displayColor")
    values = np.asarray(pv.Get())
    if flatten:
        assert pv.GetInterpolation() == UsdGeom.Tokens.uniform
        inst = np.asarray(api.GetPrimvar("instance").Get())
        np.testing.assert_allclose(values, res.absorbed[inst], rtol=1e-6)
    else:
        assert prim.IsA(UsdGeom.PointInstancer)
        assert pv.GetInterpolation() == UsdGeom.Tokens.vertex
        np.testing.assert_allclose(values, res.absorbed, rtol=1e-6)
    assert len(color.Get()) == len(values) and color.GetInterpolation() == pv.GetInterpolation()
    assert np.ptp(np.asarray(color.Get()), axis=0).max() > 0.05      # coloured by the light
    with pytest.raises(ValueError, match="values"):
        write_leaf_primvar(path, res.absorbed[:-1])


def test_day_csv_and_pictures(tmp_path, canopy):  # noqa: F811
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    res = light_day(canopy, day, rays=5_000, sky_n=16)
    rows = list(csv.DictReader(write_day_csv(tmp_path / "d.csv", res).read_text().splitlines()))
    assert list(rows[0])[:5] == ["leaf", "plant_id", "leaf_id", "rank", "species"]
    assert [r["species"] for r in rows] == canopy.species.tolist()
    np.testing.assert_array_equal([float(r["par_absorbed_mol_m2_d"]) for r in rows],
                                  res.absorbed)
    # a leaf's total = per area x its area (m², the canopy is in cm)
    np.testing.assert_allclose(res.absorbed_total, res.absorbed * res.leaf_area)
    np.testing.assert_allclose(res.leaf_area, canopy.leaf_areas() * 1e-4)
    for path, size in ((plot_day(tmp_path / "day.png", res, size=(640, 400), dpi=80),
                        (400, 640)),
                       (plot_light(tmp_path / "c.png", canopy, values=res.absorbed,
                                   label="PAR", size=(480, 480), dpi=80), (480, 480))):
        image = matplotlib.image.imread(path)
        assert image.shape[:2] == size
        assert image[..., :3].std() > 0.05 and len(np.unique(image[..., :3].reshape(-1, 3),
                                                             axis=0)) > 20


# --- the command line --------------------------------------------------------------------------

def test_cli_light_site(tmp_path, canopy):  # noqa: F811
    usd = write_usd_canopy(tmp_path / "c.usda", canopy)
    out = tmp_path / "light.csv"
    rc = main(["light", str(usd), "--site", "43.6,3.9", "--date", DATE, "--tz", TZ,
               "--rays", "4000", "--sky-n", "16", "--scatter", "-o", str(out), "--write-usd",
               "--plot-day", str(tmp_path / "day.png")])
    assert rc == 0
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert len(rows) == len(canopy) and float(rows[0]["par_absorbed_mol_m2_d"]) > 0
    stage = Usd.Stage.Open(str(usd))                 # written in place
    pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/canopy/leaves")).GetPrimvar("par_absorbed")
    np.testing.assert_allclose(np.asarray(pv.Get()),
                               [float(r["par_absorbed_mol_m2_d"]) for r in rows], rtol=1e-6)
    nir = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/canopy/leaves")).GetPrimvar("nir_absorbed")
    np.testing.assert_allclose(np.asarray(nir.Get()),
                               [float(r["nir_absorbed_mj_m2_d"]) for r in rows], rtol=1e-6)
    assert (tmp_path / "day.png").stat().st_size > 1000


@pytest.mark.parametrize("argv, match", [
    (["--site", "95,3"], "latitude"),
    (["--site", "43,3"], "--date"),
    (["--site", "43,3", "--date", DATE, "--sun", "50,10"], "not both"),
    (["--date", DATE, "--sky", "soc"], "need --site"),
    (["--site", "43,3", "--date", DATE, "--weather", "MISSING.csv"], "cannot read"),
    (["--site", "43,3", "--date", DATE, "--reflectance", "0.7", "--transmittance", "0.5"],
     "reflectance"),
])
def test_cli_light_errors_write_nothing(tmp_path, canopy, capsys, argv, match):  # noqa: F811
    usd = write_usd_canopy(tmp_path / "c.usda", canopy)
    out = tmp_path / "light.csv"
    argv = [a.replace("MISSING", str(tmp_path / "missing")) for a in argv]
    assert main(["light", str(usd), *argv, "--rays", "1000", "-o", str(out)]) != 0
    assert match in capsys.readouterr().err
    assert not out.exists()


def test_cli_light_instanced_engine(tmp_path, canopy):  # noqa: F811
    """--engine instanced reads the PointInstancer as it is; without stems in the way it
    gives the world-triangle engine's leaves; --jitter seeds change the rays."""
    usd = write_usd_canopy(tmp_path / "c.usdc", canopy, stems=False)
    outs = {}
    for engine, extra in (("zbuffer", []), ("instanced", []),
                          ("instanced", ["--jitter", "--seed", "1"])):
        out = tmp_path / f"{engine}{len(extra)}.csv"
        assert main(["light", str(usd), "--sun", "60,200", "--rays", "20000", "--engine",
                     engine, *extra, "-o", str(out)]) == 0
        outs[engine, len(extra)] = np.array([float(r["fraction"]) for r in
                                             csv.DictReader(out.read_text().splitlines())])
    np.testing.assert_allclose(outs["instanced", 0], outs["zbuffer", 0], rtol=1e-9)
    assert not np.array_equal(outs["instanced", 3], outs["instanced", 0])
    np.testing.assert_allclose(outs["instanced", 3].sum(), outs["instanced", 0].sum(),
                               rtol=0.02)
    assert main(["light", str(usd), "--sun", "60,200", "--engine", "zbuffer", "--scatter",
                 "-o", str(tmp_path / "x.csv")]) == 1
    assert not (tmp_path / "x.csv").exists()


def test_cli_engines_agree_with_stems(tmp_path, canopy):  # noqa: F811
    """Stems block light whichever engine reads the USD: the world-triangle z-buffer and the
    instanced engine give the same leaves (regression: the world-triangle reader left the
    stems out)."""
    usd = write_usd_canopy(tmp_path / "c.usdc", canopy)
    got = {}
    for engine in ("zbuffer", "instanced"):
        out = tmp_path / f"{engine}.csv"
        assert main(["light", str(usd), "--sun", "25,200", "--rays", "20000", "--engine",
                     engine, "-o", str(out)]) == 0
        got[engine] = np.array([float(r["fraction"]) for r in csv.DictReader(out.read_text().splitlines())])
    np.testing.assert_allclose(got["instanced"], got["zbuffer"], rtol=1e-9)
    bare = write_usd_canopy(tmp_path / "bare.usdc", canopy, stems=False)
    out = tmp_path / "bare.csv"
    assert main(["light", str(bare), "--sun", "25,200", "--rays", "20000", "--engine",
                 "zbuffer", "-o", str(out)]) == 0
    without = np.array([float(r["fraction"]) for r in csv.DictReader(out.read_text().splitlines())])
    assert without.sum() > got["zbuffer"].sum()            # the stems shade some leaves


# --- daylight-saving days, the day's ray limit ---------------------------------------------------

@pytest.mark.parametrize("date, steps", [("2026-03-29", 23), ("2026-10-25", 25)])
def test_weather_file_of_a_daylight_saving_day(tmp_path, date, steps):
    """A complete hourly record of the local day a clock change shortens to 23 h or lengthens
    to 25 h is read whole (the October file stamps 02:30 twice, naive, in its order); the
    clear-sky day has the same steps, all in that local day."""
    day = clear_sky_day(*SITE, date, tz=TZ)
    assert len(day.times) == steps and set(day.times.date.astype(str)) == {date}
    path = write_weather(tmp_path / "w_dst.csv", day)
    assert len(path.read_text().splitlines()) == steps + 1
    w = weather_day(path, *SITE, tz=TZ)
    assert len(w.times) == steps
    assert w.daily_par() == pytest.approx(day.daily_par(), rel=1e-4)
    # one hour short is still refused, saying the day's real length
    short = write_weather(tmp_path / "short.csv", day, rows=lambda ls: ls[:-1])
    with pytest.raises(LeafsurfError, match=f"{steps - 1} steps on {date}, expected {steps} "
                       f"steps of 60 min in its {steps} h"):
        weather_day(short, *SITE, tz=TZ)
    with pytest.raises(ValueError, match="does not divide"):
        day_times(date, tz=TZ, step_minutes=120)


def test_cli_weather_of_a_daylight_saving_day(tmp_path, canopy):  # noqa: F811
    usd = write_usd_canopy(tmp_path / "c1.usdc", canopy)
    path = write_weather(tmp_path / "w_dst.csv", clear_sky_day(*SITE, "2026-03-29", tz=TZ))
    out = tmp_path / "x.csv"
    assert main(["light", str(usd), "--site", "43.6,3.9", "--tz", TZ, "--weather", str(path),
                 "--rays", "1000", "--sky-n", "4", "-o", str(out)]) == 0
    assert len(list(csv.DictReader(out.read_text().splitlines()))) == len(canopy)


def test_a_skipped_local_time_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "gap.csv"
    path.write_text("time,global\n2026-03-29T01:30,0\n2026-03-29T02:30,0\n")
    with pytest.raises(LeafsurfError, match="gap.csv: .*02:30.*UTC offset"):
        weather_day(path, *SITE, tz=TZ)


def test_day_ray_limit_counts_every_direction_and_band(tmp_path, canopy, capsys,  # noqa: F811
                                                       monkeypatch):
    """The day's rays are --rays x (--sky-n + sunlit steps) x bands with --scatter, refused
    by the one limit (LEAFSURF_LIMIT_RAYS) before the canopy is read, and the limit raised
    by the variable lets the same day run."""
    from leafsurf import LimitError
    from leafsurf.canopy.daylight import day_rays
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    sunlit = int(day.sunlit.sum())
    assert day_rays(day, rays=100, sky_n=4)[0] == 100 * (4 + sunlit)
    assert day_rays(day, rays=100, sky_n=4, scatter=True)[0] == 2 * 100 * (4 + sunlit)
    monkeypatch.setenv("LEAFSURF_LIMIT_RAYS", str(100 * (4 + sunlit) * 2 - 1))
    with pytest.raises(LimitError, match="LEAFSURF_LIMIT_RAYS"):
        light_day(canopy, day, rays=100, sky_n=4, scatter=True)
    usd = write_usd_canopy(tmp_path / "c.usda", canopy)
    out = tmp_path / "x.csv"
    argv = ["light", str(usd), "--site", "43.6,3.9", "--date", DATE, "--tz", TZ, "--rays",
            "100", "--sky-n", "4", "-o", str(out)]
    assert main(argv + ["--scatter"]) == 1
    err = capsys.readouterr().err
    assert (f"--rays 100 x (--sky-n 4 + {sunlit} sunlit steps) directions x 2 bands "
            f"(--scatter): {100 * (4 + sunlit) * 2:,} rays is over the limit") in err
    assert f"LEAFSURF_LIMIT_RAYS={100 * (4 + sunlit) * 2}" in err and not out.exists()
    assert main(argv) == 0                  # one band's rays: within it
    monkeypatch.setenv("LEAFSURF_LIMIT_RAYS", str(100 * (4 + sunlit) * 2))
    assert main(argv + ["--scatter"]) == 0


def test_day_sky_directions_limit(canopy):  # noqa: F811
    from leafsurf import LimitError
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    with pytest.raises(LimitError, match="LEAFSURF_LIMIT_SKY_DIRECTIONS=1000000"):
        light_day(canopy, day, rays=1, sky_n=1_000_000)


def test_light_day_of_a_path_and_its_sampling_warning(tmp_path, canopy):  # noqa: F811
    """A USD path is read as the command line reads it (its metersPerUnit), and a day
    whose rays hardly hit the leaves warns once."""
    usd = write_usd_canopy(tmp_path / "c.usdc", canopy)
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    with pytest.warns(Warning) as record:
        res = light_day(str(usd), day, rays=1, sky_n=2)
    texts = [str(w.message) for w in record if "fewer than 10 a leaf" in str(w.message)]
    assert len(texts) == 1, [str(w.message) for w in record]
    np.testing.assert_allclose(res.leaf_area, canopy.leaf_areas() * 1e-4)
