"""Running a case end to end: simulate → file (NetCDF4/HDF5) → load; blow-up handling; the CLI and its
checks of bad input before any work."""

import warnings

import h5py
import numpy as np
import pytest
import xarray as xr

from orchestration.cli import main
from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
from solver_fmu.errors import BlowUpError, RestartFileError
from solver_fmu.io import load_result, save_result
from solver_fmu.run import simulate
from solver_fmu.schema import DATA, VARIABLES

TINY = SolverConfig(dx=0.04, domain=(-1.0, 2.0, -0.8, 0.8), crop=(-0.6, 1.8, -0.6, 0.6), t_final=0.12, dt=0.01,
                    motion=MotionConfig(kind="ramp", K=1.0, t_ramp=0.05), start="steady", precursor_time=0.2,
                    max_snapshots=4)


@pytest.fixture(scope="module")
def tiny_result():
    return simulate(TINY)


def test_simulate_records_the_requested_snapshots(tiny_result):
    r = tiny_result
    assert len(r.t) == 4 and r.t[0] == 0.0
    assert np.allclose(np.diff(r.t), 3 * r.dt_solver)
    assert r.vorticity.shape == (4, 30, 60) and r.vorticity.dtype == np.float32
    assert r.cp.shape == (4, 11) and np.isfinite(r.cp).all()
    assert r.alpha[-1] > r.alpha[0]  # the ramp has started


@pytest.mark.parametrize("suffix", [".h5", ".nc"])
def test_result_files_round_trip_with_units_and_config(tiny_result, tmp_path, suffix):
    path = save_result(tiny_result, tmp_path / f"case{suffix}")
    back = load_result(path)
    assert back.config == tiny_result.config
    for name, var in (("t", "time"), ("cl", "cl"), ("cd", "cd"), ("cp", "cp"), ("alpha", "alpha"),
                      ("alpha_dot", "alpha_dot"), ("vorticity", "vorticity"), ("crop_x", "x"), ("crop_y", "y"),
                      ("sensor_fractions", "sensor_fraction")):
        want = np.asarray(getattr(tiny_result, name)).astype(VARIABLES[var].dtype)  # the schema's dtype
        assert np.array_equal(getattr(back, name), want), name
    assert (back.dt_solver, back.dt_store) == (tiny_result.dt_solver, tiny_result.dt_store)
    assert not list(tmp_path.glob(".*tmp*"))  # nothing half-written left behind


@pytest.mark.parametrize("suffix", [".h5", ".nc"])
def test_result_files_open_in_xarray_and_h5py_with_the_schema(tiny_result, tmp_path, suffix):
    path = save_result(tiny_result, tmp_path / f"case{suffix}")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with xr.open_dataset(path) as ds:  # no engine named: xarray finds h5netcdf by itself
            for v in DATA:
                assert ds[v.name].dims == v.dims and ds[v.name].attrs["units"] == v.units, v.name
                assert ds[v.name].dtype == v.dtype
            assert {"time", "x", "y", "sensor", "sensor_fraction", "outline_x", "outline_y"} <= set(ds.coords)
            assert ds.time.attrs["units"] == "c/U" and ds.attrs["Conventions"].startswith("CF-")
            np.testing.assert_array_equal(ds.x, tiny_result.crop_x)
    with h5py.File(path) as f:
        assert [list(d.keys()) for d in f["vorticity"].dims] == [["time"], ["y"], ["x"]]  # dimension scales
        assert f["vorticity"].chunks == (1, 30, 60) and f["vorticity"].compression == "gzip"
        assert f["vorticity"].shuffle


def test_corrupt_result_file_gives_a_named_error(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not an hdf5 file")
    with pytest.raises(RestartFileError, match="not a readable LatentGust result"):
        load_result(bad)


def test_a_result_file_of_the_old_layout_gives_a_named_error(tmp_path):
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:  # the pre-schema writer: plain datasets, no schema attribute
        f.create_dataset("t", data=np.zeros(3))
    with pytest.raises(RestartFileError, match="no schema attribute .*expected schema 'latentgust-result'") as info:
        load_result(old)
    assert "None" not in str(info.value), str(info.value)  # "schema None" before


def test_blow_up_stops_with_time_and_place():
    cfg = TINY.replace(dt=0.02, gust=GustConfig(Dy=2.0, sigma_x=0.1, sigma_y=0.1, x0=-0.5, t0=0.05),
                       t_final=0.3, start="rest", max_snapshots=None)
    with pytest.raises(BlowUpError) as info:
        simulate(cfg)
    assert "at t =" in str(info.value) and "(x, y)" in str(info.value)


def test_cli_failure_leaves_no_output_file(tmp_path, capsys):
    out = tmp_path / "never.h5"
    code = main(["simulate", "--dx", "0.04", "--domain", "-1", "2", "-0.8", "0.8", "--crop", "-0.6", "1.8", "-0.6",
                 "0.6", "--t-final", "0.3",
                 "--start", "rest", "--dt", "0.02", "--gust", "--Dy", "2", "--sigma", "0.1", "--x0", "-0.5",
                 "--t0", "0.05", "--out", str(out), "--quiet"])
    assert code == 2
    assert "CFL" in capsys.readouterr().err
    assert not out.exists()


def test_cli_rejects_out_of_range_parameters_by_name(capsys):
    assert main(["simulate", "--re", "-5", "--quiet"]) == 2
    assert "--re" in capsys.readouterr().err


def test_cli_body_options_reach_the_config():
    from orchestration.cli import build_config, make_parser

    args = make_parser().parse_args(["simulate", "--body", "circle", "--body-spacing", "1.0", "--delta", "peskin4"])
    body = build_config(args).body
    assert (body.kind, body.spacing_factor, body.delta) == ("circle", 1.0, "peskin4")


# -- bad input: named one-line errors before any work -------------------------------------------
def _fails_before_work(argv, monkeypatch, capsys):
    import solver_fmu.run

    def no_run(*a, **k):
        raise AssertionError("simulate was called before the bad input was caught")

    monkeypatch.setattr(solver_fmu.run, "simulate", no_run)
    code = main(["simulate", "--quiet", *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_cli_rejects_an_unknown_output_suffix_before_any_work(tmp_path, monkeypatch, capsys):
    err = _fails_before_work(["--out", str(tmp_path / "results" / "x.txt")], monkeypatch, capsys)
    assert "x.txt" in err and "'.txt'" in err and ".h5" in err
    assert not (tmp_path / "results").exists()  # nothing created


def test_cli_rejects_an_output_folder_that_cannot_be_made(tmp_path, monkeypatch, capsys):
    err = _fails_before_work(["--out", "/no/such/dir/x.h5"], monkeypatch, capsys)
    assert "/no/such" in err and "does not exist" in err
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    err = _fails_before_work(["--out", str(blocker / "x.h5")], monkeypatch, capsys)
    assert "is not a folder" in err


def test_cli_rejects_a_bad_plot_path_before_any_work(tmp_path, monkeypatch, capsys):
    err = _fails_before_work(["--out", str(tmp_path / "x.h5"), "--plot", str(tmp_path / "x.h5")], monkeypatch,
                             capsys)
    assert "'.h5'" in err and ".png" in err


def test_cli_names_a_missing_alpha_table(tmp_path, monkeypatch, capsys):
    err = _fails_before_work(["--motion", "table", "--alpha-table", str(tmp_path / "missing.csv")], monkeypatch,
                             capsys)
    assert "--alpha-table" in err and "missing.csv" in err and "existing file" in err
    bad = tmp_path / "bad.csv"
    bad.write_text("0, 0, 1\n1, 5, 2\n")
    err = _fails_before_work(["--motion", "table", "--alpha-table", str(bad)], monkeypatch, capsys)
    assert "3 columns" in err


def test_cli_named_cases_come_from_the_one_table():
    from orchestration.cli import build_config, make_parser
    from solver_fmu.cases import CASES, FIG4

    for name, case in CASES.items():
        assert build_config(make_parser().parse_args(["simulate", "--case", name])) == case()
    cfg = build_config(make_parser().parse_args(["simulate", "--case", "fig4", "--K", "0.5", "--Dy", "1.0"]))
    assert cfg.motion.K == 0.5 and cfg.gust.Dy == 1.0 and cfg.gust.sigma_x == FIG4.gust.sigma_x
    assert build_config(make_parser().parse_args(["simulate", "--case", "fig4", "--no-gust"])).gust is None
    every = build_config(make_parser().parse_args(["simulate", "--case", "fig4", "--store-every", "5"]))
    assert (every.store_every, every.store_interval) == (5, None) and FIG4().store_interval == 0.024


def test_cli_wake_option_picks_the_preset():
    from orchestration.cli import build_config, make_parser
    from solver_fmu.config import DOMAIN_PRESETS

    def cfg(*extra):
        return build_config(make_parser().parse_args(["simulate", "--case", "fig4", *extra]))

    assert cfg().wake == DOMAIN_PRESETS["buffer"].wake is not None  # the default: the buffer
    assert cfg("--wake", "drop").wake is None  # the paper's rule (the value None must not read as "not given")
    assert cfg("--wake", "buffer").wake == DOMAIN_PRESETS["buffer"].wake
