"""The sun over a day: positions, and the direct and diffuse PAR reaching the canopy.

Sun positions come from pvlib's solar position algorithm (NREL SPA, ``pvlib.solarposition``),
clear-sky irradiance from pvlib's Ineichen-Perez model (Linke turbidity from pvlib's monthly
climatology), and measured hourly radiation from a CSV (:func:`read_weather`). When only the
global radiation is known it is split into direct and diffuse parts by the Erbs et al. (1982)
correlation (``pvlib.irradiance.erbs``).

Units and conventions:

* irradiance on the **horizontal**: W m-2 of global (shortwave) radiation in, µmol m-2 s-1 of
  PAR out; PAR = ``PAR_FRACTION`` x global x ``UMOL_PER_J`` (0.48 of the shortwave energy is
  in 400-700 nm, Szeicz 1974, Solar Energy 16:137; 4.57 µmol J-1 of PAR for daylight, McCree
  1972, Agric. Meteorol. 10:443), the same factors for the direct and diffuse parts;
* **NIR** is the rest of the shortwave, ``NIR_FRACTION`` = 1 - 0.48 = 0.52 of the global
  radiation, in W m-2, split into direct and diffuse as the PAR is. This is the two-band
  split of crop canopy models (Goudriaan & van Laar 1994, *Modelling potential crop growth
  processes*, Kluwer, take 0.5 / 0.5; here the few per cent of UV below 400 nm go
  with the NIR so that PAR + NIR is the whole shortwave). Diffuse light is in fact richer in
  PAR than the direct beam (Spitters et al. 1986, Agric. For. Meteorol. 38:217); one split
  for both keeps the measured global radiation's total;
* sun **elevation** (apparent, with refraction) and **azimuth** in degrees, azimuth clockwise
  from north, the convention of :mod:`leafsurf.canopy.light` (north = +y, east = +x of the
  canopy);
* times are the **midpoints** of the steps (e.g. 00:30, 01:30, ... for hourly steps), in the
  site's time zone; a step's PAR times its length integrates the day (midpoint rule).

pvlib is an optional dependency: ``pip install 'leafsurf[light]'``.

Examples
--------
>>> day = clear_sky_day(43.6, 3.9, "2026-06-21", tz="Europe/Paris")
>>> len(day.times), round(float(day.elevation.max()), 1)
(24, 69.6)
>>> 35 < day.daily_par() < 75            # mol m-2 d-1 of PAR on a clear midsummer day
True
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._atomic import read_csv_rows
from .._errors import LeafsurfError, MissingDependencyError

__all__ = ["DayIrradiance", "clear_sky_day", "read_weather", "weather_day", "check_site",
           "solar_position", "day_times", "PAR_FRACTION", "UMOL_PER_J", "NIR_FRACTION"]

PAR_FRACTION = 0.48          # PAR share of global shortwave energy (Szeicz 1974)
UMOL_PER_J = 4.57            # µmol of PAR photons per J of PAR, daylight (McCree 1972)
NIR_FRACTION = 1.0 - PAR_FRACTION   # the rest of the shortwave (module docstring)
MAX_GLOBAL = 1400.0          # W m-2: above the solar constant's horizontal share, not W m-2
MIN_STEP_MINUTES = 1
MAX_STEP_MINUTES = 180
MAX_WEATHER_ROWS = 100_000
YEARS = (1900, 2100)         # pvlib's SPA is valid -2000..6000; the Linke climatology is not


def _pandas_pvlib():
    try:
        import pandas as pd
        import pvlib
    except ImportError:
        raise MissingDependencyError("sun positions and irradiance need pvlib: "
                                     "pip install 'leafsurf[light]' (or pip install pvlib)"
                                     ) from None
    return pd, pvlib


# --- the site and the day ----------------------------------------------------------------------

def check_site(latitude: float, longitude: float) -> tuple[float, float]:
    """``(latitude, longitude)`` in degrees as floats, or ValueError naming the bad one.

    Latitude in [-90, 90] (north positive), longitude in [-180, 180] (east positive).
    """
    out = []
    for name, v, lim in (("latitude", latitude, 90.0), ("longitude", longitude, 180.0)):
        try:
            f = float(v)
        except (TypeError, ValueError):
            f = float("nan")
        if not (math.isfinite(f) and -lim <= f <= lim):
            raise ValueError(f"site: {name} {v!r} is out of range [-{lim:g}, {lim:g}] degrees")
        out.append(f)
    return out[0], out[1]


def _check_date(date) -> _dt.date:
    if isinstance(date, _dt.datetime):
        date = date.date()
    if not isinstance(date, _dt.date):
        try:
            date = _dt.date.fromisoformat(str(date))
        except ValueError:
            raise ValueError(f"date: expected YYYY-MM-DD, got {date!r}") from None
    if not YEARS[0] <= date.year <= YEARS[1]:
        raise ValueError(f"date: year {date.year} is out of range {YEARS[0]}-{YEARS[1]}")
    return date


def _check_tz(tz: str | None, longitude: float) -> str:
    """A time zone name; None gives the site's mean solar offset as a fixed 'Etc/GMT' zone."""
    if tz is None:
        hours = int(round(longitude / 15.0))
        return "UTC" if hours == 0 else f"Etc/GMT{-hours:+d}"     # Etc/GMT signs are inverted
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError
    try:
        ZoneInfo(str(tz))
    except (ZoneInfoNotFoundError, ValueError):
        raise ValueError(f"tz: unknown time zone {tz!r} (expected an IANA name such as "
                         "'Europe/Paris' or 'UTC')") from None
    return str(tz)


def day_times(date, *, tz: str, step_minutes: int = 60):
    """Midpoints of the steps covering one local day, a tz-aware ``pandas.DatetimeIndex``.

    Parameters
    ----------
    date : str (YYYY-MM-DD) or datetime.date
    tz : str
        IANA time zone name.
    step_minutes : int
        Step length, minutes; must divide the day (1 to 180).
    """
    pd, _ = _pandas_pvlib()
    date = _check_date(date)
    step = int(step_minutes)
    if not (MIN_STEP_MINUTES <= step <= MAX_STEP_MINUTES) or 1440 % step:
        raise ValueError(f"step_minutes: expected a divisor of 1440 in [{MIN_STEP_MINUTES}, "
                         f"{MAX_STEP_MINUTES}], got {step_minutes!r}")
    start, seconds = _local_day(date, tz)
    if seconds % (60 * step):
        raise ValueError(f"step_minutes: {step} min does not divide {date}'s "
                         f"{seconds / 3600:g} h in {tz} (a daylight-saving change); use a "
                         "step that divides 60 min")
    return pd.date_range(start + pd.Timedelta(minutes=step / 2),
                         periods=int(seconds // (60 * step)), freq=f"{step}min")


def _local_day(date: _dt.date, tz: str):
    """The local midnight starting ``date`` in ``tz`` (a tz-aware Timestamp) and the day's
    real length in seconds: 82,800 or 90,000 on a daylight-saving change, not 86,400."""
    pd, _ = _pandas_pvlib()
    start, end = (pd.Timestamp(d).tz_localize(tz, nonexistent="shift_forward",
                                              ambiguous=True)
                  for d in (date, date + _dt.timedelta(days=1)))
    return start, float((end - start).total_seconds())


def solar_position(latitude: float, longitude: float, times, *, altitude: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Apparent sun elevation and azimuth, degrees, at ``times`` (tz-aware DatetimeIndex).

    Azimuth clockwise from north (pvlib's convention and :mod:`leafsurf.canopy.light`'s).
    """
    _, pvlib = _pandas_pvlib()
    lat, lon = check_site(latitude, longitude)
    sp = pvlib.solarposition.get_solarposition(times, lat, lon, altitude=altitude)
    return (np.asarray(sp["apparent_elevation"], dtype=float),
            np.asarray(sp["azimuth"], dtype=float))


# --- the day's irradiance ----------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class DayIrradiance:
    """PAR reaching the top of the canopy over one day, step by step.

    Attributes
    ----------
    times : pandas.DatetimeIndex
        Step midpoints, site time zone.
    step_seconds : float
        Length of one step, s.
    elevation, azimuth : (k,) float
        Sun position at each step, degrees (module convention).
    direct_par, diffuse_par : (k,) float
        Direct-beam and diffuse PAR on the horizontal, µmol m-2 s-1 (0 at night).
    latitude, longitude : float
        Site, degrees.
    source : str
        'clear-sky (Ineichen)' or the weather file's name.
    """

    times: object
    step_seconds: float
    elevation: np.ndarray
    azimuth: np.ndarray
    direct_par: np.ndarray
    diffuse_par: np.ndarray
    latitude: float
    longitude: float
    source: str

    @property
    def sunlit(self) -> np.ndarray:
        """(k,) bool: steps whose sun is above the horizon with a direct beam."""
        return (self.elevation > 0) & (self.direct_par > 0)

    def daily_par(self) -> float:
        """Global PAR on the horizontal over the day, mol m-2 d-1."""
        return float((self.direct_par + self.diffuse_par).sum() * self.step_seconds * 1e-6)

    @property
    def direct_nir(self) -> np.ndarray:
        """(k,) direct-beam NIR on the horizontal, W m-2 (``NIR_FRACTION`` of the shortwave)."""
        return self.direct_par * (NIR_FRACTION / (PAR_FRACTION * UMOL_PER_J))

    @property
    def diffuse_nir(self) -> np.ndarray:
        """(k,) diffuse NIR on the horizontal, W m-2."""
        return self.diffuse_par * (NIR_FRACTION / (PAR_FRACTION * UMOL_PER_J))

    def daily_nir(self) -> float:
        """Global NIR on the horizontal over the day, MJ m-2 d-1."""
        return float((self.direct_nir + self.diffuse_nir).sum() * self.step_seconds * 1e-6)


def _to_par(w_m2: np.ndarray) -> np.ndarray:
    return np.asarray(w_m2, dtype=float) * (PAR_FRACTION * UMOL_PER_J)


def clear_sky_day(latitude: float, longitude: float, date, *, tz: str | None = None,
                  step_minutes: int = 60, altitude: float = 0.0) -> DayIrradiance:
    """A clear day at a site: sun positions and the Ineichen-Perez clear-sky direct and
    diffuse irradiance (pvlib), as PAR.

    Parameters
    ----------
    latitude, longitude : float
        Degrees, north and east positive.
    date : str (YYYY-MM-DD) or datetime.date
        Local date, years 1900-2100.
    tz : str, optional
        IANA time zone of the local times; default the fixed offset of the longitude.
    step_minutes : int
        Step length, minutes (divisor of 1440, at most 180).
    altitude : float
        Site altitude, m.

    Returns
    -------
    DayIrradiance
    """
    _, pvlib = _pandas_pvlib()
    lat, lon = check_site(latitude, longitude)
    tz = _check_tz(tz, lon)
    times = day_times(date, tz=tz, step_minutes=step_minutes)
    loc = pvlib.location.Location(lat, lon, tz=tz, altitude=altitude)
    sp = loc.get_solarposition(times)
    cs = loc.get_clearsky(times, model="ineichen", solar_position=sp)
    el = np.asarray(sp["apparent_elevation"], dtype=float)
    up = el > 0
    direct_h = np.where(up, np.asarray(cs["dni"], float) * np.sin(np.radians(el)), 0.0)
    diffuse_h = np.where(up, np.asarray(cs["dhi"], float), 0.0)
    return DayIrradiance(times, 60.0 * step_minutes, el, np.asarray(sp["azimuth"], float),
                         _to_par(direct_h), _to_par(diffuse_h), lat, lon,
                         "clear-sky (Ineichen)")


# --- measured weather ----------------------------------------------------------------------------

_TIME_NAMES = ("time", "datetime", "timestamp")
_GLOBAL_NAMES = ("global", "ghi", "global_w_m2", "rg")
_DIFFUSE_NAMES = ("diffuse", "dhi", "diffuse_w_m2")


def _column(header: list[str], names: tuple, path: str, required: bool) -> int | None:
    low = [h.strip().lower() for h in header]
    for n in names:
        if n in low:
            return low.index(n)
    if required:
        raise LeafsurfError(f"{path}, line 1: no column {names[0]!r} (accepted names: "
                            f"{', '.join(names)}; header is {', '.join(header)})")
    return None


def read_weather(path: str | os.PathLike, *, tz: str | None = None) -> dict:
    """Read measured radiation from a CSV: one row per step, regular steps, no gaps.

    Columns (header names, case-free): ``time`` (ISO 8601, e.g. ``2026-07-01T13:00``; the
    step's midpoint or its start, see :func:`weather_day`; naive times are in ``tz``),
    ``global`` (global horizontal shortwave radiation, W m-2) and optionally ``diffuse``
    (diffuse horizontal, W m-2). Other columns are ignored.

    Parameters
    ----------
    path : str or path-like
    tz : str, optional
        Time zone of naive times (default UTC).

    Returns
    -------
    dict
        ``times`` (tz-aware DatetimeIndex), ``global`` and ``diffuse`` ((k,) float, W m-2;
        ``diffuse`` is None when absent), ``step_seconds``.

    Raises
    ------
    LeafsurfError
        Naming the file and line: missing columns, unparsable or missing values, negative or
        implausible radiation (more than 1400 W m-2: not W m-2, e.g. J cm-2 or µmol m-2 s-1),
        diffuse above global, times not increasing, irregular steps or a gap.
    """
    pd, _ = _pandas_pvlib()
    path = str(path)
    tz = "UTC" if tz is None else tz
    rows = read_csv_rows(path, "weather file", LeafsurfError)
    if len(rows) < 3:
        raise LeafsurfError(f"{path}: expected a header and at least 2 rows, got {len(rows)} "
                            "line(s)")
    if len(rows) > MAX_WEATHER_ROWS + 1:
        raise LeafsurfError(f"{path}: {len(rows) - 1} rows, more than the limit "
                            f"{MAX_WEATHER_ROWS}")
    header = rows[0]
    it = _column(header, _TIME_NAMES, path, True)
    ig = _column(header, _GLOBAL_NAMES, path, True)
    idf = _column(header, _DIFFUSE_NAMES, path, False)
    times, glob, diff = [], [], []
    for line, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            raise LeafsurfError(f"{path}, line {line}: empty line (a gap in the record)")
        need = max(i for i in (it, ig, idf) if i is not None)
        if len(row) <= need:
            raise LeafsurfError(f"{path}, line {line}: {len(row)} fields, expected at least "
                                f"{need + 1}")
        try:
            t = pd.Timestamp(row[it].strip())
        except ValueError:
            raise LeafsurfError(f"{path}, line {line}: time {row[it]!r} is not ISO 8601"
                                ) from None
        if t is pd.NaT:
            raise LeafsurfError(f"{path}, line {line}: missing time")
        times.append(t)
        for col, name, out in ((ig, "global", glob), (idf, "diffuse", diff)):
            if col is None:
                continue
            cell = row[col].strip()
            try:
                v = float(cell)
            except ValueError:
                v = float("nan")
            if not math.isfinite(v):
                raise LeafsurfError(f"{path}, line {line}: {name} {cell!r} is missing or not a "
                                    "number (a gap in the record)")
            if v < -5.0:                                       # pyranometer night offsets
                raise LeafsurfError(f"{path}, line {line}: {name} {v:g} W m-2 is negative")
            if v > MAX_GLOBAL:
                raise LeafsurfError(f"{path}, line {line}: {name} {v:g} is above "
                                    f"{MAX_GLOBAL:g} W m-2: expected W m-2 (convert J cm-2 "
                                    "per hour, MJ m-2 or µmol m-2 s-1 of PAR first)")
            out.append(max(v, 0.0))
        if idf is not None and diff[-1] > glob[-1] + 5.0:
            raise LeafsurfError(f"{path}, line {line}: diffuse {diff[-1]:g} W m-2 is above "
                                f"global {glob[-1]:g}")
    idx = pd.DatetimeIndex([t.tz_convert(tz) for t in _localize(times, tz, path)])
    dt = np.diff(np.asarray((idx - idx[0]).total_seconds(), dtype=float))
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise LeafsurfError(f"{path}, line {k + 3}: time {times[k + 1]} does not follow "
                            f"{times[k]}")
    step = float(dt[0])
    bad = np.flatnonzero(np.abs(dt - step) > 1e-6)
    if len(bad):
        k = int(bad[0])
        raise LeafsurfError(f"{path}, line {k + 3}: step of {dt[k] / 60:g} min after "
                            f"{times[k]}, expected {step / 60:g} min (a gap or irregular "
                            "steps)")
    if not (60 * MIN_STEP_MINUTES <= step <= 60 * MAX_STEP_MINUTES):
        raise LeafsurfError(f"{path}: step of {step / 60:g} min, expected {MIN_STEP_MINUTES} "
                            f"to {MAX_STEP_MINUTES} min")
    return {"times": idx, "global": np.array(glob),
            "diffuse": np.array(diff) if idf is not None else None, "step_seconds": step}


def _localize(times: list, tz: str, path: str) -> list:
    """The naive ``times`` in ``tz`` (aware ones as they are): all at once, so that the hour
    a daylight-saving change repeats (two rows stamped 02:30 in October) is told apart by
    its order."""
    pd, _ = _pandas_pvlib()
    naive = [k for k, t in enumerate(times) if t.tzinfo is None]
    if not naive:
        return times
    try:
        local = pd.DatetimeIndex([times[k] for k in naive]).tz_localize(tz, ambiguous="infer")
    except ValueError as exc:                    # pandas' nonexistent / ambiguous time errors
        raise LeafsurfError(f"{path}: {exc} in {tz} (a local time the daylight-saving change "
                            "skips or repeats: give times with their UTC offset, e.g. "
                            "2026-10-25T02:30+01:00)") from None
    out = list(times)
    for k, t in zip(naive, local):
        out[k] = t
    return out


def weather_day(path: str | os.PathLike, latitude: float, longitude: float, date=None, *,
                tz: str | None = None, times_at: str = "middle", altitude: float = 0.0
                ) -> DayIrradiance:
    """One day of measured radiation (:func:`read_weather`) at a site, as PAR.

    Parameters
    ----------
    path : str or path-like
        The CSV.
    latitude, longitude : float
        Degrees.
    date : str or datetime.date, optional
        The local day to take from the file (default: the file must hold exactly one day);
        every step of that day must be in the file.
    tz : str, optional
        IANA time zone of the site and of naive times in the file (default the longitude's
        fixed offset).
    times_at : {'middle', 'start', 'end'}
        What a row's time stamps: the middle of its step, its start, or its end (most
        loggers stamp the end of the averaging period).
    altitude : float
        Site altitude, m.

    Returns
    -------
    DayIrradiance
        Without a ``diffuse`` column the global radiation is split by the Erbs correlation.
    """
    pd, pvlib = _pandas_pvlib()
    from .._validate import check_choice
    check_choice(times_at, "times_at", ("middle", "start", "end"))
    lat, lon = check_site(latitude, longitude)
    tz = _check_tz(tz, lon)
    w = read_weather(path, tz=tz)
    step = w["step_seconds"]
    shift = {"middle": 0.0, "start": 0.5, "end": -0.5}[times_at] * step
    times = w["times"] + pd.Timedelta(seconds=shift)
    days = sorted(set(times.date))
    if date is None:
        if len(days) != 1:
            raise LeafsurfError(f"{path}: holds {len(days)} days ({days[0]} to {days[-1]}); "
                                "give the date")
        day = days[0]
    else:
        day = _check_date(date)
    keep = np.asarray(times.date == day)
    _check_date(day)
    seconds = _local_day(day, tz)[1]              # 23 or 25 h on a daylight-saving change
    per_day = seconds / step
    if per_day != int(per_day):
        raise LeafsurfError(f"{path}: steps of {step / 60:g} min do not divide {day}'s "
                            f"{seconds / 3600:g} h in {tz} (a daylight-saving change)")
    per_day = int(per_day)
    if keep.sum() != per_day:
        raise LeafsurfError(f"{path}: {int(keep.sum())} steps on {day}, expected {per_day} "
                            f"steps of {step / 60:g} min in its {seconds / 3600:g} h (a gap "
                            "in the record, or the wrong date)")
    times = times[keep]
    ghi = w["global"][keep]
    sp = pvlib.solarposition.get_solarposition(times, lat, lon, altitude=altitude)
    el = np.asarray(sp["apparent_elevation"], float)
    if w["diffuse"] is not None:
        dhi = np.minimum(w["diffuse"][keep], ghi)
    else:
        dhi = np.asarray(pvlib.irradiance.erbs(ghi, np.asarray(sp["apparent_zenith"], float),
                                               times)["dhi"], float)
        dhi = np.where(el > 0, np.minimum(dhi, ghi), ghi)
    direct_h = np.where(el > 0, ghi - dhi, 0.0)
    return DayIrradiance(times, step, el, np.asarray(sp["azimuth"], float), _to_par(direct_h),
                         _to_par(dhi), lat, lon, Path(path).name)
