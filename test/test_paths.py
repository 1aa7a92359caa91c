"""Tests of auv_nacfb.core.paths: analytic derivatives, geometry, search, config."""

import math
import re

import numpy as np
import pytest

from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.paths import DEFAULTS, Path, make_path

FD_STEP = 1e-5  # units of s
FD_RTOL = 1e-6
FD_ATOL = 1e-8  # for components that vanish
EXACT_RTOL = 1e-12
UNIT_TOL = 1e-12
NEAREST_ATOL = 1e-7  # units of s
NORMAL_OFFSETS = (-2.0, 0.5, 3.0)  # m along the principal normal

CONFIGS = {
    'spiral-paper': {'type': 'spiral'},
    'spiral-port-offset': {'type': 'spiral', 'spiral': {
        'radius': 20, 'angular_rate': -0.25, 'depth_rate': 0.5, 'depth_offset': 10.0,
        'centre_x': 5.0, 'centre_y': -7.0}},
    'helix-paper': {'type': 'helix'},
    'helix-port-descending': {'type': 'helix', 'helix': {
        'centre': [10.0, -5.0, 3.0], 'radius': 12.0, 'pitch': 8.0, 'direction': 'port',
        'start_angle': 1.0}},
    'helix-circle': {'type': 'helix', 'helix': {'radius': 30.0, 'pitch': 0}},
    'line-default': {'type': 'line'},
    'line-oblique': {'type': 'line', 'line': {'start': [1, 2, 3], 'direction': [3.0, -4.0, 1.0]}},
    'waypoints-natural': {'type': 'waypoints'},
    'waypoints-clamped': {'type': 'waypoints', 'waypoints': {
        'points': [0, 0, 2, 30, 10, 4, 40, 40, 8, 10, 60, 8, -20, 50, 12], 'boundary': 'clamped'}},
    'waypoints-not-a-knot': {'type': 'waypoints', 'waypoints': {
        'points': [0, 0, 2, 30, 10, 4, 40, 40, 8, 10, 60, 8], 'boundary': 'not-a-knot'}},
    'waypoints-two': {'type': 'waypoints', 'waypoints': {'points': [0, 0, 0, 10, 5, 2]}},
}
ARC_LENGTH = [name for name in CONFIGS if name.startswith(('helix', 'line'))]


def _interior_parameters(path: Path) -> list[float]:
    """Return parameters well inside the path's range, away from spline knots."""
    if math.isinf(path.s_max):
        low = -37.0 if math.isinf(path.s_min) else 0.3
        return [low, 0.7, 4.1, 25.3, 113.9]
    knots = path.knots
    return [float(k) for k in (knots[:-1] + 0.37 * np.diff(knots))] + [
        float(k) for k in (knots[:-1] + 0.81 * np.diff(knots))]


def _central_difference(function, s: float) -> np.ndarray:
    return (np.asarray(function(s + FD_STEP)) - np.asarray(function(s - FD_STEP))) / (2 * FD_STEP)


def _point(path: Path, s: float) -> tuple[float, float, float]:
    return path.derivatives(s)[0]


def _first(path: Path, s: float) -> tuple[float, float, float]:
    return path.derivatives(s)[1]


@pytest.fixture(params=list(CONFIGS), ids=list(CONFIGS))
def path(request) -> Path:
    """One path per entry of CONFIGS."""
    return make_path(CONFIGS[request.param])


def test_derivatives_match_central_differences(path):
    """dp/ds and d2p/ds2 equal central differences of p and dp/ds."""
    for s in _interior_parameters(path):
        _, dp, ddp = path.derivatives(s)
        np.testing.assert_allclose(
            dp, _central_difference(lambda t: _point(path, t), s), rtol=FD_RTOL, atol=FD_ATOL,
            err_msg=f'dp/ds at s = {s}')
        np.testing.assert_allclose(
            ddp, _central_difference(lambda t: _first(path, t), s), rtol=FD_RTOL, atol=FD_ATOL,
            err_msg=f'd2p/ds2 at s = {s}')


@pytest.mark.parametrize('name', [n for n in CONFIGS if n.startswith('waypoints')])
def test_waypoint_first_derivative_at_interior_knots(name):
    """dp/ds equals central differences of p at the spline knots too."""
    path = make_path(CONFIGS[name])
    for s in path.knots[1:-1]:
        np.testing.assert_allclose(
            path.derivatives(s)[1], _central_difference(lambda t: _point(path, t), s),
            rtol=FD_RTOL, atol=FD_ATOL, err_msg=f'dp/ds at knot s = {s}')


def test_derivatives_are_python_float_tuples(path):
    """derivatives() returns three 3-tuples of Python floats (hot-path contract)."""
    result = path.derivatives(1.5)
    assert isinstance(result, tuple) and len(result) == 3
    for vector in result:
        assert isinstance(vector, tuple) and len(vector) == 3
        assert all(type(value) is float for value in vector)


def test_spiral_equals_paper_eq_46():
    """The default spiral is eq (46): (50 cos 0.6s, 50 sin 0.6s, -s - 1)."""
    path = make_path({'type': 'spiral'})
    for s in (-3.0, 0.0, 1.0, 2.5, 40.0):
        np.testing.assert_allclose(
            path.derivatives(s)[0],
            (50 * math.cos(0.6 * s), 50 * math.sin(0.6 * s), -s - 1), rtol=EXACT_RTOL, atol=0)


def test_default_helix_reproduces_paper_spiral_geometry():
    """The default helix at arc length sqrt(901) s is the eq (46) point at s."""
    spiral = make_path({'type': 'spiral'})
    helix = make_path({'type': 'helix'})
    speed = math.sqrt(901.0)  # |dp/ds| of eq (46): sqrt((50 * 0.6)^2 + 1)
    for s in (0.0, 0.4, 3.0, 17.0):
        np.testing.assert_allclose(
            helix.derivatives(speed * s)[0], spiral.derivatives(s)[0], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize('name', ARC_LENGTH)
def test_arc_length_paths_have_unit_speed_and_orthogonal_acceleration(name):
    """Helix and line: |p'| = 1 and p' . p'' = 0."""
    path = make_path(CONFIGS[name])
    for s in _interior_parameters(path):
        _, dp, ddp = path.derivatives(s)
        assert np.linalg.norm(dp) == pytest.approx(1.0, abs=UNIT_TOL)
        assert np.dot(dp, ddp) == pytest.approx(0.0, abs=UNIT_TOL)


@pytest.mark.parametrize('radius, pitch', [(50.0, -2 * math.pi / 0.6), (12.0, 8.0), (3.0, 0.0)])
def test_helix_curvature(radius, pitch):
    """Helix curvature |p''| = R / (R^2 + c^2) with c = pitch / (2 pi)."""
    path = make_path({'type': 'helix', 'helix': {'radius': radius, 'pitch': pitch}})
    rise = pitch / (2 * math.pi)
    for s in (0.0, 2.0, 31.0):
        assert np.linalg.norm(path.derivatives(s)[2]) == pytest.approx(
            radius / (radius ** 2 + rise ** 2), rel=1e-12)


@pytest.mark.parametrize('pitch', [-5.0, 0.0, 5.0])
def test_helix_pitch_is_depth_change_per_turn(pitch):
    """One full turn returns above the start, pitch metres deeper."""
    radius = 7.0
    path = make_path({'type': 'helix', 'helix': {'radius': radius, 'pitch': pitch}})
    turn_length = 2 * math.pi * math.hypot(radius, pitch / (2 * math.pi))
    start, end = path.derivatives(0.0)[0], path.derivatives(turn_length)[0]
    np.testing.assert_allclose(end[:2], start[:2], atol=1e-9)
    assert end[2] - start[2] == pytest.approx(pitch, abs=1e-9)


@pytest.mark.parametrize('direction, sign', [('starboard', 1.0), ('port', -1.0)])
def test_helix_direction_sets_heading_rate(direction, sign):
    """Starboard: heading atan2(y', x') increases; port: it decreases."""
    path = make_path({'type': 'helix', 'helix': {'direction': direction, 'start_angle': 0.3}})
    arc = np.linspace(0.0, 250.0, 200)
    headings = np.unwrap([math.atan2(path.derivatives(s)[1][1], path.derivatives(s)[1][0])
                          for s in arc])
    assert np.all(sign * np.diff(headings) > 0.0)


def test_helix_start_point():
    """start_angle is measured from north towards east around the centre."""
    path = make_path({'type': 'helix', 'helix': {
        'centre': [1.0, 2.0, 3.0], 'radius': 4.0, 'start_angle': math.pi / 2}})
    np.testing.assert_allclose(path.derivatives(0.0)[0], (1.0, 6.0, 3.0), atol=1e-12)


def test_line_direction_is_normalised():
    """The line moves along the unit direction at unit speed."""
    path = make_path(CONFIGS['line-oblique'])
    p, dp, ddp = path.derivatives(2.0)
    unit = np.array([3.0, -4.0, 1.0]) / math.sqrt(26.0)
    np.testing.assert_allclose(dp, unit, rtol=1e-15)
    np.testing.assert_allclose(p, np.array([1.0, 2.0, 3.0]) + 2.0 * unit, rtol=1e-15)
    assert ddp == (0.0, 0.0, 0.0)


@pytest.mark.parametrize('name', [n for n in CONFIGS if n.startswith('waypoints')])
def test_waypoint_curve_passes_through_waypoints_at_chord_length(name):
    """Waypoint k is reached at the cumulative chord length s_k."""
    points = np.asarray(CONFIGS[name].get('waypoints', DEFAULTS['waypoints'])['points'], float)
    waypoints = points.reshape(-1, 3)
    chord = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))))
    path = make_path(CONFIGS[name])
    assert path.s_min == 0.0 and path.s_max == pytest.approx(chord[-1], rel=1e-15)
    for s, waypoint in zip(chord, waypoints, strict=True):
        np.testing.assert_allclose(path.derivatives(s)[0], waypoint, rtol=1e-12, atol=1e-12)


def test_waypoints_clamp_outside_range():
    """Outside [0, s_max] the spline returns its end values."""
    path = make_path(CONFIGS['waypoints-natural'])
    assert path.derivatives(-5.0) == path.derivatives(0.0)
    assert path.derivatives(path.s_max + 5.0) == path.derivatives(path.s_max)
    np.testing.assert_allclose(path.sample(np.array([-5.0, path.s_max + 5.0])),
                               [path.derivatives(0.0)[0], path.derivatives(path.s_max)[0]])


def test_waypoints_boundary_conditions():
    """clamped: p' = 0 at the ends; natural: p'' = 0 at the ends."""
    clamped = make_path(CONFIGS['waypoints-clamped'])
    natural = make_path({'type': 'waypoints', 'waypoints': {
        'points': CONFIGS['waypoints-clamped']['waypoints']['points']}})
    for s in (clamped.s_min, clamped.s_max):
        np.testing.assert_allclose(clamped.derivatives(s)[1], 0.0, atol=1e-12)
        np.testing.assert_allclose(natural.derivatives(s)[2], 0.0, atol=1e-12)


def test_sample_matches_derivatives(path):
    """sample(s) row k equals derivatives(s_k)[0]."""
    s = np.array(_interior_parameters(path) + [0.0])
    expected = np.array([path.derivatives(float(value))[0] for value in s])
    samples = path.sample(s)
    assert samples.shape == (s.size, 3)
    np.testing.assert_allclose(samples, expected, rtol=1e-12, atol=1e-10)


def _normal(dp, ddp) -> np.ndarray:
    """Return a unit vector normal to the tangent (the principal normal where it exists)."""
    tangent = np.asarray(dp) / np.linalg.norm(dp)
    candidate = np.asarray(ddp) - np.dot(ddp, tangent) * tangent
    if np.linalg.norm(candidate) < 1e-9:
        candidate = np.cross(tangent, [0.0, 0.0, 1.0])
        if np.linalg.norm(candidate) < 1e-9:
            candidate = np.cross(tangent, [1.0, 0.0, 0.0])
    return candidate / np.linalg.norm(candidate)


@pytest.mark.parametrize('name', [n for n in CONFIGS if not n.startswith('spiral')])
def test_nearest_parameter_recovers_normal_displacements(name):
    """A point moved off p(s) along the normal has s as nearest parameter."""
    path = make_path(CONFIGS[name])
    for s in _interior_parameters(path):
        p, dp, ddp = path.derivatives(s)
        for offset in NORMAL_OFFSETS:
            point = np.asarray(p) + offset * _normal(dp, ddp)
            found = path.nearest_parameter(point)
            if name == 'helix-circle':  # closed: parameters one turn apart are the same point
                turn = 2 * math.pi * path.radius
                found = s + math.remainder(found - s, turn)
            assert found == pytest.approx(s, abs=NEAREST_ATOL)


@pytest.mark.parametrize('name', [n for n in CONFIGS if n.startswith('spiral')])
def test_nearest_parameter_spiral_in_window_and_default_window(name):
    """Same for the spiral, in a window around s and in the default window."""
    path = make_path(CONFIGS[name])
    for s in (-37.0, 0.7, 25.3, 113.9):
        p, dp, ddp = path.derivatives(s)
        for offset in NORMAL_OFFSETS:
            point = np.asarray(p) + offset * _normal(dp, ddp)
            assert path.nearest_parameter(point, s - 3.0, s + 3.0) == pytest.approx(
                s, abs=NEAREST_ATOL)
            assert path.nearest_parameter(point) == pytest.approx(s, abs=NEAREST_ATOL)


def test_nearest_parameter_respects_window_and_range():
    """The search stays inside the window and the path range."""
    line = make_path({'type': 'line'})
    assert line.nearest_parameter([-10.0, 1.0, 0.0]) == 0.0
    assert line.nearest_parameter([50.0, 1.0, 0.0], s_hi=20.0) == pytest.approx(20.0)
    assert line.nearest_parameter([50.0, 1.0, 0.0], s_lo=60.0) == pytest.approx(60.0)
    waypoints = make_path(CONFIGS['waypoints-natural'])
    assert waypoints.nearest_parameter([1e4, 0.0, 0.0]) == pytest.approx(waypoints.s_max)
    with pytest.raises(ValueError):
        line.nearest_parameter([0.0, 0.0, 0.0], s_lo=5.0, s_hi=1.0)
    with pytest.raises(ValueError):
        line.nearest_parameter([0.0, 0.0])


def test_round_trip_through_config(path):
    """make_path(path.to_config()) rebuilds the same path."""
    rebuilt = make_path(path.to_config())
    assert type(rebuilt) is type(path)
    assert rebuilt.to_config() == path.to_config()
    for s in _interior_parameters(path):
        assert rebuilt.derivatives(s) == path.derivatives(s)


def test_other_sub_sections_are_ignored():
    """Only the sub-section named by type is read."""
    path = make_path({'type': 'line', 'helix': {'radius': -1.0}, 'line': {'start': [0, 0, 1]}})
    assert path.derivatives(0.0)[0] == (0.0, 0.0, 1.0)


def test_defaults_fill_missing_keys_and_are_not_mutated():
    """Missing keys take DEFAULTS, which make_path leaves untouched."""
    before = repr(DEFAULTS)
    path = make_path({'type': 'spiral', 'spiral': {'radius': 10.0}})
    assert path.to_config()['spiral'] == {**DEFAULTS['spiral'], 'radius': 10.0}
    make_path(path.to_config())
    assert repr(DEFAULTS) == before


@pytest.mark.parametrize('section, parameter', [
    ({'type': 'ellipse'}, 'path.type'),
    ({}, 'path.type'),
    ({'type': 'helix', 'helix': {'radius': 0.0}}, 'path.helix.radius'),
    ({'type': 'helix', 'helix': {'radius': -3.0}}, 'path.helix.radius'),
    ({'type': 'helix', 'helix': {'radius': 'big'}}, 'path.helix.radius'),
    ({'type': 'helix', 'helix': {'radius': True}}, 'path.helix.radius'),
    ({'type': 'helix', 'helix': {'pitch': math.nan}}, 'path.helix.pitch'),
    ({'type': 'helix', 'helix': {'direction': 'up'}}, 'path.helix.direction'),
    ({'type': 'helix', 'helix': {'centre': [0.0, 1.0]}}, 'path.helix.centre'),
    ({'type': 'helix', 'helix': {'raduis': 5.0}}, 'path.helix.raduis'),
    ({'type': 'helix', 'helix': [1, 2]}, 'path.helix'),
    ({'type': 'spiral', 'spiral': {'radius': -1}}, 'path.spiral.radius'),
    ({'type': 'spiral', 'spiral': {'angular_rate': 0}}, 'path.spiral.angular_rate'),
    ({'type': 'spiral', 'spiral': {'depth_rate': math.inf}}, 'path.spiral.depth_rate'),
    ({'type': 'spiral', 'spiral': {'centre_x': '3'}}, 'path.spiral.centre_x'),
    ({'type': 'line', 'line': {'direction': [0, 0, 0]}}, 'path.line.direction'),
    ({'type': 'line', 'line': {'direction': [1, math.inf, 0]}}, 'path.line.direction'),
    ({'type': 'line', 'line': {'start': 'origin'}}, 'path.line.start'),
    ({'type': 'waypoints', 'waypoints': {'points': [0, 0, 0, 1, 1]}}, 'path.waypoints.points'),
    ({'type': 'waypoints', 'waypoints': {'points': [0, 0, 0]}}, 'path.waypoints.points'),
    ({'type': 'waypoints', 'waypoints': {'points': []}}, 'path.waypoints.points'),
    ({'type': 'waypoints', 'waypoints': {'points': [0, 0, 0, 1, 'a', 1]}},
     'path.waypoints.points[4]'),
    ({'type': 'waypoints', 'waypoints': {'points': [0, 0, 0, 1, 1, 1], 'boundary': 'periodic'}},
     'path.waypoints.boundary'),
])
def test_bad_configs_name_the_parameter(section, parameter):
    """Each bad value raises ConfigError whose message starts with its parameter."""
    with pytest.raises(ConfigError, match=f'^{re.escape(parameter)} = '):
        make_path(section)


def test_duplicate_consecutive_waypoints_name_the_index():
    """A repeated waypoint is rejected, naming its index."""
    section = {'type': 'waypoints', 'waypoints': {
        'points': [0, 0, 0, 5, 0, 0, 5, 0, 0, 9, 9, 9]}}
    with pytest.raises(ConfigError, match=r'^path\.waypoints\.points = .*waypoint 2 ') as error:
        make_path(section)
    assert error.value.parameter == 'path.waypoints.points'


def test_ints_are_accepted_where_floats_are_expected():
    """Integer values are accepted and stored as floats."""
    path = make_path({'type': 'helix', 'helix': {
        'centre': [1, 2, 3], 'radius': 4, 'pitch': 0, 'start_angle': 0}})
    config = path.to_config()['helix']
    assert all(type(value) is float for value in config['centre'])
    assert type(config['radius']) is float


@pytest.mark.parametrize('section', [
    {'type': 'spiral'}, {'type': 'helix'}, {'type': 'line',
                                            'line': {'direction': [1.0, 2.0, -0.5]}},
    {'type': 'waypoints'}])
def test_tangent_is_the_first_derivative_bit_for_bit(section):
    """Path.tangent (the virtual target law's four calls a step) = derivatives(s)[1]."""
    path = make_path(section)
    for s in np.linspace(-5.0, 300.0, 97).tolist():
        assert path.tangent(s) == path.derivatives(s)[1]
