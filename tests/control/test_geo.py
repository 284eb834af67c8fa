import numpy as np
import pytest

from control.geo import WGS84_A_M, WGS84_E2, GeoPoint, ned_to_point, point_to_ned, to_geodetic, to_ned

HOME = GeoPoint(47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)


def _ecef(lat_deg, lon_deg, h_m):
    phi, lam = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A_M / np.sqrt(1 - WGS84_E2 * np.sin(phi) ** 2)
    return np.array([(n + h_m) * np.cos(phi) * np.cos(lam), (n + h_m) * np.cos(phi) * np.sin(lam),
                     (n * (1 - WGS84_E2) + h_m) * np.sin(phi)])


def _exact_ned(p: GeoPoint, home: GeoPoint) -> np.ndarray:
    """The exact WGS84 ECEF → local NED rotation, the reference the flat-earth projection is measured against."""
    d = _ecef(p.lat_deg, p.lon_deg, p.alt_amsl_m) - _ecef(home.lat_deg, home.lon_deg, home.alt_amsl_m)
    phi, lam = np.radians(home.lat_deg), np.radians(home.lon_deg)
    r = np.array([[-np.sin(phi) * np.cos(lam), -np.sin(phi) * np.sin(lam), np.cos(phi)],
                  [-np.sin(lam), np.cos(lam), 0.0],
                  [-np.cos(phi) * np.cos(lam), -np.cos(phi) * np.sin(lam), -np.sin(phi)]])
    return r @ d


def test_home_is_the_origin():
    np.testing.assert_allclose(point_to_ned(HOME, HOME), 0.0, atol=1e-9)


def test_a_known_offset():
    # one arc-minute of latitude is close to one nautical mile (1852 m) at mid latitudes
    p = GeoPoint(HOME.lat_deg + 1 / 60, HOME.lon_deg, HOME.alt_amsl_m + 10.0)
    ned = point_to_ned(p, HOME)
    assert ned[0] == pytest.approx(1853.0, abs=2.0)
    assert ned[1] == pytest.approx(0.0, abs=1e-9)
    assert ned[2] == pytest.approx(-10.0)
    # east: a degree of longitude shrinks with cos(lat)
    q = GeoPoint(HOME.lat_deg, HOME.lon_deg + 0.001, HOME.alt_amsl_m)
    assert point_to_ned(q, HOME)[1] == pytest.approx(75.5, abs=0.3)


@pytest.mark.parametrize("offset", [(100.0, 0.0, 0.0), (0.0, 100.0, -20.0), (70.0, -70.0, -5.0)])
def test_error_against_exact_wgs84_over_100_m_is_under_a_centimetre(offset):
    p = ned_to_point(np.array(offset), HOME)
    np.testing.assert_allclose(_exact_ned(p, HOME), offset, atol=0.01)


def test_round_trip_vectorized_and_across_the_antimeridian():
    rng = np.random.default_rng(0)
    ned = rng.uniform(-500, 500, size=(50, 3))
    for home in (HOME, GeoPoint(-33.9, 179.9999, 10.0)):
        lat, lon, alt = to_geodetic(ned, home)
        assert np.all(np.abs(lon) <= 180.0)
        np.testing.assert_allclose(to_ned(lat, lon, alt, home), ned, atol=1e-6)
    p = ned_to_point(np.array([1.0, 2.0, -3.0]), HOME)
    assert isinstance(p, GeoPoint) and p.alt_amsl_m == pytest.approx(491.0)
