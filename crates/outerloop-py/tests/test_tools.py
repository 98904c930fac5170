"""Certificates, identification and fitting: the command's results, as Python objects."""

import json
import math

import numpy as np
import pytest

import outerloop
from conftest import EXPERIMENTS


def test_certify_is_the_commands_certify_and_can_say_no(cli_json):
    mine = outerloop.certify()
    theirs = cli_json("certify", EXPERIMENTS / "fig5_cable.toml", "--json")
    assert list(mine) == [r["law"] for r in theirs]
    for r in theirs:
        assert mine[r["law"]] == json.loads(json.dumps(r))
    # Fig. 6's cell: eq. 16 at k_Δ = 7 is not certified, the observer-free basic laws are.
    fig6 = outerloop.certify(EXPERIMENTS / "fig6_kdelta.toml")
    verdicts = {k: v["stable"] for k, v in fig6.items()}
    assert any(verdicts.values()) and not all(verdicts.values()), verdicts
    assert fig6 == {
        r["law"]: r for r in cli_json("certify", EXPERIMENTS / "fig6_kdelta.toml", "--json")
    }
    # A dict certifies as its file.
    sc = outerloop.default_scenario()
    assert outerloop.certify(sc) == mine
    # κ̂ beyond the certified range is refused, inside it kept (the sweep test runs 3.5 and
    # finds it unstable in simulation as well).
    eq6 = sc["law"][2]
    assert mine["eq6"]["kappa_max"] < 3.5
    sc["law"] = [dict(eq6, kappa=3.5)]
    assert not outerloop.certify(sc)["eq6"]["stable"]
    sc["law"] = [dict(eq6, kappa=2.5)]
    assert outerloop.certify(sc)["eq6"]["stable"]


def test_identify_on_an_excitation_is_the_commands(tmp_path, cli):
    log = outerloop.excite(tmp_path / "ex", duration_s=20.0)
    assert log.endswith("log.csv")
    p = outerloop.identify(log, out=tmp_path / "params.toml")
    cli("identify", log, "--out", tmp_path / "cli_params.toml")
    tomllib = pytest.importorskip("tomllib")  # Python ≥ 3.11
    theirs = tomllib.loads((tmp_path / "cli_params.toml").read_text())
    written = tomllib.loads((tmp_path / "params.toml").read_text())
    for d in (p, written):
        for key in theirs:
            if key == "provenance":
                continue
            assert d[key] == theirs[key], key
    assert p["rows"] == math.ceil(20.0 / 0.012)  # every cycle of the excitation
    assert p["cycle_s"] == pytest.approx(0.012)
    # The simulated KRC1 is 1 dead cycle + 24 ms + 44 ms of lags (80 ms in all); its
    # first-order model (measured: 2 cycles + 56 ms) keeps that total to within a cycle.
    o = p["observer"]
    total_ms = o["dead_time_cycles"] * 12.0 + o["time_constant_ms"]
    assert abs(total_ms - 80.0) < 12.0, o
    with pytest.raises(ValueError, match="max-n-d 0"):
        outerloop.identify(log, max_n_d=0)
    with pytest.raises(ValueError, match="nothing.csv"):
        outerloop.identify(tmp_path / "nothing.csv")


def test_fit_predictor_on_a_run_is_the_commands(tmp_path, cli):
    run_dir = tmp_path / "run"
    sc = outerloop.default_scenario()
    sc["duration_s"] = 10.0
    sc["law"] = [l for l in sc["law"] if l["name"] == "eq6"]
    outerloop.run(sc, out=run_dir, plots=False)
    f = outerloop.fit_predictor(run_dir, out=tmp_path / "p.toml")
    cli("fit-predictor", run_dir, "--out", tmp_path / "cli_p.toml")
    tomllib = pytest.importorskip("tomllib")  # Python ≥ 3.11
    theirs = tomllib.loads((tmp_path / "cli_p.toml").read_text())
    for key in theirs:
        if key != "provenance":
            assert f[key] == theirs[key], key
    assert f["observations"] > 100
    k = np.array(f["k"])
    assert k.shape[0] == 21 and np.isfinite(k).all()  # horizons 0..=n_d
    # The fitted file drives a law.
    sc2 = outerloop.default_scenario()
    sc2["law"] = [
        {"kind": "desired", "name": "fitted", "predictor": "extrapolate",
         "predictor_file": str(tmp_path / "p.toml")}
    ]
    assert outerloop.run(sc2)["fitted"].verdict == "stable"
    with pytest.raises(ValueError, match="--n-p 0"):
        outerloop.fit_predictor(run_dir, n_p=0)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="log.csv"):
        outerloop.fit_predictor(empty)


def test_plot_log_writes_the_commands_plots(tmp_path):
    outerloop.run(laws=["eq6"], out=tmp_path / "r", plots=False)
    for f in ("errors.png", "errors.svg"):
        assert not (tmp_path / "r" / f).exists()
    outerloop.plot_log(tmp_path / "r" / "log.csv", radial=True)
    for f in ("errors.png", "errors.svg"):
        assert (tmp_path / "r" / f).stat().st_size > 1000
