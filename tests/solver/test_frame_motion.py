"""Verification 4: motion and frame correctness.

The body moves through a fixed inertial grid (README, "Formulation"). Checked here: no motion is
the fixed body exactly; a nose-up pitch and its mirror nose-down pitch give mirrored loads; a
cylinder spun about its centre in fluid at rest drives the potential vortex u_θ = ΩR²/r."""


import numpy as np
import pytest

from solver_fmu.config import BodyConfig, MotionConfig, SolverConfig
from solver_fmu.solver import Solver

COARSE = dict(dx=0.04, domain=(-1.0, 2.5, -1.2, 1.2), crop=(-0.5, 2.0, -0.6, 0.6), start="rest",
              store_interval=None)


def _run(cfg: SolverConfig, t_end: float) -> Solver:
    s = Solver(cfg)
    s.advance(t_end)
    return s


def test_zero_motion_reproduces_the_fixed_body_exactly():
    fixed = _run(SolverConfig(motion=MotionConfig(kind="fixed", alpha0=0.1), **COARSE), 0.3)
    ramp0 = _run(SolverConfig(motion=MotionConfig(kind="ramp", alpha0=0.1, delta_alpha=0.0), **COARSE), 0.3)
    table = _run(SolverConfig(motion=MotionConfig(kind="table", table_t=(0.0, 5.0), table_alpha=(0.1, 0.1)),
                              **COARSE, dt=fixed.dt), 0.3)
    assert fixed.dt == ramp0.dt
    for other in (ramp0, table):
        assert np.array_equal(other.omega, fixed.omega)
        assert other.coefficients() == fixed.coefficients()


def test_nose_down_pitch_mirrors_nose_up():
    up = _run(SolverConfig(motion=MotionConfig(kind="ramp", K=1.0, t_ramp=0.1, delta_alpha=0.3), **COARSE), 0.5)
    down = _run(SolverConfig(motion=MotionConfig(kind="ramp", K=1.0, t_ramp=0.1, delta_alpha=-0.3), **COARSE), 0.5)
    cl_u, cd_u = up.coefficients()
    cl_d, cd_d = down.coefficients()
    assert abs(cl_u) > 0.5  # the pitch produced real lift
    assert cl_d == pytest.approx(-cl_u, rel=1e-7)
    assert cd_d == pytest.approx(cd_u, rel=1e-7)
    assert np.allclose(down.omega, -up.omega[:, ::-1], atol=1e-7 * np.abs(up.omega).max())
    cp_u, cp_d = up.surface_pressure(), down.surface_pressure()
    assert np.allclose(cp_d, cp_u[::-1], atol=1e-6)  # sensor k on top ↔ sensor 12−k below


def spin_up_reference(r_eval, R, omega, nu, t_end, r_max=12.0, n=3000, steps=3000):
    """Impulsively spun cylinder: ∂u/∂t = ν(u_rr + u_r/r − u/r²), u(R) = ΩR, u(∞) = 0, solved in 1D
    by Crank–Nicolson on a fine radial grid (a reference far more accurate than the 2D solver);
    u → ΩR²/r as t → ∞."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    r = np.linspace(R, r_max, n)
    dr = r[1] - r[0]
    ri = r[1:-1]
    main = -2 / dr**2 - 1 / ri**2
    lower = 1 / dr**2 - 1 / (2 * dr * ri[1:])
    upper = 1 / dr**2 + 1 / (2 * dr * ri[:-1])
    A = sp.diags([lower, main, upper], [-1, 0, 1], format="csc") * nu
    bc = np.zeros(n - 2)
    bc[0] = nu * (1 / dr**2 - 1 / (2 * dr * ri[0])) * omega * R
    dt = t_end / steps
    I = sp.identity(n - 2, format="csc")
    lhs = spla.splu(I - 0.5 * dt * A)
    rhs_op = I + 0.5 * dt * A
    u = np.zeros(n - 2)
    for _ in range(steps):
        u = lhs.solve(rhs_op @ u + dt * bc)
    return np.interp(r_eval, ri, u)


def spin_error(dx: float, t_end: float = 6.0) -> tuple[float, Solver]:
    omega_spin, R, re = 1.0, 0.5, 10.0
    cfg = SolverConfig(
        reynolds=re, dx=dx, domain=(-2.0, 2.0, -2.0, 2.0), crop=(-1.0, 1.0, -1.0, 1.0), start="rest",
        freestream=(0.0, 0.0), body=BodyConfig(kind="circle", size=2 * R),
        wake=None,  # no stream to carry a wake out: the far-wake buffer does not apply
        # counter-clockwise spin Ω: α = −Ω t (nose-up angles turn clockwise)
        motion=MotionConfig(kind="table", table_t=(0.0, 20.0), table_alpha=(0.0, -omega_spin * 20.0),
                            pivot=(0.0, 0.0), alpha_rate_bound=omega_spin),
        store_interval=None,
    )
    s = _run(cfg, t_end)
    g = s.grid
    u, _ = s.velocity_field()
    xu, yu = g.u_coords()
    col = np.argmin(np.abs(g.xn))
    r = np.hypot(xu[col], yu[col])
    # azimuthal velocity on the x = 0 column above the cylinder: u_θ = −u there
    sel = (r > R + 3 * g.h) & (r < 1.5) & (yu[col] > 0)
    u_theta = -u[col][sel]
    reference = spin_up_reference(r[sel], R, omega_spin, 2 * R / re, s.t)
    return float(np.abs(u_theta - reference).max() / (omega_spin * R)), s


def test_spin_up_reference_approaches_the_potential_vortex():
    assert spin_up_reference(np.array([1.0]), 0.5, 1.0, 0.1, 400.0)[0] == pytest.approx(0.25, rel=0.05)


def test_spinning_cylinder_drives_a_potential_vortex():
    # The regularized surface acts ~½Δx larger than R (the immersed-boundary O(Δx) error),
    # hence the coarse bound; the slow tier checks that the error falls under refinement.
    # t = 3 (625 steps): the error is already at its t = 6 level (0.046 vs 0.046), at half the cost
    err, s = spin_error(0.04, t_end=3.0)
    assert err < 0.05
    # the turning body is refactored as it leaves the reference pose (one build would mean the
    # reference never follows it), but amortised: far fewer builds than steps, and CG stays short
    iterations = s.current_step.schur.iterations
    assert 1 < s.schur_builds < s.step_index / 5, (s.schur_builds, s.step_index)
    assert len(iterations) > 0 and max(iterations) <= 2 * s.current_step.schur.max_iter, max(iterations)


@pytest.mark.slow
def test_spinning_cylinder_error_falls_under_refinement():
    coarse, _ = spin_error(0.04)
    fine, _ = spin_error(0.02)
    assert fine < 0.03
    assert coarse / fine > 1.6, (coarse, fine)


def test_external_alpha_input_matches_the_same_table_motion():
    rate = 0.5
    table = SolverConfig(motion=MotionConfig(kind="table", table_t=(0.0, 10.0), table_alpha=(0.0, 10 * rate),
                                             alpha_rate_bound=rate), **COARSE, dt=0.01)
    external = SolverConfig(motion=MotionConfig(kind="external", alpha_rate_bound=rate), **COARSE, dt=0.01)
    a, b = Solver(table), Solver(external)
    for k in range(1, 4):  # three communication steps of 0.1
        b.set_alpha_target(0.1 * k, rate * 0.1 * k)
        a.advance(0.1 * k)
        b.advance(0.1 * k)
    assert np.allclose(a.omega, b.omega, rtol=0, atol=1e-9 * np.abs(a.omega).max())
    assert np.allclose(a.coefficients(), b.coefficients(), rtol=1e-8)


def test_external_input_out_of_range_is_refused():
    from solver_fmu.errors import ConfigError

    s = Solver(SolverConfig(motion=MotionConfig(kind="external", alpha_rate_bound=1.0), **COARSE))
    with pytest.raises(ConfigError, match="alpha input rate"):
        s.set_alpha_target(0.1, 0.5)  # 5 rad per unit time > bound 1
    with pytest.raises(ConfigError, match="alpha input"):
        s.set_alpha_target(0.1, float("nan"))


def force_jitter(dx: float, delta: str) -> tuple[float, float]:
    """(rms of the forcing C_L about a cubic trend, mean C_L) over the constant-rate part of a
    fast ramp (K = 1.25, t 0.25–0.45): the true lift is smooth there, so the residual is the
    spurious force oscillation of points crossing grid lines."""
    cfg = SolverConfig(dx=dx, start="rest", body=BodyConfig(delta=delta),
                       motion=MotionConfig(K=1.25, t_ramp=0.1, delta_alpha=1.0),
                       domain=(-1.0, 2.5, -1.5, 1.2), crop=(-0.5, 2.0, -0.6, 0.6), store_interval=None)
    s = _run(cfg, 0.25)
    t, cl = [], []
    while s.t < 0.45:
        s.step()
        t.append(s.t)
        cl.append(s.coefficients()[0])
    t, cl = np.array(t), np.array(cl)
    return float(np.sqrt(np.mean((cl - np.polyval(np.polyfit(t, cl, 3), t)) ** 2))), float(cl.mean())


def test_moving_body_force_oscillation_is_damped_by_the_smoothed_kernel_and_falls_under_refinement():
    # measured: Roma 1.29 / smooth3 0.56 at Δx = 0.04 (mean C_L ≈ 7.5), smooth3 0.25 at Δx = 0.02
    roma, _ = force_jitter(0.04, "roma3")
    coarse, mean_cl = force_jitter(0.04, "smooth3")
    fine, _ = force_jitter(0.02, "smooth3")
    print(f"C_L jitter: roma3 {roma:.3f}, smooth3 {coarse:.3f} (Δx 0.04), {fine:.3f} (Δx 0.02); mean C_L {mean_cl:.2f}")
    assert coarse < 0.6 * roma
    assert coarse < 0.1 * mean_cl
    assert fine < 0.6 * coarse
