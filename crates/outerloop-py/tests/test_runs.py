"""Scenarios as dicts, runs equal to the command's, sweeps, and bad fields named."""

import csv
import json
import sys

import numpy as np
import pytest

import outerloop
from conftest import EXPERIMENTS


@pytest.fixture(scope="module")
def default_run():
    return outerloop.run()


def test_the_default_scenario_is_the_builtin_toml():
    sc = outerloop.default_scenario()
    if sys.version_info >= (3, 11):
        import tomllib

        assert sc == tomllib.loads(outerloop._native.default_scenario_toml())
    assert sc["robot"] == "kr6-2"
    assert sc["plant"]["cycle_ms"] == 12.0
    assert [l["name"] for l in sc["law"]] == outerloop.check_scenario(None)
    # A file's document is the file's.
    assert outerloop.load_scenario(EXPERIMENTS / "fig5_cable.toml")["law"]


def test_a_run_is_the_commands_run(default_run, cli, tmp_path):
    cli("run", "--out", tmp_path / "cli", "--no-plot")
    summary = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert [s["law"] for s in summary] == list(default_run)
    for s in summary:
        r = default_run[s["law"]]
        assert r["summary"] == s
        assert r.rms_error_m == s["rms_error_m"]
    # The series are the log's columns (to the log's printed precision).
    rows = list(csv.DictReader(open(tmp_path / "cli" / "log.csv")))
    header = rows[0].keys()
    for name, r in default_run.items():
        mine = [x for x in rows if x["law"] == name]
        assert len(mine) == len(r.t_s) == r.cycles
        for col in header:
            if col == "law":
                continue
            want = np.array([float(x[col]) if x[col] else np.nan for x in mine])
            got = np.asarray(r[col], dtype=float)
            np.testing.assert_allclose(got, want, atol=2e-9, err_msg=f"{name} {col}")
        np.testing.assert_array_equal(r.q_command[:, 0], r["q_command_a1_rad"])
        np.testing.assert_array_equal(r.x_actual[:, 2], r["x_actual_z_m"])


def test_a_dict_runs_as_its_file(default_run, tmp_path):
    sc = outerloop.default_scenario()
    res = outerloop.run(sc, laws=["eq6", "adaptive+ff"], out=tmp_path / "o")
    assert list(res) == ["eq6", "adaptive+ff"]
    for name in res:
        assert res[name]["summary"] == default_run[name]["summary"]
    written = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert [w["rms_error_m"] for w in written] == [res[n].rms_error_m for n in res]
    for f in ["log.csv", "samples.csv", "scenario.toml", "errors.png", "errors.svg"]:
        assert (tmp_path / "o" / f).stat().st_size > 0, f
    # A changed field changes the result (the dict is what runs).
    sc["sensor"][0]["delay_ms"] = 60.0
    slower = outerloop.run(sc, laws=["eq6"])["eq6"]
    assert slower.rms_error_m > 1.2 * default_run["eq6"].rms_error_m


def test_a_sweep_is_each_of_its_runs_and_can_say_unstable():
    sc = outerloop.default_scenario()
    sc["duration_s"] = 12.0
    i = [l["name"] for l in sc["law"]].index("eq6")
    points = outerloop.sweep(sc, f"law.{i}.kappa", [0.5, 1.0, 3.5], laws=["eq6"])
    assert [v for v, _ in points] == [0.5, 1.0, 3.5]
    for v, res in points:
        one = dict(sc, law=[dict(sc["law"][i], kappa=v)])
        assert res["eq6"]["summary"] == outerloop.run(one)["eq6"]["summary"]
    verdicts = [res["eq6"].verdict for _, res in points]
    assert verdicts[1] == "stable"
    assert verdicts[2] != "stable", verdicts
    # A sweep of a file reads the file.
    pts = outerloop.sweep(EXPERIMENTS / "fig5_cable.toml", "duration_s", [4.0, 5.0], laws=["eq6"])
    assert [len(r["eq6"].t_s) for _, r in pts] == [334, 417]


def test_runs_and_sweeps_release_the_gil():
    """While a sweep runs in a thread, Python code in the main thread keeps running."""
    import threading

    sc = outerloop.default_scenario()
    sc["duration_s"] = 20.0
    done = []
    worker = threading.Thread(
        target=lambda: done.append(
            outerloop.sweep(sc, "sensor.0.delay_ms", [10.0, 20.0, 30.0, 40.0], laws=["eq6"])
        )
    )
    ticks = 0
    worker.start()
    while worker.is_alive():
        ticks += 1
    worker.join()
    assert len(done[0]) == 4
    # Held, the main thread would get the GIL only at the sweep's few Python steps.
    assert ticks > 10_000, ticks


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s["plant"].__setitem__("cycle_ms", -1.0), "plant.cycle_ms = -1"),
        (lambda s: s["sensor"][0].__setitem__("delay_msx", 3.0), "delay_msx"),
        (lambda s: s["sensor"][0].__setitem__("delay_ms", "abc"), 'sensor[0].delay_ms = "abc"'),
        (lambda s: s.__setitem__("seed", None), "seed = None"),
        (lambda s: s["law"][2].__setitem__("predictor", "nope"), "law[2].predictor"),
        (lambda s: s.__setitem__("robot", "kr7"), "robot"),
        (lambda s: s.__setitem__("law", []), "no [[law]]"),
        (lambda s: s["metrics"].__setitem__("startup_s", 99.0), "startup_s"),
    ],
)
def test_a_bad_field_is_a_value_error_that_names_it(edit, message):
    sc = outerloop.default_scenario()
    edit(sc)
    with pytest.raises(ValueError) as e:
        outerloop.run(sc)
    assert message in str(e.value)
    assert "line " not in str(e.value)
    assert isinstance(e.value, outerloop.OuterloopError)


def test_bad_calls_are_named(tmp_path):
    with pytest.raises(ValueError, match='no law named "nope"'):
        outerloop.run(laws=["nope"])
    with pytest.raises(ValueError, match="missing.toml"):
        outerloop.run(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("duration_s = [\n")
    with pytest.raises(ValueError, match="bad.toml"):
        outerloop.run(bad)
    with pytest.raises(ValueError, match="index 9 out of range"):
        outerloop.sweep(None, "law.9.kappa", [1.0])
    with pytest.raises(TypeError):
        outerloop.run(42)
    with pytest.raises(ValueError, match="no TOML form"):
        outerloop.run({"duration_s": object()})
