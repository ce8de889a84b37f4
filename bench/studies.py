"""Long physics studies behind numbers quoted in the README (reports, not tests, not in `make bench`:
each takes minutes to an hour on 2 cores).

    python -m bench.studies gust-speed [--sigma 0.05 0.1 ...] [--dy 2 0 ...]
    python -m bench.studies cylinder --dx 0.04 --x-max 12 --y-half 2 --t-final 100 [--delta peskin4]
    python -m bench.studies control-volume --dx 0.04 --x-max 12 --y-half 2
    python -m bench.studies cylinder-sequenced --dx 0.02 --x-max 30 --y-half 6 --t-coarse 50 --t-fine 20

``gust-speed``: peak flow speed, checked every solver step, when the paper's gust passes a fixed
NACA 0012 at α = 0, against the bound the time-step rule uses (`solver_fmu.timestep.gust_speed`).
``cylinder``: the Re = 100 cylinder's C_L amplitude, mean C_D and St in 10-unit windows, for a
chosen vorticity domain, grid and regularized delta function (the domain, grid and kernel studies
of the README's verification table).
``cylinder-sequenced``: the same cylinder on a grid too costly to start from rest (big domain, fine
Δx): run at 2Δx to ``t_coarse``, interpolate the vorticity to Δx (bilinear) and continue for
``t_fine``; windows of 10 units on the fine grid.
``control-volume``: the shedding cylinder's force from a momentum balance over discs of growing
radius (Lamb vector and momentum inside, pressure P_B and vorticity on the rim) beside the forcing-
and traction-based forces: the balance is exact for the discrete flow only if the pressure field is,
so a balance that drifts with the disc's area exposes a spurious near-uniform pressure gradient.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from solver_fmu.config import BodyConfig, DeltaKind, GustConfig, MotionConfig, SolverConfig
from solver_fmu.run import steady_state
from solver_fmu.solver import Solver
from solver_fmu.timestep import gust_speed


def peak_gust_speed(sigma: float, dy: float, y0: float = 0.0, t0: float = 0.3, t_end: float = 0.7) -> dict:
    cfg = SolverConfig(motion=MotionConfig(kind="fixed"), store_interval=None,
                       gust=GustConfig(Dy=dy, sigma_x=sigma, sigma_y=sigma,
                                                                          y0=y0, t0=t0))
    omega0, force0 = steady_state(cfg)
    s = Solver(cfg, initial_vorticity=omega0)
    s.force_points = force0
    peak = peak_sum = 0.0
    while s.t < t_end:
        s.step()
        u, v = s.velocity(s.psi)
        uc, vc = s.grid.cell_velocity(u, v)
        peak = max(peak, float(np.abs(u).max()), float(np.abs(v).max()))
        peak_sum = max(peak_sum, float((np.abs(uc) + np.abs(vc)).max()))
    jet = math.sqrt(math.hypot(2.0, dy) / (2 * math.sqrt(math.pi) * sigma * cfg.gust.sigma_t))
    return {"sigma": sigma, "Dy": dy, "y0": y0, "dt": s.dt, "peak_speed": peak, "bound": 1.0 + gust_speed(cfg),
            "measured_over_jet_estimate": (peak - 1.0) / jet, "peak_advective_cfl": peak_sum * s.dt / s.grid.h}


def shedding_cylinder(dx: float, x_max: float, y_half: float, t_final: float,
                      delta: str = DeltaKind.SMOOTH3.value) -> SolverConfig:
    """The slow tier's Re = 100 cylinder: offset by Δx/4 and kicked by a weak, wide transverse impulse.
    Vorticity is dropped at the edge (``wake`` None), the rule the domain-size studies of
    docs/verification.md were measured with; the far-wake buffer is checked against a large domain
    on its own (tests/solver/test_wake_slow.py)."""
    return SolverConfig(wake=None, store_interval=None,
        body=BodyConfig(kind="circle", size=1.0, center=(0.0, dx / 4), delta=delta),
        motion=MotionConfig(kind="fixed", pivot=(0.0, 0.0)),
        domain=(-2.0, x_max, -y_half, y_half), dx=dx, start="rest", t_final=t_final,
        gust=GustConfig(Dx=0.0, Dy=0.5, sigma_x=0.4, sigma_y=0.4, x0=1.5, y0=0.0, t0=3.0),
    )


def cylinder_windows(dx: float, x_max: float, y_half: float, t_final: float,
                     delta: str = DeltaKind.SMOOTH3.value) -> dict:
    cfg = shedding_cylinder(dx, x_max, y_half, t_final, delta)
    s = Solver(cfg)
    t, cl, cd = _record(s, t_final)
    windows = _windows(t, cl, cd, 10.0, 10.0)
    return {"dx": dx, "domain": list(cfg.domain), "delta": cfg.body.delta.value, "dt": s.dt, "windows": windows}


def strouhal(t: np.ndarray, cl: np.ndarray) -> float | None:
    """Shedding frequency (D = U∞ = 1) from the mean spacing of C_L's zero crossings, upward and
    downward (half periods, linearly interpolated); None with fewer than two crossings. Both
    directions count so that a 10-unit window (≈ 1.6 periods at St 0.164) always has enough:
    upward crossings alone are one or two there, depending on the phase."""
    x = np.where((cl[:-1] < 0) != (cl[1:] < 0))[0]
    tx = t[x] - cl[x] * (t[x + 1] - t[x]) / (cl[x + 1] - cl[x])
    return float(1 / (2 * np.diff(tx).mean())) if len(tx) > 1 else None


def _windows(t: np.ndarray, cl: np.ndarray, cd: np.ndarray, start: float, width: float) -> list[dict]:
    out = []
    # a window may end up to two samples short of the record (advance stops at the last step at or
    # before each sample time, so a record of 20 units can end at 19.99)
    for a in np.arange(start, t[-1] - width + 2 * np.median(np.diff(t)), width):
        m = (t >= a) & (t < a + width)
        out.append({"t": [float(a), float(a + width)], "cl_amplitude": float(np.ptp(cl[m]) / 2),
                    "cd_mean": float(cd[m].mean()), "strouhal": strouhal(t[m], cl[m])})
    return out


def _record(s: Solver, t_end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, C_L, C_D) sampled every max(0.05, Δt) up to ``t_end`` (advance never takes a partial step)."""
    every = max(0.05, s.dt)
    rec = []
    for k in range(1, int(t_end / every + 1e-9) + 1):
        s.advance(k * every)
        rec.append((s.t, *s.coefficients()))
    return tuple(np.array(rec).T)


def cylinder_sequenced(dx: float, x_max: float, y_half: float, t_coarse: float, t_fine: float,
                       delta: str = DeltaKind.SMOOTH3.value, window: float = 10.0) -> dict:
    from scipy.ndimage import map_coordinates

    fine_cfg = shedding_cylinder(dx, x_max, y_half, t_fine, delta).replace(gust=None)  # the kick is long over
    coarse = Solver(shedding_cylinder(2 * dx, x_max, y_half, t_coarse, delta).replace(body=fine_cfg.body))
    while coarse.t < t_coarse - 1e-9:
        coarse.advance(coarse.t + max(0.05, coarse.dt))
    fine = Solver(fine_cfg)
    gc, gf = coarse.grid, fine.grid
    X, Y = np.meshgrid(gf.xn, gf.yn, indexing="ij")
    fine.set_state(map_coordinates(coarse.omega, ((X - gc.x0) / gc.h, (Y - gc.y0) / gc.h), order=1))
    t, cl, cd = _record(fine, t_fine)
    return {"dx": dx, "domain": list(fine.config.domain), "delta": fine.config.body.delta.value,
            "coarse": {"dx": 2 * dx, "t": coarse.t}, "dt": fine.dt, "windows": _windows(t, cl, cd, 0.0, window)}


def _disc_masks(s: Solver, centre: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    (xu, yu), (xv, yv) = s.grid.u_coords(), s.grid.v_coords()
    return (np.hypot(xu - centre[0], yu - centre[1]) < radius, np.hypot(xv - centre[0], yv - centre[1]) < radius)


def disc_momentum(s: Solver, centre: np.ndarray, radius: float) -> np.ndarray:
    """Momentum of the fluid inside a disc (ρ = 1; the fluid inside the body included)."""
    u, v = s.velocity(s.psi)
    inside_u, inside_v = _disc_masks(s, centre, radius)
    return np.array([u[inside_u].sum(), v[inside_v].sum()]) * s.grid.h**2


def disc_terms(s: Solver, centre: np.ndarray, radius: float, n_rim: int = 400) -> np.ndarray:
    """−∫ω ẑ×u − ∮P_B n + ν∮ω ẑ×n for a disc that holds the body."""
    from scipy.ndimage import map_coordinates

    g, h = s.grid, s.grid.h
    u, v = s.velocity(s.psi)
    qx, qy = g.lamb(s.omega, u, v)
    inside_u, inside_v = _disc_masks(s, centre, radius)
    lamb = np.array([qx[inside_u].sum(), qy[inside_v].sum()]) * h * h
    th = 2 * np.pi * (np.arange(n_rim) + 0.5) / n_rim
    normal = np.stack([np.cos(th), np.sin(th)], axis=1)
    rim = centre + radius * normal
    ix, iy = (rim[:, 0] - g.x0) / h, (rim[:, 1] - g.y0) / h
    p_b = map_coordinates(s.pressure_field((u, v)), (ix - 0.5, iy - 0.5), order=3)
    w = map_coordinates(s.omega, (ix, iy), order=3)
    tangent = np.stack([-normal[:, 1], normal[:, 0]], axis=1)
    ds = 2 * np.pi * radius / n_rim
    rim_force = (-(p_b[:, None] * normal) + s.nu * w[:, None] * tangent).sum(axis=0) * ds
    return rim_force - lamb


def control_volume(dx: float, x_max: float, y_half: float, t_from: float = 40.0, t_to: float = 46.0,
                   radii_cells: tuple[int, ...] = (4, 6, 8, 10, 12)) -> dict:
    """C_L amplitude and mean C_D over [t_from, t_to] of the shedding cylinder (the ``cylinder``
    study's case) from the forcing, the surface traction and the disc balances
    F = −d/dt∫u − ∫ω ẑ×u − ∮P_B n + ν∮ω ẑ×n (d/dt by a centred difference over two steps); the
    disc C_L is also fitted linearly in the disc's area, C_L(A) = a + bA, at every sample."""
    cfg = shedding_cylinder(dx, x_max, y_half, t_to)
    centre = np.asarray(cfg.body.center)
    s = Solver(cfg)
    every = max(0.1, s.dt)
    while s.t < t_from - 1e-9:
        s.advance(s.t + every)
    radii = 0.5 + dx * np.asarray(radii_cells, float)
    rows = []
    while s.t < t_to - 1e-9:
        s.advance(s.t + every)
        before = [disc_momentum(s, centre, r) for r in radii]
        s.step()
        now = [disc_terms(s, centre, r) for r in radii]
        fp, fv = s.traction_force()
        row = [*s.coefficients(), (fp + fv)[1] / 0.5, (fp + fv)[0] / 0.5]
        s.step()
        after = [disc_momentum(s, centre, r) for r in radii]
        for m0, rest, m1 in zip(before, now, after, strict=True):
            force = -(m1 - m0) / (2 * s.dt) + rest
            row += [2 * force[1], 2 * force[0]]
        rows.append(row)
    r = np.array(rows)
    cl_disc, cd_disc = r[:, 4::2], r[:, 5::2]
    area = np.pi * radii**2
    slope, intercept = np.polyfit(area, cl_disc.T, 1)

    def amp(x: np.ndarray) -> float:
        return float(np.ptp(x) / 2)

    return {"dx": dx, "domain": list(cfg.domain), "window": [t_from, t_to],
            "forcing": {"cl_amplitude": amp(r[:, 0]), "cd_mean": float(r[:, 1].mean())},
            "traction": {"cl_amplitude": amp(r[:, 2]), "cd_mean": float(r[:, 3].mean())},
            "discs": [{"radius": float(R), "cl_amplitude": amp(cl_disc[:, k]), "cd_mean": float(cd_disc[:, k].mean())}
                      for k, R in enumerate(radii)],
            "disc_fit": {"cl_amplitude_at_zero_area": amp(intercept),
                         "max_abs_zero_area_minus_forcing": float(np.abs(intercept - r[:, 0]).max()),
                         "cl_amplitude_at_body_area": amp(intercept + slope * np.pi / 4),
                         "dcl_darea_amplitude": amp(slope)}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="study", required=True)
    g = sub.add_parser("gust-speed")
    g.add_argument("--sigma", type=float, nargs="+", default=[0.05, 0.08, 0.1, 0.12, 0.15, 0.2])
    g.add_argument("--dy", type=float, nargs="+", default=[0.0, 2.0])

    def case(name: str, dx: float, x_max: float, y_half: float, delta: bool = True) -> argparse.ArgumentParser:
        q = sub.add_parser(name)
        q.add_argument("--dx", type=float, default=dx)
        q.add_argument("--x-max", type=float, default=x_max)
        q.add_argument("--y-half", type=float, default=y_half)
        if delta:
            q.add_argument("--delta", choices=[d.value for d in DeltaKind], default=DeltaKind.SMOOTH3.value)
        return q

    case("cylinder", 0.04, 12.0, 2.0).add_argument("--t-final", type=float, default=100.0)
    q = case("cylinder-sequenced", 0.02, 30.0, 6.0)
    q.add_argument("--t-coarse", type=float, default=50.0)
    q.add_argument("--t-fine", type=float, default=20.0)
    case("control-volume", 0.04, 12.0, 2.0, delta=False)
    a = p.parse_args(argv)
    if a.study == "gust-speed":
        out = [peak_gust_speed(s, d) for s in a.sigma for d in a.dy]
    elif a.study == "cylinder":
        out = cylinder_windows(a.dx, a.x_max, a.y_half, a.t_final, a.delta)
    elif a.study == "cylinder-sequenced":
        out = cylinder_sequenced(a.dx, a.x_max, a.y_half, a.t_coarse, a.t_fine, a.delta)
    else:
        out = control_volume(a.dx, a.x_max, a.y_half)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
