"""Bad input is refused with a named error; the kinematics are the Eldredge ramp."""

import math

import numpy as np
import pytest

from solver_fmu.bodies import PAPER_SENSORS, make_body
from solver_fmu.config import BodyConfig, GustConfig, MotionConfig, SolverConfig
from solver_fmu.errors import ConfigError
from solver_fmu.motion import Motion, pose


@pytest.mark.parametrize(
    ("make", "parameter"),
    [
        (lambda: SolverConfig(reynolds=-100), "reynolds"),
        (lambda: SolverConfig(dx=0.1), "dx"),  # too coarse for the NACA 0012 thickness
        (lambda: SolverConfig(gust=GustConfig(x0=-1.9)), "gust.x0"),
        (lambda: SolverConfig(gust=GustConfig(y0=1.9)), "gust.y0"),
        (lambda: SolverConfig(gust=GustConfig(sigma_x=-0.1)), "gust.sigma_x"),
        (lambda: MotionConfig(kind="table", table_t=(0, 1, 0.5), table_alpha=(0, 0.1, 0.2)), "motion.table_t"),
        (lambda: MotionConfig(K=-1.0), "motion.K"),
        (lambda: MotionConfig(t_ramp=-1.0), "motion.t_ramp"),  # the ramp under way before the run starts
        (lambda: SolverConfig(crop=(-3, 3, -1, 1)), "crop"),
        (lambda: SolverConfig(t_final=float("nan")), "t_final"),
        (lambda: BodyConfig(size=0.0), "body.size"),
    ],
)
def test_bad_parameters_raise_a_named_error(make, parameter):
    with pytest.raises(ConfigError) as info:
        make()
    assert info.value.parameter == parameter
    assert parameter in str(info.value) and "expected" in str(info.value)


def test_config_round_trips_through_dict():
    cfg = SolverConfig(gust=GustConfig(Dy=0.5), motion=MotionConfig(K=0.5))
    assert SolverConfig.from_dict(cfg.to_dict()) == cfg
    assert SolverConfig.from_dict(cfg.to_dict()).digest() == cfg.digest()


def test_eldredge_ramp_limits_rate_and_integral():
    m = Motion(MotionConfig(kind="ramp", K=0.5, t_ramp=1.0))
    dur = (math.pi / 6) / 1.0
    assert m.alpha(0.0) == pytest.approx(0.0, abs=1e-9)
    assert m.alpha(1.0 + dur + 1.5) == pytest.approx(math.pi / 6, abs=1e-9)
    mid = m.kinematics(1.0 + dur / 2)
    assert mid[1] == pytest.approx(1.0 * math.tanh(11.0 * dur / 2), rel=1e-12)  # α̇₀ = 2K, smoothed
    ts = np.linspace(0.5, 2.5, 2001)
    rates = np.array([m.kinematics(t)[1] for t in ts])
    alphas = np.array([m.alpha(t) for t in ts])
    # α̇ and α̈ are the derivatives of α
    assert np.allclose(np.gradient(alphas, ts), rates, atol=2e-4)
    acc = np.array([m.kinematics(t)[2] for t in ts])
    assert np.allclose(np.gradient(rates, ts), acc, atol=5e-3)


def test_nose_up_pitch_moves_the_trailing_edge_down():
    body = make_body(BodyConfig(), 0.02)
    te = np.array([[1.0, 0.0]])
    pts, vel = pose(te, np.array([0.25, 0.0]), math.radians(10), 1.0)
    assert pts[0, 1] < 0 and vel[0, 1] < 0
    assert body.area == pytest.approx(0.0822, rel=0.01)  # NACA 0012: 0.685 t c²


def test_paper_sensors_sit_where_the_text_says():
    body = make_body(BodyConfig(), 0.02)
    pts, normals = body.at_arc(np.array(PAPER_SENSORS))
    assert pts[5] == pytest.approx([0.0, 0.0], abs=1e-3)  # sensor 6 at the leading edge
    assert np.all(pts[:5, 1] > 0) and np.all(pts[6:, 1] < 0)  # 1–5 suction side, 7–11 pressure side
    assert np.all(np.diff(pts[:5, 0]) < 0)  # 1 → 5 runs from near the TE to near the LE
    assert np.allclose(np.hypot(*normals.T), 1.0)
