"""ParameterStore: types, bounds, frozen set, --params FILE load/save."""

from __future__ import annotations

import json

import numpy as np
import pytest

from labdrone.telemetry import ParamError, ParameterStore, ParamSpec, ParamType, specs_from_table


def test_spec_validation_names_and_bounds():
    """Names follow MAVLink param_id rules (≤ 16 chars); defaults must be inside the bounds."""
    ParamSpec("A" * 16, 0.0, 0.0, 1.0)
    for bad in ("A" * 17, "pid_kp", "1ABC", ""):
        with pytest.raises(ParamError, match="1..16 chars"):
            ParamSpec(bad, 0.0, 0.0, 1.0)
    with pytest.raises(ParamError, match="default 3 outside"):
        ParamSpec("X", 3.0, 0.0, 1.0)
    with pytest.raises(ParamError, match="minimum <= maximum"):
        ParamSpec("X", 0.0, 1.0, 0.0)
    with pytest.raises(ParamError, match="INT32 needs a whole number"):
        ParamSpec("N", 0.5, 0, 3, ParamType.INT32)


def test_set_applies_in_bounds_and_keeps_old_value_otherwise(tuning_params):
    """In-bounds REAL32 stored as float32; out of bounds, NaN, fractional INT32 refused with the old value."""
    s = tuning_params
    r = s.set("PID_X_KP", 0.1)
    assert r.accepted and r.value == float(np.float32(0.1)) and s.get("PID_X_KP") == float(np.float32(0.1))
    v = s.version
    for value in (2.5, -0.1, float("nan"), float("inf")):
        r = s.set("PID_X_KP", value)
        assert not r.accepted and r.value == float(np.float32(0.1)), value
    assert s.version == v
    assert s.set("PID_X_KP", 2.0).accepted  # the bound itself is inside
    assert not s.set("SEARCH_STEPS", 3.5).accepted
    assert s.set("SEARCH_STEPS", 36).accepted and s.get("SEARCH_STEPS") == 36.0
    assert not s.set("NOPE", 1.0).accepted


def test_registration_is_closed_once_frozen(tuning_params):
    """The PARAM index is fixed for the session: no registration after freeze, no duplicates."""
    with pytest.raises(ParamError, match="already registered"):
        tuning_params.register(ParamSpec("PID_X_KP", 0.0, 0.0, 1.0))
    tuning_params.freeze()
    with pytest.raises(ParamError, match="frozen"):
        tuning_params.register(ParamSpec("NEW_ONE", 0.0, 0.0, 1.0))
    assert [tuning_params.name_at(i) for i in range(3)] == ["PID_X_KP", "INSP_TIME", "SEARCH_STEPS"]
    assert tuning_params.name_at(3) is None and tuning_params.index("SEARCH_STEPS") == 2


def test_save_load_round_trip_and_all_or_nothing_errors(tuning_params, tmp_path):
    """save -> load restores the values; a file with a bad entry changes nothing and names the entry."""
    tuning_params.set("PID_X_KP", 1.5)
    tuning_params.set("SEARCH_STEPS", 20)
    path = tmp_path / "params.json"
    tuning_params.save(path)
    assert json.loads(path.read_text()) == {"PID_X_KP": 1.5, "INSP_TIME": 10.0, "SEARCH_STEPS": 20}
    fresh = ParameterStore()
    fresh.register_all([tuning_params.spec(n) for n in tuning_params])
    fresh.load(path)
    assert fresh.values() == tuning_params.values()
    path.write_text(json.dumps({"PID_X_KP": 0.2, "INSP_TIME": 500, "TYPO": 1}))
    with pytest.raises(ParamError, match=r"INSP_TIME: 500 outside \[1, 120\] s.*unknown parameter 'TYPO'"):
        fresh.load(path)
    assert fresh.get("PID_X_KP") == 1.5  # untouched
    path.write_text("{not json")
    with pytest.raises(ParamError, match="cannot read a JSON parameter file"):
        fresh.load(path)
    path.write_text(json.dumps({"PID_X_KP": "fast"}))
    with pytest.raises(ParamError, match="expected numbers"):
        fresh.load(path)


def test_specs_from_a_plain_table_like_the_autopilots():
    """A package's name -> (min, max, unit, text) table plus current values become ParamSpecs."""
    gains = pytest.importorskip("labdrone.autopilot.gains")
    PARAMETER_TABLE = getattr(gains, "PARAMETER_TABLE", None)
    if PARAMETER_TABLE is None:
        pytest.skip("labdrone.autopilot.gains has no PARAMETER_TABLE")
    bounds = {name: row[2:] for name, row in PARAMETER_TABLE.items()}
    defaults = {name: (lo + hi) / 2 for name, (lo, hi, _, _) in bounds.items()}
    specs = specs_from_table(bounds, defaults)
    store = ParameterStore()
    store.register_all(specs)
    assert len(store) == len(PARAMETER_TABLE) and all(len(n) <= 16 for n in store)
    name = next(iter(bounds))
    assert not store.set(name, bounds[name][1] + 1.0).accepted
    with pytest.raises(ParamError, match="unmatched"):
        specs_from_table(bounds, {})
