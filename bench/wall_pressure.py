"""Wall pressure of the NACA 0012 (issue 17 parts 2 and 3): the sensor Cp under several wall
rules, the surface-pressure force against the forcing force, and the grid study of every
sensor's Cp(t) (docs/journal/2026-12-15-wall-pressure.md).

    python -m bench.wall_pressure force --case pitch-gust --dx 0.02      # traction vs forcing over a window
    python -m bench.wall_pressure force --case fig4 --dx 0.02
    python -m bench.wall_pressure force --profile --case fig4 --dx 0.04 0.02 0.01 --out fig4.json   # grid study
    python -m bench.wall_pressure reference --out tests/fixtures/wall_pressure_dx001.json      # ≈ 45 min
    python -m bench.wall_pressure reference --from-runs steady0.json steady10.json fig4.json --out …

Steady states at Δx ≥ 0.02 are the cached precursors (20 units from rest); at Δx = 0.01 the
precursor of Δx = 0.02 is interpolated and relaxed for :data:`FINE_RELAX` units (a 20-unit
precursor at Δx = 0.01 is ≈ 6700 steps, five times the relaxation's 1333).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from scipy.ndimage import map_coordinates

from solver_fmu import diagnostics
from solver_fmu.cases import FIG4
from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
from solver_fmu.ib import interpolation_matrix
from solver_fmu.motion import rotation
from solver_fmu.run import start_state, steady_state
from solver_fmu.solver import Solver

#: The study's wake rule: the paper's (vorticity dropped at the edge), the one its stored Δx = 0.01
#: reference was computed with (tests/fixtures/wall_pressure_dx001.json). The wall-pressure error
#: is the leading edge's, not the far wake's; the default far-wake buffer adds the blobs' pressure
#: (−∂φ_b/∂t, ≈ 1e−3 in Cp: docs/journal/2026-12-15-wake.md) and would only shift every grid alike.
STUDY_WAKE = None
#: The slow tier's pitch + gust case (tests/solver/test_slow_physics.py) and its window.
PITCH_GUST = SolverConfig(motion=MotionConfig(kind="ramp", K=0.5, t_ramp=0.5),
                          gust=GustConfig(Dy=0.5, sigma_x=0.15, sigma_y=0.15, t0=0.4, y0=0.05), wake=STUDY_WAKE,
                          store_interval=None)
PITCH_GUST_WINDOW = (0.2, 1.5)
#: The Fig. 4 gust passage.
FIG4_WINDOW = (0.8, 1.6)
#: Convective times a Δx = 0.01 steady state is relaxed after interpolation from Δx = 0.02.
FINE_RELAX = 4.0
#: The fixed Δt of the grid study (the same on every grid: the time error does not mix in;
#: Δt/2 changes the Fig. 4 C_L by 0.06 % at the default Δt ≈ 0.0024, docs/verification.md).
STUDY_DT = 0.0012

#: Wall rules: probe depths (in Δx) and the extrapolation weights to the wall.
PROBE_RULES = {"lin23": ((2.0, 3.0), (3.0, -2.0)),        # today's sensor rule
               "quad234": ((2.0, 3.0, 4.0), (3.0, -3.0, 1.0)),
               "at2": ((2.0,), (1.0,)),
               "lin34": ((3.0, 4.0), (4.0, -3.0))}


def wall_cp(s: Solver, fractions: np.ndarray) -> dict[str, np.ndarray]:
    """Cp at arc fractions under every probe rule (one pressure solve) and under the jump rule
    Cp = 2(E P_B + f_n/2 − P_B∞) + 1 − |u_body|² (E: the delta interpolation at the surface point,
    f_n the forcing's normal traction jump at the nearest surface point, Goza-filtered)."""
    g = s.grid
    p0, n0 = s.body.at_arc(fractions)
    alpha, alpha_dot, _ = s.motion.kinematics(s.t)
    R = rotation(-alpha)
    base, normals = (p0 - s.pivot) @ R.T + s.pivot, n0 @ R.T
    u, v = s.velocity(s.psi)
    depths = sorted({d for ds_, _ in PROBE_RULES.values() for d in ds_})
    nodes = np.stack([(base + d * g.h * normals - (g.x0, g.y0)) / g.h for d in depths])
    P, ci0, cj0 = diagnostics.pressure_near(s.assembly, s.current_step, s.state, nodes - 0.5, (u, v))
    speed2 = float(s.U @ s.U) or 1.0
    probe = {}
    for d, q in zip(depths, nodes, strict=True):
        ix, iy = q[:, 0], q[:, 1]
        pb = map_coordinates(P, (ix - 0.5 - ci0, iy - 0.5 - cj0), order=1)
        uu = map_coordinates(u, (ix, iy - 0.5), order=1)
        vv = map_coordinates(v, (ix - 0.5, iy), order=1)
        probe[d] = (2 * pb + speed2 - (uu**2 + vv**2)) / speed2
    out = {name: sum(w * probe[d] for d, w in zip(ds_, ws, strict=True)) for name, (ds_, ws) in PROBE_RULES.items()}
    # jump rule at the surface points themselves, then interpolated along the arc
    pts, vel, kin = s.body_state(s.t)
    nrm = s.body.normals @ R.T
    E = interpolation_matrix(pts, g.x0 + (ci0 + 0.5) * g.h, g.y0 + (cj0 + 0.5) * g.h, g.h, P.shape, s.assembly.delta)
    fn = filtered_normal_jump(s, nrm)
    cp_pts = (2 * (E @ P.ravel()) + fn + speed2 - (vel**2).sum(axis=1)) / speed2
    n = s.body.n
    fr_pts = (np.arange(n) + 0.5) / n
    out["jump"] = np.interp(np.mod(fractions, 1.0), np.r_[fr_pts - 1, fr_pts, fr_pts + 1], np.tile(cp_pts, 3))
    return out


def filtered_normal_jump(s: Solver, normals: np.ndarray) -> np.ndarray:
    """f_n = F·n/ds of the surface forcing (force on the fluid), filtered as Goza et al. (2016):
    f̃ = (E Eᵀ f)/(E Eᵀ 1) component by component on the pose's patch."""
    pts, _, kin = s.body_state(s.t)
    cp = s.current_step.schur_at(kin[0], pts).current.cp
    F, one = s.force_points, np.ones(s.body.n)
    fx = cp.Eu @ (cp.EuT @ F[:, 0]) / (cp.Eu @ (cp.EuT @ one))
    fy = cp.Ev @ (cp.EvT @ F[:, 1]) / (cp.Ev @ (cp.EvT @ one))
    return (fx * normals[:, 0] + fy * normals[:, 1]) / (s.body.perimeter / s.body.n)


def traction_errors(s: Solver, n_points: int | None = None) -> dict[str, float]:
    """|pressure + shear − forcing force| / |forcing force| for each probe rule (the shear ω_w
    extrapolated with the same rule's weights), at ``n_points`` (4N) surface points."""
    g, n = s.grid, n_points or 4 * s.body.n
    fr = (np.arange(n) + 0.5) / n
    ds = s.body.perimeter / n
    cps = wall_cp(s, fr)
    p0, n0 = s.body.at_arc(fr)
    alpha, alpha_dot, _ = s.motion.kinematics(s.t)
    R = rotation(-alpha)
    normals, base = n0 @ R.T, (p0 - s.pivot) @ R.T + s.pivot
    tangent = np.stack([-normals[:, 1], normals[:, 0]], axis=1)
    speed2 = float(s.U @ s.U) or 1.0
    F = s.body_force()
    w = {}
    for d in sorted({d for ds_, _ in PROBE_RULES.values() for d in ds_}):
        q = base + d * g.h * normals
        w[d] = map_coordinates(s.omega, ((q[:, 0] - g.x0) / g.h, (q[:, 1] - g.y0) / g.h), order=1)
    out = {}
    for name, cp in cps.items():
        ds_, ws = PROBE_RULES.get(name, PROBE_RULES["lin23"])
        omega_wall = sum(wt * w[d] for d, wt in zip(ds_, ws, strict=True))
        fp = -(0.5 * speed2 * cp[:, None] * normals).sum(axis=0) * ds
        fv = (s.nu * (omega_wall + 2.0 * alpha_dot)[:, None] * tangent).sum(axis=0) * ds
        out[name] = float(np.linalg.norm(fp + fv - F) / np.linalg.norm(F))
    return out


# -- cases ----------------------------------------------------------------------------------
def steady_config(dx: float, alpha_deg: float) -> SolverConfig:
    return SolverConfig(dx=dx, motion=MotionConfig(kind="fixed", alpha0=math.radians(alpha_deg)), t_final=1.0,
                        wake=STUDY_WAKE, store_interval=None)


def steady_solver(dx: float, alpha_deg: float, relax: float = FINE_RELAX) -> Solver:
    """A solver in the steady state at α (see the module docstring for Δx < 0.02)."""
    cfg = steady_config(dx, alpha_deg)
    if dx >= 0.02 - 1e-12:
        s = Solver(cfg)
        s.set_state(*steady_state(cfg))
        return s
    coarse = steady_solver(2 * dx, alpha_deg)
    s = Solver(cfg)
    gc, gf = coarse.grid, s.grid
    X, Y = np.meshgrid(gf.xn, gf.yn, indexing="ij")
    s.set_state(map_coordinates(coarse.omega, ((X - gc.x0) / gc.h, (Y - gc.y0) / gc.h), order=1))
    s.advance(relax)
    return s


def fine_start(cfg: SolverConfig) -> Solver:
    """A solver of ``cfg`` in its steady start (grid-sequenced below Δx = 0.02)."""
    s = Solver(cfg)
    if cfg.dx >= 0.02 - 1e-12:
        return start_state(s)
    st = steady_solver(cfg.dx, math.degrees(cfg.motion.alpha0))
    s.set_state(st.omega, st.force_points)
    return s


#: Arc fractions of the recorded surface profiles (``record(profile=True)``).
PROFILE = (np.arange(1024) + 0.5) / 1024


def record(s: Solver, times: np.ndarray, fractions: np.ndarray, forces: bool = True, profile: bool = False) -> dict:
    out: dict = {"t": [], "cl": [], "cd": [], "sensors": [], "cp": {}, "err": {}, "profile": {}}
    for t in times:
        s.advance(float(t))
        out["t"].append(s.t)
        cl, cd = s.coefficients()
        out["cl"].append(cl)
        out["cd"].append(cd)
        out["sensors"].append(s.surface_pressure().tolist())  # the solver's sensor Cp (the dataset's)
        for k, v in wall_cp(s, fractions).items():
            out["cp"].setdefault(k, []).append(v.tolist())
        if profile:
            for k, v in wall_cp(s, PROFILE).items():
                if k in ("lin23", "lin34"):
                    out["profile"].setdefault(k, []).append(np.round(v, 5).tolist())
        if forces:
            for k, v in traction_errors(s).items():
                out["err"].setdefault(k, []).append(v)
    return out


def case_run(case: str, dx: float, fractions: np.ndarray, forces: bool = True, profile: bool = False) -> dict:
    t0 = time.perf_counter()
    if case.startswith("steady"):
        s = steady_solver(dx, float(case[len("steady"):]))
        out = record(s, np.array([s.t]), fractions, forces, profile)
    elif case == "fig4":
        s = fine_start(FIG4(dx=dx, dt=STUDY_DT, t_final=FIG4_WINDOW[1], wake=STUDY_WAKE))
        out = record(s, np.arange(FIG4_WINDOW[0], FIG4_WINDOW[1] + 1e-9, 0.024), fractions, forces, profile)
    elif case == "pitch-gust":
        s = fine_start(PITCH_GUST.replace(dx=dx))
        out = record(s, np.arange(PITCH_GUST_WINDOW[0], PITCH_GUST_WINDOW[1] + 1e-9, 0.05), fractions, forces,
                     profile)
    else:
        raise ValueError(f"unknown case {case!r}")
    out.update(case=case, dx=dx, dt=s.dt, wall_s=time.perf_counter() - t0)
    return out


def observed_orders(coarse: np.ndarray, mid: np.ndarray, fine: np.ndarray) -> np.ndarray:
    """Per sensor (last axis): log2(‖c_coarse − c_mid‖ / ‖c_mid − c_fine‖), norms over time."""
    e1 = np.sqrt(np.mean((coarse - mid) ** 2, axis=0))
    e2 = np.sqrt(np.mean((mid - fine) ** 2, axis=0))
    return np.log2(e1 / e2)


def reference(runs_by_case: dict[str, list[dict]]) -> dict:
    """The stored reference of the sensor grid study (tests/fixtures/wall_pressure_dx001.json):
    per case the instants and the sensor Cp on Δx = 0.01, and the Δx = 0.04 and 0.02 values of the
    same study (a run that no longer reproduces them means the solver changed: regenerate).
    The runs' solver sensor Cp ("sensors"), or for runs made before it was recorded their "lin23"
    rule (the same rule, 2Δx/3Δx probes extrapolated linearly: bit-identical where both are)."""
    import subprocess

    from solver_fmu.bodies import PAPER_SENSORS

    def cp(r: dict) -> list:
        values = r.get("sensors") or r["cp"]["lin23"]
        return [[float(f"{x:.7g}") for x in row] for row in values]

    cases = {}
    for case, runs in runs_by_case.items():
        by_dx = {round(r["dx"], 6): r for r in runs}
        fine = by_dx[0.01]
        cases[case] = {"t": [round(t, 9) for t in fine["t"]], "sensors": cp(fine),
                       "coarse": {str(dx): cp(by_dx[dx]) for dx in (0.04, 0.02)}}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    return {"dx": 0.01, "dt_fig4": STUDY_DT, "fine_relax": FINE_RELAX, "sensor_fractions": list(PAPER_SENSORS),
            "command": "python -m bench.wall_pressure reference --out tests/fixtures/wall_pressure_dx001.json",
            "commit": commit, "cases": cases}


def main(argv: list[str] | None = None) -> int:
    from solver_fmu.bodies import PAPER_SENSORS

    ap = argparse.ArgumentParser(prog="python -m bench.wall_pressure", description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=["force", "sensors", "reference"])
    ap.add_argument("--case", default="pitch-gust")
    ap.add_argument("--dx", type=float, nargs="+", default=[0.02])
    ap.add_argument("--out")
    ap.add_argument("--profile", action="store_true", help="also record Cp at 1024 arc fractions (PROFILE)")
    ap.add_argument("--from-runs", nargs="+", default=None,
                    help="reference: build it from saved grid-study runs (JSON of `force|sensors --out`)")
    a = ap.parse_args(argv)
    fr = np.asarray(PAPER_SENSORS)
    if a.what == "reference":
        if a.from_runs:
            by_case: dict[str, list[dict]] = {}
            for path in a.from_runs:
                with open(path) as f:
                    for r in json.load(f):
                        by_case.setdefault(r["case"], []).append(r)
        else:
            by_case = {c: [case_run(c, dx, fr, forces=False) for dx in (0.04, 0.02, 0.01)]
                       for c in ("steady0", "steady10", "fig4")}
        ref = reference(by_case)
        from solver_fmu.files import atomic_path

        with atomic_path(a.out) as tmp, open(tmp, "w") as f:
            json.dump(ref, f, separators=(",", ":"))
        return 0
    runs = []
    for dx in a.dx:
        r = case_run(a.case, dx, fr, forces=a.what == "force", profile=a.profile)
        runs.append(r)
        if a.what == "force":
            for k, e in r["err"].items():
                e = np.asarray(e)
                print(f"{a.case} Δx {dx}: rule {k}: max error {e.max():.4f} at t = {r['t'][int(e.argmax())]:.3f}, "
                      f"mean {e.mean():.4f}")
        print(f"  ({r['wall_s']:.0f} s, Δt {r['dt']:.5g})", flush=True)
    if len(runs) == 3:
        for k in runs[0]["cp"]:
            c = [np.asarray(r["cp"][k]) for r in runs]
            print(f"rule {k}: orders", np.round(observed_orders(*c), 2), "sensor 6 (LE) first instant",
                  [round(float(x[0, 5]), 4) for x in c])
    if a.out:
        with open(a.out, "w") as f:
            json.dump(runs, f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
