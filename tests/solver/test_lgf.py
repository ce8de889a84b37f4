"""Verification 1: the lattice Green's function and the unbounded Poisson solver."""

import numpy as np
import pytest

from solver_fmu.lgf import FreeSpacePoisson, lgf_asymptotic, lgf_table


def test_lgf_is_the_inverse_of_the_negative_5_point_laplacian():
    T = lgf_table(121, 121)
    idx = np.abs(np.arange(-120, 121))
    G = T[np.ix_(idx, idx)]
    minus_lap = -(G[2:, 1:-1] + G[:-2, 1:-1] + G[1:-1, 2:] + G[1:-1, :-2] - 4 * G[1:-1, 1:-1])
    delta = np.zeros_like(minus_lap)
    delta[119, 119] = 1.0
    assert np.abs(minus_lap - delta).max() < 1e-11
    assert T[0, 0] == pytest.approx(0.0, abs=1e-14)
    assert T[1, 0] == pytest.approx(-0.25, abs=1e-13)  # exact: G(1,0) = −1/4


def test_lgf_far_field_matches_martinsson_rodin_expansion():
    T = lgf_table(301, 201)
    m, n = np.meshgrid(np.arange(301), np.arange(201), indexing="ij")
    far = np.hypot(m, n) > 100
    # next term of the expansion is O(r⁻⁴) ≈ 3e-10 at r = 100
    assert np.abs(T[far] - lgf_asymptotic(m[far], n[far])).max() < 5e-10


def _gaussian_vortex(h, L=2.0, s=0.15):
    n = int(round(2 * L / h)) + 1
    x = -L + h * np.arange(n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    r2 = X**2 + Y**2
    omega = np.exp(-r2 / s**2) / (np.pi * s**2)  # unit circulation
    # ψ for ω = e^{−r²/s²}/(πs²) with −∇²ψ = ω: ψ' = −(1 − e^{−r²/s²})/(2πr)
    from scipy.special import exp1

    with np.errstate(divide="ignore", invalid="ignore"):
        psi = -(np.log(r2) + exp1(r2 / s**2)) / (4 * np.pi)
    psi[r2 == 0] = -(np.log(s**2) - np.euler_gamma) / (4 * np.pi)
    return X, Y, omega, psi, n


@pytest.mark.parametrize("h", [0.04, 0.02])
def test_poisson_reproduces_its_source_to_round_off(h):
    _, _, omega, _, n = _gaussian_vortex(h)
    solver = FreeSpacePoisson(n, n, h)
    psi = solver.solve(omega)
    lap = (psi[2:, 1:-1] + psi[:-2, 1:-1] + psi[1:-1, 2:] + psi[1:-1, :-2] - 4 * psi[1:-1, 1:-1]) / h**2
    assert np.abs(-lap - omega[1:-1, 1:-1]).max() < 1e-9 * np.abs(omega).max()


def test_free_space_streamfunction_matches_analytic_with_second_order():
    errors = []
    hs = [0.04, 0.02, 0.01]
    for h in hs:
        X, Y, omega, psi_exact, n = _gaussian_vortex(h)
        psi = FreeSpacePoisson(n, n, h).solve(omega)
        # with net circulation the free-space ψ is defined up to a constant: fix it at the centre
        diff = psi - psi_exact
        errors.append(np.abs(diff - diff[n // 2, n // 2]).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[-1] < 2e-4
    assert np.all(orders > 1.8), (errors, orders)


def test_interior_source_poisson_equals_the_full_solve_and_ignores_the_ring():
    """The solver's transform is 2n − 3 long because its vorticity vanishes on the boundary ring."""
    nx, ny, h = 61, 45, 0.05
    full, inner = FreeSpacePoisson(nx, ny, h), FreeSpacePoisson(nx, ny, h, interior=True)
    assert inner.pshape[0] < full.pshape[0] or inner.pshape[1] < full.pshape[1]
    omega = np.random.default_rng(5).standard_normal((nx, ny))
    omega[[0, -1], :] = omega[:, [0, -1]] = 0.0
    ref = full.solve(omega)
    assert np.abs(inner.solve(omega) - ref).max() < 1e-13 * np.abs(ref).max()
    ringed = omega.copy()
    ringed[0, :] = ringed[:, -1] = 7.0  # values on the ring are not part of the source
    assert np.abs(inner.solve(ringed) - ref).max() < 1e-13 * np.abs(ref).max()
