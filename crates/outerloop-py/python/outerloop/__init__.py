"""outerloop: sensor-based control of position-controlled industrial robots (Lange & Hirzinger).

The Rust library behind the ``outerloop`` command, from Python. SI units throughout (m, rad, s,
N; time stamps in integer nanoseconds). Scenarios are dicts with the structure of the TOML
files (``default_scenario()`` is the built-in Fig. 5 cell), or paths to such files.

    >>> import outerloop
    >>> results = outerloop.run()                 # the built-in Fig. 5 experiment
    >>> results["eq6+eq19+ff"].rms_error_m        # the same number as summary.json

Every error of the library raises ``OuterloopError`` (a ``ValueError``) with the message the
command would print: the file, the field and the value.
"""

from __future__ import annotations

import json as _json
import os as _os
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as _np

from . import _native
from ._native import (
    ROBOT_NAMES,
    OuterloopError,
    Robot,
    Sample,
    SensorSender,
    __version__,
)

__all__ = [
    "ROBOT_NAMES",
    "Law",
    "LawResult",
    "OuterloopError",
    "Robot",
    "Sample",
    "SensorSender",
    "certify",
    "check_scenario",
    "default_scenario",
    "excite",
    "fit_predictor",
    "identify",
    "load_scenario",
    "plot_log",
    "run",
    "sweep",
]

Scenario = Union[None, str, "_os.PathLike[str]", Mapping[str, Any]]


def _plain(v: Any) -> Any:
    """numpy scalars and arrays, and paths, as JSON values."""
    if isinstance(v, _np.generic):
        return v.item()
    if isinstance(v, _np.ndarray):
        return v.tolist()
    if isinstance(v, _os.PathLike):
        return _os.fspath(v)
    raise TypeError(f"{v!r} ({type(v).__name__}) has no TOML form")


def _dumps(v: Any) -> str:
    try:
        return _json.dumps(v, default=_plain, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise OuterloopError(f"scenario: {e}") from None


def _source(scenario: Scenario) -> Tuple[Optional[str], Optional[str]]:
    """(path, json) for the native functions."""
    if scenario is None:
        return None, None
    if isinstance(scenario, (str, _os.PathLike)):
        return _os.fspath(scenario), None
    if isinstance(scenario, Mapping):
        return None, _dumps(dict(scenario))
    raise TypeError(
        f"scenario: expected None, a path or a dict, got {type(scenario).__name__}"
    )


class LawResult(dict):
    """One law's run: a dict with the law's summary (the keys of ``summary.json``, e.g.
    ``rms_error_m``, ``verdict``), its log as numpy arrays (the columns of ``log.csv``,
    e.g. ``t_s``, ``error_m``, ``q_command_a1_rad``, plus ``q_command``/``q_actual`` as n×6
    and ``x_desired``/``x_actual`` as n×3), ``summary``, ``series`` (the arrays alone) and
    ``samples`` (the sensor samples the law was given: ``sensor``, ``capture_ns``,
    ``arrival_ns``, ``kind``, ``values`` n×6). Keys read as attributes too:
    ``r.rms_error_m``, ``r.t_s``."""

    def __getattr__(self, key: str) -> Any:
        try:
            return self[key]
        except KeyError:
            raise AttributeError(key) from None

    def __repr__(self) -> str:
        s = self["summary"]
        rms = s["rms_error_task"]
        shown = "no rms" if rms is None else f"rms {rms:.6g} {s['task_unit']}"
        return f"LawResult({s['law']!r}: {shown}, {s['verdict']}, {len(self['t_s'])} cycles)"


def _result(raw: Dict[str, Any]) -> LawResult:
    r = LawResult()
    r.update(raw["series"])
    r.update(raw["summary"])
    r["summary"] = raw["summary"]
    r["series"] = raw["series"]
    r["samples"] = raw["samples"]
    return r


def _results(raw: List[Dict[str, Any]]) -> Dict[str, LawResult]:
    return {x["summary"]["law"]: _result(x) for x in raw}


def default_scenario() -> Dict[str, Any]:
    """The built-in Fig. 5 cable scenario (what ``outerloop run`` runs without a file), as a
    dict with the TOML's structure."""
    return _native.scenario_dict(None)


def load_scenario(path: Union[str, "_os.PathLike[str]"]) -> Dict[str, Any]:
    """A scenario file's TOML document as a dict (relative paths in it stay relative: run the
    file itself, or make them absolute, to keep their meaning)."""
    return _native.scenario_dict(_os.fspath(path))


def check_scenario(scenario: Scenario = None) -> List[str]:
    """Validates every field of a scenario as ``run`` would (raising ``OuterloopError``) and
    returns the names of its laws."""
    return _native.check_scenario(*_source(scenario))


def run(
    scenario: Scenario = None,
    *,
    laws: Optional[Sequence[str]] = None,
    out: Union[None, str, "_os.PathLike[str]"] = None,
    plots: bool = True,
) -> Dict[str, LawResult]:
    """Runs a scenario's laws (all, or those named in ``laws``) in the simulator, in parallel
    and without the GIL; a dict from law name to ``LawResult``. With ``out``, the command's
    files are written there as well (log.csv, samples.csv, summary.json, scenario.toml, and
    with ``plots`` errors.png and errors.svg)."""
    path, js = _source(scenario)
    raw = _native.run(
        path,
        js,
        list(laws) if laws is not None else None,
        _os.fspath(out) if out is not None else None,
        plots,
    )
    return _results(raw)


def sweep(
    scenario: Scenario,
    field: str,
    values: Iterable[Any],
    *,
    laws: Optional[Sequence[str]] = None,
) -> List[Tuple[Any, Dict[str, LawResult]]]:
    """Runs the scenario once per value of ``field`` (a dotted path as ``outerloop sweep
    --param`` takes it: ``law.2.kappa``, ``sensor.0.delay_ms``), the points in parallel without
    the GIL; a list of ``(value, {law: LawResult})``."""
    values = list(values)
    path, js = _source(scenario)
    raw = _native.sweep(
        field,
        [_dumps(v) for v in values],
        path,
        js,
        list(laws) if laws is not None else None,
    )
    return [(v, _results(r)) for v, r in zip(values, raw)]


def certify(scenario: Scenario = None) -> Dict[str, Dict[str, Any]]:
    """Each law's stability certificate on the scenario's plant (or, for a drive config's path,
    its law on the loop model it drives with), as ``outerloop certify --json`` gives it: a dict
    from law name to ``{stable, spectral_radius, kappa_min, kappa_max, delay_margin_ms,
    dead_time_cycles, lag_factor, switched_loop_gain, switched_worst_candidate, note}``."""
    rows = _native.certify(*_source(scenario))
    return {r["law"]: r for r in rows}


def excite(
    out: Union[str, "_os.PathLike[str]"],
    scenario: Union[None, str, "_os.PathLike[str]", Mapping[str, Any]] = None,
    *,
    duration_s: float = 60.0,
    torque_nm: float = 0.0,
) -> str:
    """The identification motion on the scenario's simulated plant (``outerloop excite``),
    written to ``out/log.csv``; returns that path (for ``identify``)."""
    return _os.fspath(_native.excite(_os.fspath(out), *_source(scenario), duration_s, torque_nm))


def identify(
    log: Union[str, "_os.PathLike[str]"],
    *,
    law: Optional[str] = None,
    max_n_d: int = 20,
    ridge: float = 1e-9,
    out: Union[None, str, "_os.PathLike[str]"] = None,
) -> Dict[str, Any]:
    """Identifies the robot's position loop from a log (``outerloop identify``): the
    feedforward gains of eq. 15 and the observer model, as the parameter file holds them (its
    TOML under ``toml``), with ``rows``, ``cycle_s`` and ``note``. With ``out`` the file is
    written too."""
    return _native.identify(
        _os.fspath(log), law, max_n_d, ridge, _os.fspath(out) if out is not None else None
    )


def fit_predictor(
    run_dir: Union[str, "_os.PathLike[str]"],
    *,
    scenario: Union[None, str, "_os.PathLike[str]"] = None,
    law: Optional[str] = None,
    n_p: int = 10,
    n_d: int = 20,
    latency_cycles: Optional[int] = None,
    ridge: float = 1e-6,
    out: Union[None, str, "_os.PathLike[str]"] = None,
) -> Dict[str, Any]:
    """Fits eq. 19's extrapolation coefficients from a run's log.csv and samples.csv
    (``outerloop fit-predictor``); the predictor file's contents (its TOML under ``toml``),
    with ``observations``, ``cycles`` and ``latency_cycles``. With ``out`` the file is
    written too (use it with ``predictor_file = "…"``)."""
    return _native.fit_predictor(
        _os.fspath(run_dir),
        _os.fspath(scenario) if scenario is not None else None,
        law,
        n_p,
        n_d,
        latency_cycles,
        ridge,
        _os.fspath(out) if out is not None else None,
    )


def plot_log(
    log: Union[str, "_os.PathLike[str]"],
    out: Union[None, str, "_os.PathLike[str]"] = None,
    *,
    radial: bool = False,
) -> None:
    """The command's plots (errors.png, errors.svg) of a ``log.csv`` (``outerloop plot``),
    into ``out`` (default: the log's folder)."""
    log = _os.fspath(log)
    if out is None:
        out = _os.path.dirname(log) or "."
    _native.plot_log(log, _os.fspath(out), radial)


class Law:
    """A control law of a scenario, built as ``outerloop run`` builds it, stepped from your own
    loop with the same allocation-free core the simulator and ``drive`` use.

    ``law`` is the index or the name of one of the scenario's ``[[law]]`` entries, or a dict
    with the fields of a ``[[law]]`` table (e.g. ``{"kind": "desired", "predictor":
    "adaptive", "feedforward": true}``).

        law = outerloop.Law(law="eq6")
        q_c = law.step(q_actual, t_ns, [outerloop.Sample.position(s, capture_ns)])
    """

    def __init__(self, scenario: Scenario = None, law: Union[int, str, Mapping[str, Any]] = 0):
        path, js = _source(scenario)
        if isinstance(law, Mapping):
            inner = _native.Law(path, js, spec=_dumps(dict(law)))
        elif isinstance(law, str):
            inner = _native.Law(path, js, name=law)
        else:
            inner = _native.Law(path, js, index=int(law))
        self._bind(inner)

    @classmethod
    def from_drive(cls, config: Union[str, "_os.PathLike[str]"]) -> "Law":
        """The law of a drive config, built as ``outerloop drive`` builds it: from the files
        the config names (identified feedforward, fitted predictor), in the robot's world (with
        ``simulated_artifacts = true``, learned on the simulated cell). Not certified here:
        ``certify(config)`` says whether ``drive`` would run it."""
        law = cls.__new__(cls)
        law._bind(_native.Law(drive=_os.fspath(config)))
        return law

    def _bind(self, inner: Any) -> None:
        self._law = inner
        # The native methods themselves, so a cycle costs one call into Rust.
        self.step = inner.step
        self.reset = inner.reset

    @property
    def name(self) -> str:
        """The law's name."""
        return self._law.name

    @property
    def cycle_ns(self) -> int:
        """The scenario's control cycle, ns."""
        return self._law.cycle_ns

    @property
    def start_joints(self) -> _np.ndarray:
        """The scenario's start joints, rad."""
        return self._law.start_joints

    @property
    def spec(self) -> Dict[str, Any]:
        """The law's spec with every default filled in."""
        return self._law.spec

    @property
    def x_desired(self) -> _np.ndarray:
        """The desired flange pose of the last cycle, 4×4 (m)."""
        return self._law.x_desired

    @property
    def holding(self) -> bool:
        """Whether the last cycle ran without usable sensor data."""
        return self._law.holding

    @property
    def cycles(self) -> int:
        """Cycles stepped since the start."""
        return self._law.cycles

    def __repr__(self) -> str:
        return f"Law({self.name!r})"
