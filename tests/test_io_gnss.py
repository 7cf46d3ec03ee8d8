"""GNSS: gnss.csv round trip and errors; NMEA GGA/RMC (checksums, MSL altitude, RMC dates) on a real log."""

from __future__ import annotations

import calendar

import numpy as np
import pytest

from sapling_jax.io import GnssFixes, InputError, read_gnss, write_gnss_csv
from sapling_jax.io.nmea import nmea_checksum

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path


def _fixes(n=10, seed=0, cov=True):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, 3, 3))
    return GnssFixes(1_700_000_000_123_456_789 + np.arange(n) * 500_000_000, 51.76 + rng.normal(size=n) * 1e-4,
                     -1.25 + rng.normal(size=n) * 1e-4, 80 + rng.normal(size=n),
                     A @ np.swapaxes(A, 1, 2) if cov else None, rng.integers(1, 6, n), "msl")


@pytest.mark.parametrize("cov", [True, False])
def test_csv_round_trip_is_lossless(tmp_path, cov):
    f = _fixes(cov=cov)
    g = read_gnss(write_gnss_csv(tmp_path / "gnss.csv", f))
    np.testing.assert_array_equal(g.t_ns, f.t_ns)
    for k in ("lat_deg", "lon_deg", "alt_m", "quality"):
        np.testing.assert_array_equal(getattr(g, k), getattr(f, k))
    assert g.alt_ref == "msl"
    if cov:
        np.testing.assert_array_equal(g.cov_enu, f.cov_enu)
    else:
        assert g.cov_enu is None


def test_csv_by_column_name_with_sec_nsec(tmp_path):
    p = tmp_path / "gnss.csv"
    p.write_text("sec,nsec,latitude,longitude,altitude\n1700000000,5,51.5,-1.25,80.5\n1700000001,0,51.6,-1.26,81\n")
    g = read_gnss(p)
    np.testing.assert_array_equal(g.t_ns, [1_700_000_000_000_000_005, 1_700_000_001_000_000_000])
    np.testing.assert_array_equal(g.lat_deg, [51.5, 51.6])
    assert g.alt_ref == "ellipsoid" and g.quality is None and g.cov_enu is None


CSV_BAD = {
    "missing column": ("time_ns,lat_deg,lon_deg\n1,2,3\n", "lacks column", 1),
    "truncated row": ("time_ns,lat_deg,lon_deg,alt_m\n1,51,1,80\n2,51,1\n", "3 columns, expected 4", 3),
    "NaN": ("time_ns,lat_deg,lon_deg,alt_m\n1,51,1,80\n2,nan,1,80\n", "not finite", 3),
    "float stamp": ("time_ns,lat_deg,lon_deg,alt_m\n1.5,51,1,80\n", "not an integer", 2),
    "latitude range": ("time_ns,lat_deg,lon_deg,alt_m\n1,91,1,80\n", "out of range", 2),
    "stamps": ("time_ns,lat_deg,lon_deg,alt_m\n2,51,1,80\n2,51,1,80\n", "not strictly increasing", 3),
    "partial covariance": ("time_ns,lat_deg,lon_deg,alt_m,cov_ee\n1,2,3,4,5\n", "covariance needs", 1),
    "alt_ref": ("# alt_ref: geoid\ntime_ns,lat_deg,lon_deg,alt_m\n", "alt_ref", 1),
}


@pytest.mark.parametrize("case", sorted(CSV_BAD))
def test_csv_malformed(tmp_path, case):
    text, match, line = CSV_BAD[case]
    p = tmp_path / "gnss.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as e:
        read_gnss(p)
    assert e.value.line == line and e.value.path == str(p)


# --- NMEA ----------------------------------------------------------------------------------------------------

def _sentence(body: str) -> str:
    return f"${body}*{nmea_checksum(body):02X}"


def test_nmea_checksum_known_value():
    # from the real Android log: the checksum of this GGA is 0x63
    assert nmea_checksum("GPGGA,234257.00,3725.590397,N,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,") == 0x63


def test_nmea_midnight_rollover_and_south_west(tmp_path):
    p = tmp_path / "log.nmea"
    p.write_text("\n".join([
        _sentence("GNRMC,235959.50,A,3345.000000,S,07030.000000,W,0.0,,311223,,,A"),
        _sentence("GNGGA,235959.50,3345.000000,S,07030.000000,W,4,12,0.8,512.3,M,30.1,M,,"),
        _sentence("GNGSV,3,1,12,01,40,083,46"),  # other sentences: checked, then skipped
        _sentence("GNGGA,000000.25,3345.000000,S,07030.000060,W,4,12,0.8,512.4,M,30.1,M,,"),
        _sentence("GNGGA,000001.00,,,,,0,0,,,M,,M,,"),  # no fix: dropped
    ]) + "\n")
    g = read_gnss(p)
    t0 = calendar.timegm((2023, 12, 31, 23, 59, 59)) * 10**9 + 500_000_000
    np.testing.assert_array_equal(g.t_ns, [t0, t0 + 750_000_000])  # the second fix is on 1 January 2024
    np.testing.assert_allclose(g.lat_deg, -33.75)
    np.testing.assert_allclose(g.lon_deg, [-70.5, -(70 + 30.00006 / 60)])
    np.testing.assert_allclose(g.alt_m, [512.3, 512.4])
    assert g.alt_ref == "msl"
    np.testing.assert_allclose(g.meta["geoid_sep_m"], 30.1)
    np.testing.assert_array_equal(g.quality, [4, 4])


NMEA_BAD = {
    "bad checksum": ("$GPGGA,234257.00,3725.590397,N,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,*64", "checksum", 2),
    "no checksum": ("$GPGGA,234257.00,3725.590397,N,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,", "no NMEA", 2),
    "truncated": (_sentence("GPGGA,234257.00,3725.590397,N,12210.422534"), "fields", 2),
    "bad latitude": (_sentence("GPGGA,234257.00,37x5.590397,N,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,"),
                     "coordinate", 2),
    "bad hemisphere": (_sentence("GPGGA,234257.00,3725.590397,E,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,"),
                       "coordinate", 2),
    "NaN altitude": (_sentence("GPGGA,234257.00,3725.590397,N,12210.422534,W,1,24,0.4,nan,M,-28.4,M,,"),
                     "not finite", 2),
    "bad time": (_sentence("GPGGA,254257.00,3725.590397,N,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,"), "UTC time", 2),
}


@pytest.mark.parametrize("case", sorted(NMEA_BAD))
def test_nmea_malformed(tmp_path, case):
    line, match, lineno = NMEA_BAD[case]
    p = tmp_path / "log.nmea"
    p.write_text(_sentence("GPRMC,234257.00,A,3725.590397,N,12210.422534,W,000.0,,071123,,,A") + "\n" + line + "\n")
    with pytest.raises(InputError, match=match) as e:
        read_gnss(p)
    assert e.value.line == lineno and e.value.path == str(p)


def test_nmea_without_rmc_date(tmp_path):
    p = tmp_path / "log.nmea"
    p.write_text(_sentence("GPGGA,234257.00,3725.590397,N,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,") + "\n")
    with pytest.raises(InputError, match="RMC"):
        read_gnss(p)


@pytest.mark.real
def test_real_android_nmea():
    path = real_path("nmea", "pixel6.nmea")
    g = read_gnss(path)
    lines = [ln for ln in path.read_text().splitlines() if "GGA," in ln]
    assert len(g) == len(lines) == 48
    # first GGA by hand: 3725.590397 N, 12210.422534 W, 51.9 m above MSL, geoid −28.4 m, 7 Nov 2023 23:42:57 UTC
    assert g.lat_deg[0] == pytest.approx(37 + 25.590397 / 60, abs=1e-12)
    assert g.lon_deg[0] == pytest.approx(-(122 + 10.422534 / 60), abs=1e-12)
    assert g.alt_m[0] == 51.9 and g.alt_ref == "msl" and g.meta["geoid_sep_m"][0] == -28.4
    assert g.t_ns[0] == calendar.timegm((2023, 11, 7, 23, 42, 57)) * 10**9
    # the logger appended the phone's Unix ms clock to every line: it agrees with the RMC date + GGA time to < 1 s
    phone_ms = np.array([int(ln.rsplit(",", 1)[1]) for ln in lines])
    dt = g.t_ns * 1e-6 - phone_ms
    assert np.all(np.abs(dt) < 1000)
    assert np.all(np.diff(g.t_ns) > 0) and set(g.quality) == {1}
