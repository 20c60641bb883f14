"""PAR and NIR: per-band, per-species optical properties (``read_optics`` and its errors),
the NIR band against exact sums (and Mitsuba: test_light_mitsuba), the day's absorbed NIR per
leaf against its irradiance split, and ``leafsurf light --optics``."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from leafsurf._errors import FormatError
from leafsurf.canopy.light import intercept
from leafsurf.canopy.scatter import NIR, PAR, Optics, SpectralOptics, read_optics
from leafsurf.canopy.scene import Canopy
from test_light import canopy  # noqa: F401  (fixture)
from test_light_theory import square

pytest.importorskip("pvlib")

from leafsurf.canopy.daylight import light_day  # noqa: E402
from leafsurf.canopy.sun import NIR_FRACTION, PAR_FRACTION, UMOL_PER_J, clear_sky_day  # noqa: E402
from leafsurf.canopy.usd import write_usd_canopy  # noqa: E402
from leafsurf.cli import main  # noqa: E402

SITE, DATE, TZ = (43.6, 3.9), "2026-06-21", "Europe/Paris"
HEADER = "species,band,reflectance,transmittance\n"


def write(tmp_path, text: str, name: str = "optics.csv"):
    path = tmp_path / name
    path.write_text(HEADER + text)
    return path


def two_species(c: Canopy, name: str = "bean") -> Canopy:
    """``c`` with its odd leaves renamed to species ``name``."""
    species = c.species.astype(object)
    species[1::2] = name
    return Canopy(c.prototypes, c.prototype_names, c.proto_index, c.matrix, c.plant_id,
                  c.leaf_id, c.rank, species.astype(str), stems=c.stems, units=c.units)


# --- the optics file ---------------------------------------------------------------------------

def test_read_optics_keeps_the_defaults_it_does_not_override(tmp_path):
    path = write(tmp_path, "soybean,par,0.08,0.04\nsoybean,nir,0.46,0.44\n*,par,0.11,0.06\n"
                 "\nsoil,nir,0.30,\n")
    o = read_optics(path, species=["soybean", "maize"])
    assert o.par["soybean"] == Optics(0.08, 0.04, PAR.soil)
    assert o.par[""] == Optics(0.11, 0.06, PAR.soil)               # '*': the other species
    assert o.nir["soybean"] == Optics(0.46, 0.44, 0.30)
    assert o.nir[""] == Optics(NIR.reflectance, NIR.transmittance, 0.30)   # NIR defaults
    assert SpectralOptics().par == PAR and SpectralOptics().nir == NIR


@pytest.mark.parametrize("body, line, match", [
    ("soybean,vis,0.1,0.05\n", 2, "band 'vis'"),
    ("soybean,par,0.6,0.5\n", 2, "reflectance + transmittance = 1.1"),
    ("soybean,par,0.1,0.05\nsoybean,PAR,0.1,0.05\n", 3, "already given on line 2"),
    ("soybean,par,0.1,0.05\nsoyben,nir,0.4,0.4\n", 3, "species 'soyben' is not in the canopy"),
    ("soybean,par,ten,0.05\n", 2, "reflectance 'ten'"),
    ("soybean,nir,0.4,1.2\n", 2, "transmittance '1.2'"),
    ("soil,par,0.1,0.2\n", 2, "soil transmits nothing"),
    ("soybean,par,0.1,\n", 2, "transmittance ''"),
    (",par,0.1,0.05\n", 2, "empty species"),
    ("soybean,par,0.1,0.05,9\n", 2, "5 fields, the header has 4"),
])
def test_read_optics_errors_name_the_file_and_line(tmp_path, body, line, match):
    path = write(tmp_path, body)
    with pytest.raises(FormatError, match=re.escape(match)) as info:
        read_optics(path, species=["soybean"])
    assert f"{path}, line {line}" in str(info.value)


def test_read_optics_with_a_byte_order_mark(tmp_path):
    """Spreadsheets' "CSV UTF-8" starts with a BOM: the header's first column is read."""
    path = tmp_path / "o.csv"
    path.write_bytes("species,band,reflectance,transmittance\nsoybean,par,0.08,0.04\n"
                     .encode("utf-8-sig"))
    assert read_optics(path).par["soybean"] == Optics(0.08, 0.04, PAR.soil)


def test_read_optics_needs_its_columns(tmp_path):
    path = tmp_path / "o.csv"
    path.write_text("species,band,reflectance\nsoybean,par,0.1\n")
    with pytest.raises(FormatError, match="line 1: no column 'transmittance'"):
        read_optics(path)


@pytest.mark.parametrize("data, match", [
    (b"species,band,reflectance,transmittance\n" + b"x" * 200_000, "not a CSV optics file"),
    (b"species,band\n\xff\xfe,par\n", "not a UTF-8 text CSV"),
])
def test_read_optics_refuses_a_file_that_is_not_csv_text(tmp_path, data, match):
    """A field longer than the csv module takes (csv.Error) or bytes that are not UTF-8: one
    error naming the file."""
    path = tmp_path / "o.csv"
    path.write_bytes(data)
    with pytest.raises(FormatError, match=match) as info:
        read_optics(path)
    assert "o.csv" in str(info.value)


# --- NIR against theory ------------------------------------------------------------------------

def test_nir_between_a_leaf_and_the_soil_is_the_geometric_series():
    """The NIR defaults (r 0.45, t 0.45, soil 0.25) scatter as the exact series says, and a
    SpectralOptics gives each band its own (band='par' is unchanged)."""
    leaf = square(100.0, 0.01)
    both = SpectralOptics()
    r = intercept(leaf, sun=(90, 0), rays=200_000, scatter=True, optics=both, band="nir",
                  seed=3)
    a, rr, t, s = NIR.absorptance, NIR.reflectance, NIR.transmittance, NIR.soil
    assert r.absorbed[0] == pytest.approx(a * (1 + t * s / (1 - rr * s)), abs=0.004)
    assert r.scatter["soil_absorbed"] == pytest.approx((1 - s) * t / (1 - rr * s), abs=0.004)
    p = intercept(leaf, sun=(90, 0), rays=50_000, scatter=True, optics=both, seed=3)
    a, rr, t, s = PAR.absorptance, PAR.reflectance, PAR.transmittance, PAR.soil
    assert p.absorbed[0] == pytest.approx(a * (1 + t * s / (1 - rr * s)), abs=0.004)


# --- the day's NIR -----------------------------------------------------------------------------

def test_day_nir_is_the_shortwave_rest_times_the_nir_absorptance(canopy):  # noqa: F811
    """Without scattering a leaf absorbs (1 - r - t) of what it intercepts in each band:
    its NIR (MJ) = its intercepted PAR (mol) x 0.52 / (0.48 x 4.57) MJ per mol x 0.10, and a
    species given its own NIR optics absorbs by them."""
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    assert day.daily_nir() == pytest.approx(
        day.daily_par() * NIR_FRACTION / (PAR_FRACTION * UMOL_PER_J))
    c = two_species(canopy)
    optics = SpectralOptics(nir={"bean": Optics(0.20, 0.20, 0.25)})
    res = light_day(c, day, rays=5_000, sky_n=16, optics=optics)
    mj_per_mol = NIR_FRACTION / (PAR_FRACTION * UMOL_PER_J)
    absorptance = np.where(c.species == "bean", 0.6, NIR.absorptance)
    np.testing.assert_allclose(res.nir_absorbed_total,
                               res.intercepted_total * mj_per_mol * absorptance, rtol=1e-9)
    np.testing.assert_allclose(res.absorbed_total, res.intercepted_total * PAR.absorptance,
                               rtol=1e-9)
    assert res.bands == ("par", "nir")
    assert light_day(c, day, rays=2_000, sky_n=8, bands=["par"]).nir_absorbed is None
    with pytest.raises(ValueError, match="must include 'par'"):
        light_day(c, day, rays=2_000, bands=["nir"])


def test_day_nir_with_scattering_conserves_the_band(canopy):  # noqa: F811
    """With scattering, each band's walk: NIR absorbed by the canopy is below the NIR the
    leaves intercept x (1 - r - t) + what they scatter onto each other, and above the
    black-leaf share; PAR is as a PAR-only run with the same seed."""
    day = clear_sky_day(*SITE, DATE, tz=TZ)
    both = light_day(canopy, day, rays=4_000, sky_n=8, scatter=True)
    par = light_day(canopy, day, rays=4_000, sky_n=8, scatter=True, bands="par")
    np.testing.assert_allclose(both.absorbed, par.absorbed, rtol=1e-12)
    mj_per_mol = NIR_FRACTION / (PAR_FRACTION * UMOL_PER_J)
    nir_in = both.intercepted_total.sum() * mj_per_mol
    assert NIR.absorptance * nir_in < both.nir_absorbed_total.sum() < nir_in


# --- the CSV and the command line --------------------------------------------------------------

def test_cli_optics_per_species(tmp_path, canopy):  # noqa: F811
    c = two_species(canopy)
    usd = write_usd_canopy(tmp_path / "c.usda", c)
    opt = write(tmp_path, "bean,par,0.20,0.20\nbean,nir,0.20,0.20\n")
    out = tmp_path / "day.csv"
    assert main(["light", str(usd), "--site", "43.6,3.9", "--date", DATE, "--tz", TZ,
                 "--rays", "4000", "--sky-n", "8", "--optics", str(opt), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert list(rows[0])[:5] == ["leaf", "plant_id", "leaf_id", "rank", "species"]
    assert list(rows[0])[-2:] == ["nir_absorbed_mj_m2_d", "nir_absorbed_mj_d"]
    assert [r["species"] for r in rows] == c.species.tolist()
    for r in rows:
        a_par = 0.6 if r["species"] == "bean" else PAR.absorptance
        a_nir = 0.6 if r["species"] == "bean" else NIR.absorptance
        pi = float(r["par_intercepted_mol_d"])
        assert float(r["par_absorbed_mol_d"]) == pytest.approx(a_par * pi, rel=1e-9)
        assert float(r["nir_absorbed_mj_d"]) == pytest.approx(
            a_nir * pi * NIR_FRACTION / (PAR_FRACTION * UMOL_PER_J), rel=1e-9)
    par_only = tmp_path / "par.csv"
    assert main(["light", str(usd), "--site", "43.6,3.9", "--date", DATE, "--tz", TZ,
                 "--rays", "2000", "--sky-n", "8", "--bands", "par", "-o",
                 str(par_only)]) == 0
    assert "nir_absorbed_mj_d" not in next(csv.reader(par_only.read_text().splitlines()))


@pytest.mark.parametrize("text, extra, match", [
    ("beans,nir,0.4,0.4\n", [], "line 2: species 'beans' is not in the canopy"),
    ("bean,nir,0.5,0.5\n", [], "line 2: reflectance + transmittance"),
    ("bean,nir,0.4,0.4\n", ["--reflectance", "0.1"], "not both"),
])
def test_cli_optics_errors_write_nothing(tmp_path, canopy, capsys, text, extra, match):  # noqa: F811
    usd = write_usd_canopy(tmp_path / "c.usda", two_species(canopy))
    opt = write(tmp_path, text)
    out = tmp_path / "day.csv"
    assert main(["light", str(usd), "--site", "43.6,3.9", "--date", DATE, "--rays", "1000",
                 "--optics", str(opt), *extra, "-o", str(out)]) != 0
    err = capsys.readouterr().err
    assert match in err and (str(opt) in err or "not both" in match)
    assert not out.exists()
    assert main(["light", str(usd), "--sun", "50,10", "--bands", "par", "-o", str(out)]) != 0
    assert "--bands needs --site" in capsys.readouterr().err
