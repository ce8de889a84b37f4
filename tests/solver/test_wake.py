"""The far-wake buffer (solver_fmu.wake, docs/journal/2026-12-15-wake.md): its pieces against their definitions."""

import dataclasses

import numpy as np
import pytest

from solver_fmu.config import (
    DEFAULT_WAKE,
    DOMAIN_PRESETS,
    GustConfig,
    MotionConfig,
    SolverConfig,
    WakeConfig,
    parse_wake,
    wake_fields,
    wake_parameter,
)
from solver_fmu.errors import ConfigError, StateError
from solver_fmu.grid import Grid
from solver_fmu.solver import Solver
from solver_fmu.wake import WakeBuffer

GRID = Grid.covering((-2.0, 4.0, -2.0, 2.0), 0.02)


def point_vortex_velocity(xy, x0, y0, gamma):
    rx, ry = xy[..., 0] - x0, xy[..., 1] - y0
    k = gamma / (2 * np.pi * (rx * rx + ry * ry))
    return -k * ry, k * rx


def test_blob_velocity_on_the_grid_is_the_point_vortex():
    """ψ_b of one blob outside the grid (deposited on the coarse lattice, lattice Green's function,
    cubic interpolation to the fine nodes), differentiated on the fine faces, against Γ/(2πr)."""
    wake = WakeBuffer(WakeConfig(), GRID, (1.0, 0.0))
    x0, y0, gamma = 6.13, 0.37, 0.8
    wake.load(np.array([[x0, y0, gamma, 1.0, 0.0]]))
    u, v = GRID.velocity(wake.psi)
    xu, yu = GRID.u_coords()
    xv, yv = GRID.v_coords()
    ue, _ = point_vortex_velocity(np.stack([xu, yu], -1), x0, y0, gamma)
    _, ve = point_vortex_velocity(np.stack([xv, yv], -1), x0, y0, gamma)
    near = xu < 2.0  # the body's side of the grid (r ≥ 4)
    scale = np.hypot(ue[near], 0).max()
    assert np.abs(u[near] - ue[near]).max() < 2e-3 * scale
    assert np.abs(v[xv < 2.0] - ve[xv < 2.0]).max() < 2e-3 * scale
    # and the point sum the diagnostics use
    pts = np.array([[0.0, 0.0], [1.0, -0.5]])
    np.testing.assert_allclose(wake.velocity(pts), np.stack(point_vortex_velocity(pts, x0, y0, gamma), -1), rtol=1e-3)


def test_blob_pressure_is_minus_dphi_dt():
    """P_B = −∂φ/∂t of a point vortex moving with V (φ = Γθ/2π), by a central difference in time."""
    wake = WakeBuffer(WakeConfig(), GRID, (1.0, 0.0))
    x0, y0, gamma, V = 5.0, 0.4, -0.6, np.array([0.9, 0.15])
    wake.blobs = np.array([[x0, y0, gamma, *V]])
    pts = np.array([[0.0, 0.0], [0.5, 0.3], [-1.0, -1.0]])
    d = 1e-6

    def phi(xc, yc):
        return gamma * np.arctan2(pts[:, 1] - yc, pts[:, 0] - xc) / (2 * np.pi)

    dphi_dt = (phi(x0 + V[0] * d, y0 + V[1] * d) - phi(x0 - V[0] * d, y0 - V[1] * d)) / (2 * d)
    np.testing.assert_allclose(wake.pressure(pts), -dphi_dt, rtol=1e-3)


def test_merge_keeps_circulation_and_first_moment_per_sign():
    rng = np.random.default_rng(7)
    wake = WakeBuffer(WakeConfig(), GRID, (1.0, 0.0))
    n = 400
    b = np.zeros((n, 5))
    b[:, 0] = rng.uniform(3.6, 5.0, n)
    b[:, 1] = rng.uniform(-0.5, 0.5, n)
    b[:, 2] = rng.normal(0.0, 1e-3, n)
    b[:, 3:] = rng.normal(1.0, 0.1, (n, 2))
    m = wake.merge(b)
    assert len(m) < n / 3
    for sign in (1, -1):
        s, t = b[np.sign(b[:, 2]) == sign], m[np.sign(m[:, 2]) == sign]
        assert t[:, 2].sum() == pytest.approx(s[:, 2].sum(), rel=1e-12)
        for c in (0, 1):
            assert (t[:, 2] * t[:, c]).sum() == pytest.approx((s[:, 2] * s[:, c]).sum(), rel=1e-12)


def _vortex_leaving(wake):
    """A Lamb–Oseen vortex carried by U∞ = 1 out through the outflow edge of a small free grid."""
    dx = 0.04
    cfg = SolverConfig(body=None, dx=dx, domain=(-1.0, 1.5, -1.0, 1.0), crop=(-0.5, 1.0, -0.5, 0.5),
                       motion=MotionConfig(kind="fixed"), start="rest", dt=0.02, t_final=1.5, wake=wake)
    g = Grid.covering(cfg.domain, dx)
    X, Y = g.node_coords()
    s2 = 0.02
    w0 = np.exp(-((X - 0.4) ** 2 + Y**2) / s2) / (np.pi * s2)  # Γ = 1
    s = Solver(cfg, initial_vorticity=w0)
    gamma0 = w0.sum() * dx * dx
    s.advance(1.5)  # the centre is at x ≈ 1.9, beyond x_max = 1.5
    return s, gamma0


def test_circulation_kept_when_the_vortex_leaves():
    s, gamma0 = _vortex_leaving(WakeConfig(lateral=0.5))
    h2 = s.grid.h ** 2
    on_grid = s.omega.sum() * h2
    assert on_grid < 0.05 * gamma0  # it has left the grid
    assert on_grid + s.wake.circulation == pytest.approx(gamma0, rel=1e-9)
    # and it still acts: the velocity upstream is the point vortex's at the blobs' centroid
    b = s.wake.blobs
    xc, yc = (b[:, 2] @ b[:, 0]) / b[:, 2].sum(), (b[:, 2] @ b[:, 1]) / b[:, 2].sum()
    assert 1.7 < xc < 2.1 and abs(yc) < 0.05
    u, v = s.velocity_field()
    i, j = s.grid.index_of(-0.5, 0.0)
    _, ve = point_vortex_velocity(np.array([-0.5 + 0.02, 0.0]), xc, yc, gamma0)
    assert 0.5 * (v[i, j] + v[i, j - 1]) == pytest.approx(float(ve), rel=0.05)
    # without the buffer the vortex and its velocity are gone
    d, _ = _vortex_leaving(None)
    assert d.omega.sum() * h2 < 0.05 * gamma0
    _, vd = d.velocity_field()
    assert abs(0.5 * (vd[i, j] + vd[i, j - 1])) < 0.2 * abs(float(ve))


def test_state_round_trip_and_errors():
    cfg = SolverConfig(body=None, dx=0.04, domain=(-1.0, 1.5, -1.0, 1.0), crop=(-0.5, 1.0, -0.5, 0.5),
                       motion=MotionConfig(kind="fixed"), start="rest", dt=0.02, t_final=1.0, wake=WakeConfig())
    s = Solver(cfg)
    blobs = np.array([[2.0, 0.1, 0.3, 1.0, 0.0], [2.5, -0.1, -0.3, 1.0, 0.0]])
    s.set_state(np.zeros_like(s.omega), wake=blobs)
    np.testing.assert_array_equal(s.wake.state()["blobs"], blobs)
    np.testing.assert_allclose(s.psi, s.wake.psi)
    with pytest.raises(StateError, match="wake buffer"):
        Solver(cfg.replace(wake=None)).set_state(np.zeros_like(s.omega), wake=blobs)
    assert WakeConfig(buffer=0.1).band(0.04) == pytest.approx(0.44)  # widened on a coarse grid
    with pytest.raises(ConfigError, match="clear of the body"):
        SolverConfig(domain=(-2.0, 1.5, -2.0, 2.0), crop=(-1.5, 1.0, -1.2, 1.2), wake=WakeConfig())  # over the body
    # lateral bands only where they are clear of the body: a narrow test domain keeps the outflow band
    buffer = DOMAIN_PRESETS["buffer"].fields()
    assert SolverConfig(**buffer).wake_bands == (0.5, 0.5)
    assert SolverConfig(dx=0.04, domain=(-1.2, 2.4, -0.9, 0.9), crop=(-1.0, 1.5, -0.7, 0.7),
                        wake=WakeConfig()).wake_bands == (0.5, 0.0)
    with pytest.raises(ConfigError, match="gust.y0"):
        SolverConfig(gust=GustConfig(y0=1.6), **buffer)  # its forcing inside the lateral band
    with pytest.raises(ConfigError, match="wake.every"):
        WakeConfig(every=0)
    # the presets: one definition; the paper's drops the vorticity, and old configs read as the paper's
    assert DOMAIN_PRESETS["paper"].wake is None and DOMAIN_PRESETS["buffer"].wake == WakeConfig()
    assert SolverConfig().wake == DEFAULT_WAKE  # the buffer is the default; the paper's rule is the preset "paper"
    paper = SolverConfig(**DOMAIN_PRESETS["paper"].fields())
    assert paper.to_dict()["wake"] is None and SolverConfig.from_dict(paper.to_dict()) == paper
    old = {k: v for k, v in paper.to_dict().items() if k not in ("config_version", "wake")}
    assert SolverConfig.from_dict(old) == paper  # a dict written before versions and the buffer
    assert SolverConfig.from_dict(SolverConfig().to_dict()) == SolverConfig()


def test_wake_parameter_text():
    """The solver FMU's ``wake`` text and a card's ``grid.wake`` entry name the same rule both ways."""
    assert parse_wake("buffer") == DEFAULT_WAKE and parse_wake("drop") is None
    custom = WakeConfig(lateral=0.0, every=2)
    assert parse_wake(wake_parameter(wake_fields(wake_parameter(dataclasses.asdict(custom))))) == custom
    assert wake_parameter(None) == "drop" and wake_fields("drop") is None
    for bad in ("", "Buffer", "[1, 2]", '{"every": 0}', '{"nonsense": 1}', "{"):
        with pytest.raises(ConfigError, match="wake"):
            parse_wake(bad)


def test_buffer_needs_a_stream_along_x():
    with pytest.raises(ConfigError, match="freestream"):
        SolverConfig(freestream=(0.0, 0.0))
    assert SolverConfig(freestream=(0.0, 0.0), wake=None).wake is None
