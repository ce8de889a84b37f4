"""The fast paths of the time step against their plain definitions.

The step uses three shortcuts (README, "Cost of a step"): heat-stepped LGF tables built by
direct convolution, the streamfunction of a compact source by a smaller circular convolution,
and the Schur complement applied on a patch around the body by fused sparse operators. Each is
checked here against the full-grid composition it replaces."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.ndimage import correlate1d

from solver_fmu import kernels
from solver_fmu.bodies import make_body
from solver_fmu.config import BodyConfig, GustConfig, MotionConfig, SolverConfig
from solver_fmu.diagnostics import pressure_source
from solver_fmu.errors import ConvergenceError
from solver_fmu.grid import Grid
from solver_fmu.ib import Coupling, MovingSchurSolver, PatchOperator
from solver_fmu.lgf import BoxPoisson, CompactPoisson, FreeSpacePoisson, heat_kernel_1d, kernel_table, lgf_table
from solver_fmu.motion import pose
from solver_fmu.solver import Solver
from solver_fmu.stepper import Compact


def _heat(field: np.ndarray, a: float) -> np.ndarray:
    k = heat_kernel_1d(a)
    return correlate1d(correlate1d(field, k, axis=0, mode="constant"), k, axis=1, mode="constant")


def test_heat_kernel_is_a_normalised_semigroup():
    a, b = 0.13, 0.29
    ka, kb, kab = heat_kernel_1d(a), heat_kernel_1d(b), heat_kernel_1d(a + b)
    assert ka.sum() == pytest.approx(1.0, abs=1e-14)
    composed = np.convolve(ka, kb)
    m = (len(composed) - len(kab)) // 2
    assert m >= 0
    assert np.abs(composed[m : len(composed) - m] - kab).max() < 1e-15
    assert np.abs(np.delete(composed, np.s_[m : len(composed) - m])).max() < 1e-15


@pytest.mark.parametrize("a", [0.0, 0.05, 0.4])
def test_kernel_table_is_the_streamfunction_of_a_heat_stepped_point_vortex(a):
    nx, ny, h = 41, 31, 0.05
    delta = np.zeros((nx, ny))
    delta[20, 15] = 1.0
    psi = FreeSpacePoisson(nx, ny, h).solve(_heat(delta, a) if a else delta)
    K = kernel_table(nx, ny, h, a)
    assert K.shape == (nx, ny)
    assert np.abs(psi[20:, 15:] - K[:21, :16]).max() < 1e-13 * np.abs(K).max()
    if a == 0.0:
        assert np.array_equal(K, h * h * lgf_table(nx, ny))


def test_compact_poisson_equals_the_full_solve_anywhere_in_its_box():
    nx, ny, h, a = 61, 45, 0.05, 0.2
    tables = [kernel_table(nx, ny, h, a), kernel_table(nx, ny, h)]
    box = (12, 40, 12, 30)  # the heat kernel's reach (11 nodes) stays inside the grid
    cp = CompactPoisson((nx, ny), box, tables)
    full = FreeSpacePoisson(nx, ny, h)
    local = np.random.default_rng(3).standard_normal((12, 9))
    assert len(heat_kernel_1d(a)) // 2 <= 11
    for i0, j0 in [(12, 12), (28, 21), (19, 16), (12, 12)]:  # corners, middle, back to the first
        src = np.zeros((nx, ny))
        src[i0 : i0 + 12, j0 : j0 + 9] = local
        for which, ref in ((0, full.solve(_heat(src, a))), (1, full.solve(src))):
            out = cp.solve(which, i0, j0, local)
            assert np.abs(out - ref).max() < 1e-13 * np.abs(ref).max()
    with pytest.raises(ValueError, match="leaves the box"):
        cp.solve(0, 5, 12, local)
    with pytest.raises(ValueError, match="not inside the grid"):
        CompactPoisson((nx, ny), (0, 70, 0, 10), tables)


def test_box_poisson_equals_the_full_solve_on_its_box():
    nx, ny, h = 61, 45, 0.05
    full = FreeSpacePoisson(nx, ny, h)
    rng = np.random.default_rng(4)
    for box in [(12, 40, 12, 30), (0, 9, 30, 45), (50, 61, 0, 7)]:  # middle, and touching the edges
        bp = BoxPoisson((nx, ny), box, h)
        for _ in range(2):  # the second solve reuses the planned buffers
            src = rng.standard_normal((nx, ny))
            ref = full.solve(src)[box[0] : box[1], box[2] : box[3]]
            out = bp.solve(src)
            assert out.shape == ref.shape
            assert np.abs(out - ref).max() < 1e-13 * np.abs(ref).max()
    with pytest.raises(ValueError, match="not inside the grid"):
        BoxPoisson((nx, ny), (0, 70, 0, 10), h)


def test_surface_pressure_from_the_body_box_equals_the_full_pressure_field():
    cfg = SolverConfig(dx=0.04, start="rest", motion=MotionConfig(K=1.0, t_ramp=0.0),
                       gust=GustConfig(Dy=-1.0, sigma_x=0.15, sigma_y=0.15, t0=0.05), store_interval=None)
    s = Solver(cfg)
    s.advance(0.12)
    near = s.surface_pressure()
    assert s.assembly.box_pressure_solver is not None  # the sensors' probes fit the body's box
    s.assembly.pressure_box = (0, 1, 0, 1)  # a box no probe fits: the whole field is solved and probed
    whole = s.surface_pressure()
    assert np.abs(near - whole).max() < 1e-10 * np.abs(whole).max()


@pytest.fixture(scope="module")
def patch_case():
    h, dt_nu = 0.04, 0.3 * 0.04**2
    grid = Grid.covering((-1.0, 2.0, -1.0, 1.0), h)
    body = make_body(BodyConfig(), h)
    points, _ = pose(body.points, np.array([0.25, 0.0]), 0.3, 0.0)  # pitched: off the grid lines
    a_values = (dt_nu / h**2, 0.0)
    tables = [kernel_table(grid.nx, grid.ny, h, a) for a in a_values]
    return grid, points, tables, a_values


def test_patch_schur_operator_equals_the_full_grid_composition(patch_case):
    grid, points, tables, a_values = patch_case
    op = PatchOperator(grid, points, tables, {})
    full = Coupling.at(grid, points)
    poisson = FreeSpacePoisson(grid.nx, grid.ny, grid.h)
    n = len(points)
    x = np.random.default_rng(5).standard_normal(2 * n)
    for which, a in enumerate(a_values):
        w = full.vorticity_source(np.stack([x[:n], x[n:]], axis=1))
        vel = full.interpolate(*grid.velocity(poisson.solve(_heat(w, a) if a else w)))
        ref = np.concatenate([vel[:, 0], vel[:, 1]])
        assert np.abs(op.apply(which, x) - ref).max() < 1e-12 * np.abs(ref).max()


def test_dense_schur_complement_is_symmetric_positive_definite_and_matches_apply(patch_case):
    grid, points, tables, _ = patch_case
    op = PatchOperator(grid, points, tables, {})
    dense = op.dense()
    e = np.eye(2 * len(points))
    for which, S in enumerate(dense):
        # dense() symmetrises; the operator itself (all its columns from apply) must already be
        # symmetric to round-off: E K Eᵀ with a symmetric kernel K
        A = np.stack([op.apply(which, e[:, k]) for k in range(2 * len(points))], axis=1)
        assert np.abs(A - A.T).max() < 1e-12 * np.abs(A).max()
        assert np.linalg.eigvalsh(S).min() > 0
        assert np.abs(S - A).max() < 1e-12 * np.abs(S).max()


def test_step_carries_the_streamfunction_of_its_vorticity():
    """ψ after a step is assembled from compact corrections; it must be ψ(ω) itself."""
    cfg = SolverConfig(dx=0.04, start="rest", motion=MotionConfig(K=1.0, t_ramp=0.0),
                       gust=GustConfig(Dy=-1.0, sigma_x=0.15, sigma_y=0.15, t0=0.05), store_interval=None)
    s = Solver(cfg)
    s.advance(0.1)
    ref = s.assembly.poisson.solve(s.omega)
    assert np.abs(s.psi - ref).max() < 1e-12 * np.abs(ref).max()


def test_fused_and_compiled_advection_equal_minus_the_curl_of_the_lamb_vector():
    grid = Grid(-1.0, -0.5, 0.05, 37, 23)
    rng = np.random.default_rng(11)
    omega, psi = rng.standard_normal((2, grid.nx, grid.ny))
    for U in ((0.0, 0.0), (1.0, -0.3)):
        u, v = grid.velocity(psi, U)
        ref = -grid.curl(*grid.lamb(omega, u, v))
        out = grid.advection(omega, psi, U)
        assert np.abs(out - ref).max() < 1e-13 * np.abs(ref).max()
        compiled = kernels.advection(omega, psi, U[0], U[1], grid.h, np.full_like(omega, np.nan))
        assert np.abs(compiled - ref).max() < 1e-13 * np.abs(ref).max()
        assert not compiled[[0, -1], :].any() and not compiled[:, [0, -1]].any()


def test_point_velocity_matrix_is_interpolated_velocity_and_its_transpose_the_force_curl(patch_case):
    grid, points, _, _ = patch_case
    op = PatchOperator(grid, points, patch_case[2], {})
    (i0, j0), sub = op.origin, op.sub
    full = Coupling.at(grid, points)
    rng = np.random.default_rng(8)
    psi = rng.standard_normal((grid.nx, grid.ny))
    ref = full.interpolate(*grid.velocity(psi, (1.0, 0.5)))
    out = op.point_velocity(psi[i0 : i0 + sub.nx, j0 : j0 + sub.ny], (1.0, 0.5))
    assert np.abs(out - ref).max() < 1e-12 * np.abs(ref).max()
    F = rng.standard_normal((len(points), 2))
    ref_w = full.vorticity_source(F)
    w = np.zeros_like(ref_w)
    w[i0 : i0 + sub.nx, j0 : j0 + sub.ny] = op.vorticity_source(F)
    assert np.abs(w - ref_w).max() < 1e-12 * np.abs(ref_w).max()


def test_compiled_csr_products_equal_scipy_with_repeated_columns():
    rng = np.random.default_rng(12)
    indptr = np.array([0, 3, 3, 7])  # an empty row, and repeats of column 2 in rows 0 and 2
    indices = np.array([2, 0, 2, 4, 2, 1, 2])
    data = rng.standard_normal(7)
    A = sp.csr_matrix((data, indices, indptr), shape=(3, 5))
    x, y = rng.standard_normal(5), rng.standard_normal(3)
    np.testing.assert_allclose(kernels.csr_matvec(indptr, indices, data, x), A @ x, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(kernels.csr_rmatvec(indptr, indices, data, y, 5), A.T @ y, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("a", [0.0163, 0.0326, 0.05])  # 0.05: the widest that fits (8 nodes a side)
@pytest.mark.parametrize("shape", [(61, 45), (9, 40), (5, 3)])  # rows and columns within the reach of both edges
def test_compiled_heat_step_equals_two_correlate1d_passes(a, shape):
    taps = heat_kernel_1d(a)
    m = len(taps) // 2
    assert m <= kernels.HEAT_REACH
    w = np.random.default_rng(13).standard_normal(shape)  # non-zero edges: nothing is masked
    out = kernels.heat(w, tuple(taps[m:]))
    ref = _heat(w, a)
    assert np.abs(out - ref).max() < 4e-16 * np.abs(w).max()


def test_solver_heat_uses_the_compiled_loop_where_the_kernel_fits_and_correlate1d_beyond():
    gusty = Solver(SolverConfig(dx=0.04, gust=GustConfig(), store_interval=None))  # the gust's short Δt
    fixed = Solver(SolverConfig(dx=0.04, motion=MotionConfig(kind="fixed"), store_interval=None))  # Δt 10× longer
    assert all(t is not None for t in gusty.current_step.heat_taps.values())
    assert fixed.current_step.heat_taps[2] is None and len(fixed.current_step.kernels1d[2]) // 2 > kernels.HEAT_REACH
    for s in (gusty, fixed):
        w = np.random.default_rng(14).standard_normal(s.omega.shape)
        for which in (1, 2):
            a = (1 if which == 1 else 2) * s.nu * s.dt / 3 / s.grid.h**2
            ref = s.assembly.mask(_heat(w, a))
            assert np.abs(s.current_step.heat(w, which) - ref).max() < 4e-16 * np.abs(w).max()
            part = s.current_step.heat_compact(Compact(7, 9, w[7:19, 9:20]), which)
            whole = np.zeros_like(w)
            part.add_to(whole, 1.0)
            src = np.zeros_like(w)
            src[7:19, 9:20] = w[7:19, 9:20]
            assert np.abs(whole - _heat(src, a)).max() < 4e-16 * np.abs(w).max()


def test_pruned_transforms_refuse_sources_and_windows_outside_their_rows():
    nx, ny, h = 61, 45, 0.05
    tables = [kernel_table(nx, ny, h)]
    cp = CompactPoisson((nx, ny), (12, 40, 12, 30), tables)
    with pytest.raises(ValueError, match="leave the transformed rows"):
        cp._fft.forward_local(10, 12, np.ones((4, 4)))
    with pytest.raises(ValueError, match="outside the transformed rows"):
        cp._fft.forward(np.ones((nx, ny)))
    bp = BoxPoisson((nx, ny), (20, 30, 5, 25), h)
    bp.solve(np.ones((nx, ny)))
    with pytest.raises(ValueError, match="leave the inverse-transformed rows"):
        bp._fft.apply(bp.spectrum, (slice(0, 30), slice(5, 25)))


def test_pressure_source_equals_the_divergence_of_lamb_vector_forcing_and_gust():
    """The compiled Lamb-vector divergence plus the patch forcing's and the gust's parts against
    Grid.divergence of the face sum −ω×u + f_IB + F_gust, during the gust and the pitch."""
    cfg = SolverConfig(dx=0.04, motion=MotionConfig(kind="ramp", K=0.5, t_ramp=0.1),
                       gust=GustConfig(Dy=0.5, t0=0.3), store_interval=None)
    s = Solver(cfg)
    s.advance(0.3)
    g = s.grid
    u, v = s.velocity(s.psi)
    qx, qy = g.lamb(s.omega, u, v)
    pts, _, kin = s.body_state(s.t)
    patch = s.current_step.schur_at(kin[0], pts).current
    fu, fv = patch.cp.regularize(s.force_points)
    (i0, j0), sub = patch.origin, patch.sub
    sx, sy = -qx, -qy
    sx[i0 : i0 + sub.nx, j0 : j0 + sub.ny - 1] += fu
    sy[i0 : i0 + sub.nx - 1, j0 : j0 + sub.ny] += fv
    gx, gy = s.gust.force(s.t)
    ref = g.divergence(sx + gx, sy + gy)
    assert np.abs(fu).max() > 0 and np.abs(gx).max() > 0  # all three parts are present
    out = pressure_source(s.assembly, s.current_step, s.state, (u, v))
    assert np.abs(out - ref).max() < 1e-13 * np.abs(ref).max()
    lamb_only = kernels.lamb_divergence(s.omega, u, v, g.h, np.full((g.nx - 1, g.ny - 1), np.nan))
    assert np.abs(lamb_only - g.divergence(-qx, -qy)).max() < 1e-13 * np.abs(ref).max()


def test_moving_schur_solver_refactors_once_the_body_rests_off_its_reference(patch_case):
    """A body that pitches and then stops near, but not at, the reference pose: every solve meets
    CG's tolerance; at rest the solver spends at most a refactoring's worth of CG work
    (``rebuild_cost`` operator applications, plus the solve that crosses it) before it refactors
    at the resting pose, after which the solves are direct. With the rule switched off, CG runs
    at every solve and its work at rest grows without bound."""
    grid, _, tables, _ = patch_case
    body = make_body(BodyConfig(), grid.h)
    pivot = np.array([0.25, 0.0])
    rng = np.random.default_rng(8)
    moving, resting, cost = 20, 100, 450

    def run(rebuild_cost):
        schur = MovingSchurSolver(grid, tables, rebuild_cost=rebuild_cost)
        worst, n_moving = 0.0, 0
        for k in range(moving + 1 + resting):  # pitch by 0.001 rad a pose, then rest
            if k <= moving:
                schur.set_pose(pose(body.points, pivot, 0.3 + 1e-3 * k, 0.0)[0])
            for which in (0, 1):
                rhs = rng.standard_normal((body.n, 2))
                F = schur.solve(which, rhs)
                b = np.concatenate([rhs[:, 0], rhs[:, 1]])
                r = schur.current.apply(which, np.concatenate([F[:, 0], F[:, 1]])) - b
                worst = max(worst, np.linalg.norm(r) / np.linalg.norm(b))
            if k == moving:
                n_moving = len(schur.iterations)
        rest_work = sum(i + 1 for i in schur.iterations[n_moving:])  # CG applications at rest
        return schur, worst, rest_work

    schur, worst, rest_work = run(cost)
    assert worst < 2e-7  # CG's tolerance 1e-7, or a direct solve
    assert schur.current_is_reference  # refactored at the resting pose
    assert 0 < rest_work <= cost + schur.max_iter + 1
    lazy, worst_lazy, lazy_work = run(10**9)
    assert worst_lazy < 2e-7
    assert not lazy.current_is_reference
    print(f"CG applications at rest: {rest_work} (builds {schur.builds}) against {lazy_work} without the rule")
    assert lazy_work > 2 * cost  # what the rule saves, growing with the time at rest


def test_pcg_raises_a_named_error_at_its_iteration_limit(patch_case):
    """CG that cannot reach its tolerance within its limit raises ConvergenceError (it used to
    return the unconverged iterate); the same solve within the limit meets the tolerance."""
    grid, _, tables, _ = patch_case
    body = make_body(BodyConfig(), grid.h)
    pivot = np.array([0.25, 0.0])
    schur = MovingSchurSolver(grid, tables, max_iter_before_rebuild=10**6, rebuild_cost=10**9)
    schur.set_pose(pose(body.points, pivot, 0.0, 0.0)[0])
    schur.set_pose(pose(body.points, pivot, 0.2, 0.0)[0])  # far from the reference: CG needs many iterations
    rhs = np.random.default_rng(3).standard_normal((body.n, 2))
    schur.pcg_max_iter = 2
    with pytest.raises(ConvergenceError, match="did not converge in 2 iterations"):
        schur.solve(0, rhs)
    schur.pcg_max_iter = 200
    F = schur.solve(0, rhs)
    b = np.concatenate([rhs[:, 0], rhs[:, 1]])
    r = schur.current.apply(0, np.concatenate([F[:, 0], F[:, 1]])) - b
    assert np.linalg.norm(r) <= 2e-7 * np.linalg.norm(b)
    assert schur.iterations[-1] > 2
