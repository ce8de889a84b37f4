"""Slow verification tier (CI runs it through `make test-slow`).

3. Circular cylinder at Re = 40 (steady wake: drag and recirculation length) and at Re = 100 after
   shedding is established (Liu, Zheng & Sung 1998: St 0.164, C_D 1.350, C_L ±0.339; accepted bands
   St 0.165 ± 0.004, C_D 1.34 ± 0.03, C_L 0.33 ± 0.02).
5. Forces from the integrated surface pressure and wall shear agree with the forcing-based force
   within 3 % (cylinder; pitching NACA 0012 with a gust).
7. Paper §3.1.1 physics: the added-mass lift jump at ramp onset, the roughly linear lift rise during
   the ramp, and the gust-only transient that returns to the undisturbed value.
"""

import numpy as np
import pytest

from bench.studies import cylinder_sequenced, disc_momentum, disc_terms, shedding_cylinder, strouhal
from bench.wall_pressure import FIG4_WINDOW, PITCH_GUST, PITCH_GUST_WINDOW, STUDY_WAKE
from solver_fmu.cases import FIG4
from solver_fmu.config import BodyConfig, MotionConfig, SolverConfig
from solver_fmu.run import simulate
from solver_fmu.solver import Solver

pytestmark = pytest.mark.slow


def shedding_statistics(t, cl, cd, t_from):
    m = t >= t_from
    t, cl, cd = t[m], cl[m], cd[m]
    return strouhal(t, cl), 0.5 * (cl.max() - cl.min()), cd.mean()


SHEDDING_FROM = 60.0  # saturated shedding: the statistics and the traction check use t ≥ 60
TRACTION_EVERY = 2  # traction sampled at every 2nd stored instant (Δt = 0.1, ≈ 60 per shedding period):
# one traction evaluation costs about half an output interval's stepping


def cylinder_run(t_final=80.0, dx=0.02, x_max=12.0, traction_from=SHEDDING_FROM):
    """(solver, (t, C_L, C_D) every 0.05, (t, C_L, ΔC_L, ΔC_D) from ``traction_from`` on), where
    ΔC = traction-based − forcing-based coefficient (:func:`traction_mismatch`)."""
    # Shedding saturates slowly: at Δx = 0.02 with the wake held to x = 12 the C_L amplitude falls
    # from 0.44 (t = 10…20) to 0.39 (t = 40…50) and holds from t ≈ 60 (0.385 with a kick of
    # σ = 0.2, 0.379 with this one); the statistics use t ≥ 60. The domain's size matters
    # (Δx = 0.04: 0.359 with x ≤ 12, 0.392 with x ≤ 24, 0.390 with |y| ≤ 4, 0.358 with (−2, 30) × (−6, 6)).
    # Offset by Δx/4 and kicked by a weak, wide transverse impulse in the near wake so shedding
    # starts early; wide so that its induced speed (≈ 0.5 U∞) leaves the time step near Δx/U∞.
    cfg = shedding_cylinder(dx, x_max, 2.0, t_final)
    s = Solver(cfg)
    out, traction = [], []
    while s.t < t_final - 1e-9:
        s.advance(s.t + 0.05)
        out.append((s.t, *s.coefficients()))
        if s.t >= traction_from - 1e-9 and len(out) % TRACTION_EVERY == 0:
            diff, coeff = traction_mismatch(s)
            traction.append((s.t, coeff[1], diff[1], diff[0]))
    return s, np.array(out).T, np.array(traction).reshape(-1, 4).T


def recirculation_length(s: Solver, centre_x: float = 0.0, radius: float = 0.5) -> float:
    """Length of the reversed-flow region on the wake axis y = 0 behind the cylinder (in D)."""
    u, _ = s.velocity(s.psi)
    jc = int(round(-s.grid.y0 / s.grid.h))  # y = 0 is a node row: average the faces on either side
    u_axis, x = 0.5 * (u[:, jc - 1] + u[:, jc]), s.grid.xn
    behind = x > centre_x + radius
    xa, ua = x[behind], u_axis[behind]
    i = np.where(ua < 0)[0][-1]
    x_end = xa[i] - ua[i] * (xa[i + 1] - xa[i]) / (ua[i + 1] - ua[i])
    return (x_end - centre_x - radius) / (2 * radius)


def test_cylinder_re40_steady_drag_and_recirculation_length():
    # Re = 40 references: Fornberg (1980) C_D 1.498, L/D 2.24; Dennis & Chang (1970) 1.522, 2.345;
    # Linnick & Fasel (2005) 1.54, 2.28; Taira & Colonius (2007) 1.54, 2.30. Steady by t ≈ 30 here.
    # The vorticity domain matters (its truncation, issue 17): with the step's weighted force
    # (docs/journal/2026-12-15-timestep.md) C_D is 1.5758 in (−2, 12) × (−3, 3) at Δx = 0.04 and 1.5601 at Δx = 0.02
    # (L/D 2.283, 2.228), 1.5587 in (−2, 16) × (−4, 4) at Δx = 0.04 (L/D 2.331). The old last-stage
    # force read 1.530 in the small domain: 3 % low at this a = νΔt/Δx² (0.5 then, 0.3 now).
    cfg = SolverConfig(body=BodyConfig(kind="circle", size=1.0), reynolds=40.0,
                       motion=MotionConfig(kind="fixed", pivot=(0.0, 0.0)),
                       domain=(-2.0, 16.0, -4.0, 4.0), dx=0.04, start="rest", t_final=40.0,
                       wake=None, store_interval=None)  # the rule the domain numbers above were measured with
    s = Solver(cfg)
    s.advance(40.0)
    cl, cd = s.coefficients()
    length = recirculation_length(s)
    print(f"cylinder Re=40: C_D = {cd:.4f}, L/D = {length:.3f}, C_L = {cl:.1e}")
    assert 1.48 <= cd <= 1.56
    assert 2.20 <= length <= 2.36
    assert abs(cl) < 1e-8  # the body and grid are mirror-symmetric about y = 0


@pytest.fixture(scope="module")
def cylinder():
    return cylinder_run()


@pytest.fixture(scope="module")
def shedding(cylinder):
    _, (t, cl, cd), _ = cylinder
    st, cl_amp, cd_mean = shedding_statistics(t, cl, cd, t_from=SHEDDING_FROM)
    print(f"cylinder Re=100: St = {st:.4f}, C_L amplitude = {cl_amp:.4f}, mean C_D = {cd_mean:.4f}")
    return st, cl_amp, cd_mean


def test_cylinder_strouhal_and_mean_drag(shedding):
    st, _, cd_mean = shedding
    assert st == pytest.approx(0.165, abs=0.004)
    assert cd_mean == pytest.approx(1.34, abs=0.03)


@pytest.mark.xfail(raises=AssertionError,
                   reason="small-domain artifact: saturated C_L amplitude 0.380 (t = 60…80, Δx = 0.02, vorticity "
                          "domain (−2, 12) × (−2, 2); Roma kernel 0.379) against 0.33 ± 0.02; the same grid in "
                          "(−2, 30) × (−6, 6) gives 0.347 (test_free_space_cylinder_*)")
def test_cylinder_lift_amplitude(shedding):
    _, cl_amp, _ = shedding
    assert cl_amp == pytest.approx(0.33, abs=0.02)


@pytest.fixture(scope="module")
def free_space_shedding():
    # The big domain is too costly to start from rest at Δx = 0.02 (≈ 80 min): shedding is
    # established at Δx = 0.04 (t = 50), then the vorticity is interpolated to Δx = 0.02 and run for
    # 20 units; the statistics use the last 10 (smoothed kernel: St 0.1637, C_L amplitude 0.347,
    # C_D 1.320; Roma kernel: 0.1639, 0.339, 1.299).
    out = cylinder_sequenced(0.02, 30.0, 6.0, t_coarse=50.0, t_fine=20.0)
    w = out["windows"][-1]
    print(f"cylinder Re=100, domain (−2, 30) × (−6, 6), Δx = 0.02, fine t {w['t']}: St = {w['strouhal']:.4f}, "
          f"C_L amplitude = {w['cl_amplitude']:.4f}, mean C_D = {w['cd_mean']:.4f}")
    return w


def test_free_space_cylinder_strouhal(free_space_shedding):
    assert free_space_shedding["strouhal"] == pytest.approx(0.165, abs=0.004)


@pytest.mark.xfail(raises=AssertionError,
                   reason="goal missed by 0.0015: with the step's weighted force "
                          "(docs/journal/2026-12-15-timestep.md) the "
                          "saturated C_L amplitude over t = 10…20 of the fine run is 0.3515 against 0.33 ± 0.02 "
                          "(mean C_D 1.352); the last-stage force, ≈ 3 % low at a = 0.5, read 0.347 (C_D 1.320), "
                          "and until 2026-12-15 the window was t = 0…10 (a record ending at 19.99 lost the last one)")
def test_free_space_cylinder_lift_amplitude(free_space_shedding):
    assert free_space_shedding["cl_amplitude"] == pytest.approx(0.33, abs=0.02)


def test_free_space_cylinder_mean_drag(free_space_shedding):
    assert free_space_shedding["cd_mean"] == pytest.approx(1.34, abs=0.03)


def traction_mismatch(solver):
    """(C_D, C_L) from surface pressure + shear minus the forcing-based ones."""
    fp, fv = solver.traction_force()
    return 2 * (fp + fv - solver.body_force()), 2 * solver.body_force()


def test_cylinder_surface_traction_drag_matches_forcing(cylinder):
    s, _, _ = cylinder
    diff, coeff = traction_mismatch(s)
    err = abs(diff[0]) / abs(coeff[0])
    print(f"cylinder t = {s.t:.1f}: forcing C_D = {coeff[0]:.4f}, traction C_D = {coeff[0] + diff[0]:.4f}, "
          f"rel. {err:.4f}")
    assert err < 0.03


def test_cylinder_traction_window_covers_shedding_cycles(cylinder, shedding):
    """The traction check below samples at least two whole shedding periods, finely."""
    _, _, (t, _, _, _) = cylinder
    st, _, _ = shedding
    assert len(t) > 0 and (t[-1] - t[0]) * st >= 2.0, (t[:1], t[-1:], st)
    assert np.diff(t).max() * st < 1 / 40  # ≥ 40 samples per period


@pytest.mark.xfail(raises=AssertionError,
                   reason="goal missed: during shedding the traction-based C_L differs from the forcing-based one by "
                          "3–10 % of the C_L amplitude over a shedding cycle (Roma kernel: ~0.014 at t = 12 to ~0.04 "
                          "at t = 45; at t = 80 only 0.009 with the smoothed kernel, which is why a check at one "
                          "instant passed); at Δx = 0.04 the gap is 12 % of C_L, in phase with it. "
                          "Cause: the truncated vorticity domain (README, control-volume study): in (−2, 30) × (−6, 6) "
                          "the traction C_L amplitude is within 3 % of the forcing one", strict=True)
def test_cylinder_surface_traction_lift_matches_forcing_over_shedding_cycles(cylinder, shedding):
    """max over t ∈ [60, 80] of |C_L(traction) − C_L(forcing)| below 3 % of the C_L amplitude."""
    _, _, (t, cl, gap_l, gap_d) = cylinder
    _, cl_amp, _ = shedding
    rel = np.abs(gap_l) / cl_amp
    k = int(np.argmax(rel))
    print(f"cylinder t ∈ [{t[0]:.1f}, {t[-1]:.1f}] ({len(t)} samples): traction − forcing C_L up to "
          f"{rel[k]:.4f} of the amplitude {cl_amp:.4f} (t = {t[k]:.2f}, C_L = {cl[k]:.4f}); mean |gap| "
          f"{rel.mean():.4f}; C_D gap up to {np.abs(gap_d).max():.4f}")
    assert rel.max() < 0.03




def test_pitching_airfoil_with_gust_disc_momentum_balance_matches_forcing():
    """The pressure field away from the wall against the forcing: the momentum balance of discs
    about the pivot that hold the body, F = −d/dt∫u − ∫ω ẑ×u − ∮P_B n + ν∮ω ẑ×n (time derivative
    by a centred difference over two steps), during the gust's passage and the pitch ramp."""
    from solver_fmu.run import steady_state

    omega0, force0 = steady_state(PITCH_GUST)
    s = Solver(PITCH_GUST, initial_vorticity=omega0)
    s.force_points = force0
    pivot = np.asarray(PITCH_GUST.motion.pivot)
    radii = 0.75 + s.grid.h * np.array([4.0, 6.0])  # r_body = 0.75 about the quarter chord
    errors = []
    for t in (0.6, 0.9, 1.2):
        s.advance(t - s.dt)
        before = [disc_momentum(s, pivot, r) for r in radii]
        s.step()
        rest = [disc_terms(s, pivot, r) for r in radii]
        F = s.body_force()
        s.step()
        after = [disc_momentum(s, pivot, r) for r in radii]
        for m0, m, m1 in zip(before, rest, after, strict=True):
            errors.append(np.linalg.norm(-(m1 - m0) / (2 * s.dt) + m - F) / np.linalg.norm(F))
    print("NACA 0012 pitching + gust: disc balance vs forcing relative differences", np.round(errors, 4))
    assert max(errors) < 0.03


def traction_gaps(s: Solver, times) -> tuple[np.ndarray, np.ndarray]:
    """(t, |pressure + shear − forcing force| / |forcing force|) at ``times``: the surface force
    from all surface points under the sensor probe rule plus the wall shear (traction_force)."""
    out = []
    for t in times:
        s.advance(float(t))
        fp, fv = s.traction_force()
        F = s.body_force()
        out.append((s.t, np.linalg.norm(fp + fv - F) / np.linalg.norm(F)))
    return np.array(out).T


@pytest.mark.xfail(raises=AssertionError, strict=True, reason=(
    "goal missed (docs/journal/2026-12-15-wall-pressure.md): over the window t ∈ [0.2, 1.5] (every 0.05) "
    "at Δx = 0.02 the "
    "surface pressure + shear misses the forcing force by up to 21.1 % (t = 0.45, the gust's passage; "
    "mean 8.2 %; 14.0 / 2.9 / 5.9 % at t = 0.6 / 0.9 / 1.2). A large part is already there in the steady "
    "flow at α = 0 (drag 0.388 against 0.440, 11.7 %: wall shear and pressure drag extrapolated from 2Δx and 3Δx "
    "through the delta function's smearing), the rest is the leading edge (radius 0.016 < Δx) during the gust. "
    "No probe rule tried (2Δx; 3Δx/4Δx linear; 2/3/4Δx quadratic) nor the forcing-based jump rule is within 3 %"))
def test_pitching_airfoil_with_gust_surface_traction_matches_forcing():
    from solver_fmu.run import steady_state

    cfg = PITCH_GUST
    omega0, force0 = steady_state(cfg)
    s = Solver(cfg, initial_vorticity=omega0)
    s.force_points = force0
    t, err = traction_gaps(s, np.arange(PITCH_GUST_WINDOW[0], PITCH_GUST_WINDOW[1] + 1e-9, 0.05))
    k = int(np.argmax(err))
    print(f"NACA 0012 pitching + gust, t ∈ [{t[0]:.2f}, {t[-1]:.2f}]: traction vs forcing up to {err[k]:.4f} "
          f"(t = {t[k]:.3f}), mean {err.mean():.4f}; at 0.6/0.9/1.2: {np.round(np.interp([0.6, 0.9, 1.2], t, err), 4)}")
    assert err.max() < 0.03


@pytest.mark.xfail(raises=AssertionError, strict=True, reason=(
    "goal missed (docs/journal/2026-12-15-wall-pressure.md): over the Fig. 4 gust passage t ∈ [0.8, 1.6] "
    "at Δx = 0.02 the "
    "surface pressure + shear misses the forcing force by up to 21.4 % (t = 1.57, the force back to the drag; "
    "mean 8.7 %; sampled every 0.024 at Δt = 0.0012: up to 31.5 % at t = 1.16, where the lift changes sign); the "
    "same wall rule misses the steady drag by 11.7 %; 59.4 / 31.5 / 12.0 % on Δx = 0.04 / 0.02 / 0.01"))
def test_fig4_gust_passage_surface_traction_matches_forcing():
    from solver_fmu.run import start_state

    s = start_state(Solver(FIG4(t_final=FIG4_WINDOW[1], wake=STUDY_WAKE)))  # the wall-pressure study's rule
    t, err = traction_gaps(s, np.arange(FIG4_WINDOW[0], FIG4_WINDOW[1] + 1e-9, 0.048))
    k = int(np.argmax(err))
    print(f"Fig. 4 gust passage, t ∈ [{t[0]:.2f}, {t[-1]:.2f}]: traction vs forcing up to {err[k]:.4f} "
          f"(t = {t[k]:.3f}), mean {err.mean():.4f}")
    assert err.max() < 0.03


@pytest.fixture(scope="module")
def ramp_only():
    return simulate(SolverConfig(motion=MotionConfig(kind="ramp", K=0.125), store_every=1, store_interval=None))


def test_ramp_onset_added_mass_jump_and_linear_lift_rise(ramp_only):
    r = ramp_only
    acc = np.gradient(r.alpha_dot, r.t)
    onset = (r.t > 0.8) & (r.t < 1.25)
    # lift jumps while α̈ > 0 at the start of the ramp, faster than the quasi-steady 2π α slope
    i0, i1 = np.searchsorted(r.t, [0.85, 1.1])
    assert acc[onset].max() > 0
    assert (r.cl[i1] - r.cl[i0]) > 2 * np.pi * (r.alpha[i1] - r.alpha[i0])
    ramp = (r.t > 1.4) & (r.t < 2.8)
    fit = np.polyfit(r.alpha[ramp], r.cl[ramp], 1)
    resid = r.cl[ramp] - np.polyval(fit, r.alpha[ramp])
    r2 = 1 - resid.var() / r.cl[ramp].var()
    print(f"ramp: onset ΔC_L = {r.cl[i1] - r.cl[i0]:.3f} (quasi-steady 2πΔα = "
          f"{2 * np.pi * (r.alpha[i1] - r.alpha[i0]):.3f}); dC_L/dα = {fit[0]:.3f} per rad, R² = {r2:.4f}")
    assert fit[0] > 0 and r2 > 0.95
    # the deceleration at the end of the ramp (t ≈ 3) takes lift away (negative added mass), and
    # sensor 5 (suction side near the LE) stays in suction throughout (paper §3.1.1)
    i_top, i_end = np.searchsorted(r.t, [2.8, 3.1])
    assert r.cl[i_end] < r.cl[i_top]
    assert np.all(r.cp[:, 4] < 0)


def test_gust_only_transient_returns_to_undisturbed_value():
    base = FIG4.gust_only(store_interval=None, store_every=10)  # the Fig. 4 gust, airfoil fixed at α = 0
    r = simulate(base)
    undisturbed = simulate(base.replace(gust=None, t_final=0.5))
    cl0, cd0 = undisturbed.cl[-1], undisturbed.cd[-1]
    peak = np.abs(r.cl - cl0).max()
    print(f"gust only: peak |ΔC_L| = {peak:.3f}, final ΔC_L = {r.cl[-1] - cl0:.4f}, ΔC_D = {r.cd[-1] - cd0:.4f}")
    assert peak > 1.0  # the encounter is strong
    assert abs(r.cl[-1] - cl0) < 0.05 * peak
    assert abs(r.cd[-1] - cd0) < 0.05
